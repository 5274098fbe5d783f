"""Registry of the solution methods, by the formulation they solve.

- ``paper``: the paper's multipoint ODE problem (tangential departure at B), solved by
  collocation (:mod:`ode_solver`).
- ``energy``: the energy minimum of the plain membrane (:mod:`variational`).
- ``tension-field``: the energy minimum with the wrinkling relaxation (:mod:`variational`).

Each backend offers ``solve(deformation=... | psi_b=..., fields, samples)`` and
``curve(deformations) -> list[DimensionlessSolution]``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .state import Formulation

FORMULATIONS = tuple(f.value for f in Formulation)
DEFAULT_FORMULATION = Formulation.TENSION_FIELD.value


class PaperBackend:
    def __init__(self, tip_ratio, law, **options):
        from .ode_solver import PaperSolver

        self.solver = PaperSolver(tip_ratio, law, **options)

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        return self.solver.solve(deformation, psi_b=psi_b, fields=fields, samples=samples)

    def curve(self, deformations):
        return [self.solver.solve(float(d), fields=True, samples=201) for d in deformations]


class EnergyBackend:
    def __init__(self, tip_ratio, law, *, tension_field, **options):
        from . import variational

        self.v = variational
        self.tip_ratio, self.law, self.tension_field, self.options = tip_ratio, law, tension_field, options

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        kw = dict(self.options, tension_field=self.tension_field, fields=fields)
        if psi_b is not None:
            return self.v.solve_energy_at_psi_b(self.tip_ratio, self.law, psi_b, **kw)
        return self.v.solve_energy(self.tip_ratio, self.law, deformation, **kw)

    def curve(self, deformations):
        return self.v.energy_curve(self.tip_ratio, self.law, np.asarray(deformations, float),
                                   tension_field=self.tension_field, fields=True, **self.options)


def backend(formulation: str, tip_ratio: float, law, **options):
    name = str(getattr(formulation, "value", formulation))
    if name == Formulation.PAPER.value:
        return PaperBackend(tip_ratio, law, **options)
    if name == Formulation.ENERGY.value:
        return EnergyBackend(tip_ratio, law, tension_field=False, **options)
    if name == Formulation.TENSION_FIELD.value:
        return EnergyBackend(tip_ratio, law, tension_field=True, **options)
    raise ParameterError("formulation", formulation, "", f"must be one of {', '.join(FORMULATIONS)}")
