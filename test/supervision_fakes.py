"""Test fixture for the supervision tests: a stand-in cell with the SimulatedCell interface.

Used only where the real cell (cell_injection.sensing.cell_contact.SimulatedCell over a
CellModel master curve) is not available.  Its physics is deliberately simple but has the
property the tests rely on: the force and the largest stress both scale with C1(v, a) of the
paper's rate law (Eq. (27), the zebrafish coefficients), so the stress criterion breaks a faster
injection at a smaller deformation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cell_injection.mechanics.rate_law import ZEBRAFISH


@dataclass(frozen=True)
class FakeResponse:
    true_force_N: float
    deformation_m: float
    c1_Pa: float
    max_stress_Pa: float
    in_contact: bool
    punctured: bool


class FakeModel:
    """F = C1 h r0 Phi(d / r0) and sigma_max = C1 S(d / r0) with smooth monotone Phi and S."""

    radius_m, thickness_m = 500e-6, 3e-6

    def c1_Pa(self, velocity_m_s=0.0, acceleration_m_s2=0.0):
        return ZEBRAFISH.c1_Pa(abs(velocity_m_s) * 1e3, max(acceleration_m_s2, 0.0) * 1e3)

    def force_N(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        delta = max(deformation_m, 0.0) / self.radius_m
        return (self.c1_Pa(velocity_m_s, acceleration_m_s2) * self.thickness_m * self.radius_m
                * 6.0 * delta ** 1.5)

    def max_stress_Pa(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        delta = max(deformation_m, 0.0) / self.radius_m
        return self.c1_Pa(velocity_m_s, acceleration_m_s2) * (1.0 + 8.0 * delta)

    def describe(self):
        return {"model": "test fake", "radius_m": self.radius_m, "thickness_m": self.thickness_m,
                **ZEBRAFISH.as_dict()}


class FakeCell:
    """Same constructor and step() as SimulatedCell; breaks at critical_stress_Pa."""

    def __init__(self, model=None, cell_top_z_m=0.0, critical_stress_Pa=8e5,
                 post_puncture_force_fraction=0.05, relaxation_time_s=0.005, dt_s=1e-3):
        self.model = model or FakeModel()
        self.cell_top_z_m, self.critical_stress_Pa = cell_top_z_m, critical_stress_Pa
        self.fraction, self.tau, self.dt = post_puncture_force_fraction, relaxation_time_s, dt_s
        self.punctured, self._force_at_break = False, 0.0
        self._since = 0.0

    def step(self, tip_z_m, velocity_m_s, acceleration_m_s2):
        d = self.cell_top_z_m - tip_z_m
        # rate law at the injection speed; a retracting needle (v < 0) unloads, it does not stiffen
        v, a = max(velocity_m_s, 0.0), max(acceleration_m_s2, 0.0)
        c1 = self.model.c1_Pa(v, a)
        if d <= 0:
            return FakeResponse(0.0, 0.0, c1, 0.0, False, self.punctured)
        stress = self.model.max_stress_Pa(d, v, a)
        if not self.punctured and stress >= self.critical_stress_Pa:
            self.punctured, self._force_at_break, self._since = True, self.model.force_N(d, v, a), 0.0
        if self.punctured:
            self._since += self.dt
            residual = self.fraction * self._force_at_break
            f = residual + (self._force_at_break - residual) * math.exp(-self._since / self.tau)
            return FakeResponse(f, d, c1, 0.0, True, True)
        return FakeResponse(self.model.force_N(d, v, a), d, c1, stress, True, False)

    def describe(self):
        return {"cell_top_z_m": self.cell_top_z_m, "critical_stress_Pa": self.critical_stress_Pa}
