"""
Test fixture for the supervision tests: a stand-in for the CellModel's master curve.

The simulated cell itself is the real one (cell_injection.sensing.cell_contact.SimulatedCell);
only the model it queries is replaced, so that the tests do not depend on building a master
curve.  Its physics is deliberately simple but has the property the tests rely on: the force
and the largest stress both scale with C1(v, a) of the paper's rate law (Eq. (27), the zebrafish
coefficients), so the stress criterion breaks a faster injection at a smaller deformation.
"""

from __future__ import annotations

import numpy as np

from cell_injection.mechanics.rate_law import ZEBRAFISH


class FakeMasterCurve:
    """The fake's dimensionless curves, vectorised as a model's master curve is."""

    delta_max = 0.8

    @staticmethod
    def force(delta):
        return 6.0 * np.maximum(np.asarray(delta, float), 0.0) ** 1.5

    @staticmethod
    def max_stress(delta):
        return 1.0 + 8.0 * np.maximum(np.asarray(delta, float), 0.0)


class FakeModel:
    """F = C1 h r0 Phi(d / r0) and sigma_max = C1 S(d / r0) with smooth monotone Phi and S."""

    cell_radius_m, membrane_thickness_m, tip_radius_m = 500e-6, 3e-6, 50e-6
    max_deformation_m = 400e-6
    # what the live estimate reads of a model
    master_curve = FakeMasterCurve()
    rate_law = ZEBRAFISH

    def c1_Pa(self, velocity_m_s=0.0, acceleration_m_s2=0.0):
        return ZEBRAFISH.c1_Pa(abs(velocity_m_s) * 1e3, max(acceleration_m_s2, 0.0) * 1e3)

    def force_N(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        delta = max(deformation_m, 0.0) / self.cell_radius_m
        return (self.c1_Pa(velocity_m_s, acceleration_m_s2) * self.membrane_thickness_m
                * self.cell_radius_m * 6.0 * delta ** 1.5)

    def max_stress_Pa(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        delta = max(deformation_m, 0.0) / self.cell_radius_m
        return self.c1_Pa(velocity_m_s, acceleration_m_s2) * (1.0 + 8.0 * delta)

    def describe(self):
        return {"model": "test fake", "cell_radius_m": self.cell_radius_m,
                "membrane_thickness_m": self.membrane_thickness_m,
                **ZEBRAFISH.as_dict()}


#: breaks the fake zebrafish cell at about 200 um when injected at 1 mm/s
FAKE_CRITICAL_STRESS_PA = 8e5


def fake_cell(cell_top_z_m=0.0, critical_stress_Pa=FAKE_CRITICAL_STRESS_PA):
    from cell_injection.sensing.cell_contact import SimulatedCell

    return SimulatedCell(
        FakeModel(), cell_top_z_m=cell_top_z_m, critical_stress_Pa=critical_stress_Pa
    )
