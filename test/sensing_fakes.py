"""
Test fixture: a stand-in for mechanics.CellModel with the documented fast-query methods.

It holds a real :class:`cell_injection.mechanics.MasterCurve` built from smooth synthetic tables
(not the membrane solution), and the paper's zebrafish rate law, so the SimulatedCell tests do
not wait for a master-curve build.  Force and peak stress both scale with C1(v, a) as in the
real model.
"""

import numpy as np

from cell_injection.mechanics import MasterCurve
from cell_injection.mechanics.rate_law import ZEBRAFISH

RADIUS_M, THICKNESS_M = 500e-6, 3e-6


def synthetic_curve(delta_max=0.8):
    delta = np.linspace(0.02, delta_max, 40)
    return MasterCurve(delta, 6.0 * delta**1.5, 2.0 * delta**1.2, 1.0 + 8.0 * delta**1.5,
                       formulation="test-synthetic", tip_ratio=0.1, law="synthetic")


class FakeCellModel:
    def __init__(self, delta_max=0.8, rate_law=ZEBRAFISH):
        self.master_curve = synthetic_curve(delta_max)
        self.rate_law = rate_law

    @property
    def max_deformation_m(self):
        return self.master_curve.delta_max * RADIUS_M

    def c1_Pa(self, velocity_m_s=0.0, acceleration_m_s2=0.0):
        if velocity_m_s < 0 or acceleration_m_s2 < 0:
            raise ValueError("the rate law takes a speed and an acceleration >= 0")
        return self.rate_law.c1_Pa(velocity_m_s * 1e3, acceleration_m_s2 * 1e3)

    def force_N(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        c1 = self.c1_Pa(velocity_m_s, acceleration_m_s2)
        return self.master_curve.force(deformation_m / RADIUS_M) * c1 * THICKNESS_M * RADIUS_M

    def max_stress_Pa(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        c1 = self.c1_Pa(velocity_m_s, acceleration_m_s2)
        return self.master_curve.max_stress(deformation_m / RADIUS_M) * c1

    def describe(self):
        return {"model": "synthetic test curve", "cell_radius_m": RADIUS_M,
                "membrane_thickness_m": THICKNESS_M,
                **self.rate_law.as_dict()}
