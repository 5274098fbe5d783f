"""
Master curves for the fit, one per dimensionless cell (tip ratio, law, alpha, formulation).

The fit only needs ``Phi(delta) = F / (C1 h r0)`` (the mechanics layer's cached master curve,
``CellModel.master_curve.force``) and its reach.  A campaign of identical cells builds it once.
Beyond the reach the curve is held at its last value here, because the fit evaluates it on the
whole window (the samples after the puncture included) and multiplies by zero where the model
does not apply; a puncture beyond the reach is reported by the fit as a warning.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional

import numpy as np

from .fit import CellCurve
from .specs import CellSpec


def _model_curve(spec: CellSpec):
    """(phi, delta_max, description) from the mechanics layer."""
    from ..mechanics import CellModel                     # the real model (heavy: builds a curve)
    from ..mechanics.constitutive import MooneyRivlin, NeoHookean
    from ..mechanics.geometry import CellGeometry
    from ..mechanics.rate_law import ZEBRAFISH

    geometry = CellGeometry(spec.cell_radius_m, spec.membrane_thickness_m, spec.tip_radius_m)
    law = NeoHookean() if spec.law == "neo-hookean" else MooneyRivlin(spec.alpha)
    kwargs = {} if spec.formulation is None else {"formulation": spec.formulation}
    model = CellModel(geometry, law, ZEBRAFISH, **kwargs)
    mc = model.master_curve
    return mc.force, float(model.max_deformation_m / spec.cell_radius_m), \
        f"CellModel master curve ({getattr(mc, 'formulation', 'default')})"


class CurveCache:
    """
    Builds each dimensionless master curve once; ``factory(spec) -> (phi, delta_max, source)``.
    """

    def __init__(self, factory: Optional[Callable] = None):
        self.factory = factory or _model_curve
        self._curves: Dict[tuple, tuple] = {}

    def __call__(self, spec: CellSpec) -> CellCurve:
        key = spec.key()
        if key not in self._curves:
            self._curves[key] = self.factory(spec)
        phi_raw, delta_max, source = self._curves[key]

        def phi(delta, _f=phi_raw, _dm=delta_max):
            d = np.clip(np.asarray(delta, float), 0.0, _dm)
            return np.asarray(_f(d), float)

        return CellCurve(spec.cell_radius_m, spec.membrane_thickness_m, spec.tip_radius_m,
                         spec.alpha, phi, delta_max, source)
