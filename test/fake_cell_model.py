"""
Test fixture: a stand-in for ``cell_injection.mechanics.CellModel`` with the same interface.

Used by the model-node tests to check the node's own behaviour (master-curve path, LRU, request
validation, parameter handling) without paying for real solves.  Its dimensionless "solution" is
a made-up power law, F / (C1 h r0) = 2 delta^1.5; nothing here is the cell model's physics.  The
real CellModel is used by the tests marked as such in test_model_node_*.py.
"""

from __future__ import annotations

import threading

import numpy as np

from cell_injection.errors import ParameterError
from cell_injection.mechanics.geometry import ZEBRAFISH_CELL
from cell_injection.mechanics.rate_law import ZEBRAFISH
from cell_injection.mechanics.state import (DimensionlessSolution, MeridianFields, SolveStatus,
                                            failure)

DELTA_MAX = 0.6


class FakeMasterCurve:
    error_bound = 1e-4
    delta_max = DELTA_MAX

    @staticmethod
    def force(delta):
        return 2.0 * np.asarray(delta, float) ** 1.5

    @staticmethod
    def pressure(delta):
        return 3.0 * np.asarray(delta, float)

    @staticmethod
    def max_stress(delta):
        return 1.0 + 4.0 * np.asarray(delta, float)


class FakeBackend:
    """Counts its solves; deformations above ``fail_above`` give a typed failure."""

    def __init__(self, tip_ratio, fail_above=0.5):
        self.tip_ratio, self.fail_above = tip_ratio, fail_above
        self.calls = 0
        self._lock = threading.Lock()

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        with self._lock:
            self.calls += 1
        delta = deformation if deformation is not None else 2.0 * psi_b   # made-up psi_B map
        if delta > self.fail_above:
            return failure("fake", SolveStatus.NO_SOLUTION, "fake solver gives up", self.tip_ratio,
                           "fake-law")
        psi = np.linspace(0.0, np.pi, samples)
        one = np.ones(samples)
        f = MeridianFields(
            psi,
            np.sin(psi),
            1.0 - np.cos(psi),
            1.0 + delta * one,
            1.0 + delta * one,
            delta * one,
            0.5 * delta * one,
            (1.0 + 4.0 * delta) * np.sin(psi),
            0.5 * np.sin(psi),
            np.array(["BE"] * samples),
        )
        return DimensionlessSolution(
            formulation="fake",
            converged=True,
            status=SolveStatus.CONVERGED,
            message="converged",
            tip_ratio=self.tip_ratio,
            law="fake-law",
            deformation=delta,
            force=float(FakeMasterCurve.force(delta)),
            pressure=float(FakeMasterCurve.pressure(delta)),
            psi_b=psi_b if psi_b is not None else delta / 2.0,
            psi_c=1.5,
            psi_d=2.0,
            psi_e=2.5,
            contact_radius=0.3 * delta,
            residual=1e-9,
            fields=f if fields else None,
        )


class FakeCellModel:
    formulation = "fake"

    def __init__(self, geometry=ZEBRAFISH_CELL, rate_law=ZEBRAFISH, fail_above=0.5):
        self.geometry, self.rate_law = geometry, rate_law
        self.master_curve = FakeMasterCurve()
        self.backend = FakeBackend(geometry.tip_ratio, fail_above)

    @property
    def max_deformation_m(self):
        return DELTA_MAX * self.geometry.cell_radius_m

    def c1_Pa(self, velocity_m_s=0.0, acceleration_m_s2=0.0):
        return self.rate_law.c1_Pa(velocity_m_s * 1e3, acceleration_m_s2 * 1e3)

    def _scaled(self, fn, scale, d, v, a):
        delta = np.asarray(d, float) / self.geometry.cell_radius_m
        if np.any(delta > DELTA_MAX):
            raise ParameterError("deformation_m", d, "m", "beyond the model's reach")
        return fn(delta) * scale(self.c1_Pa(v, a))

    def force_N(self, d, v=0.0, a=0.0):
        return self._scaled(self.master_curve.force, self.geometry.force_scale_N, d, v, a)

    def pressure_Pa(self, d, v=0.0, a=0.0):
        return self._scaled(self.master_curve.pressure, self.geometry.pressure_scale_Pa, d, v, a)

    def max_stress_Pa(self, d, v=0.0, a=0.0):
        return self._scaled(self.master_curve.max_stress, lambda c1: c1, d, v, a)


def fake_model_factory(values):
    """Drop-in for model_parameters.build_model: the geometry and rate law from the values."""
    from cell_injection.mechanics.geometry import CellGeometry
    from cell_injection.mechanics.rate_law import RATE_LAW_PRESETS, ConstantRateLaw

    geometry = CellGeometry(
        values["cell_radius_um"] * 1e-6,
        values["membrane_thickness_um"] * 1e-6,
        values["tip_radius_um"] * 1e-6,
    )
    rate = (ConstantRateLaw(values["c1_Pa"]) if values["rate_law"] == "constant"
            else RATE_LAW_PRESETS[values["rate_law"]])
    return FakeCellModel(geometry, rate)
