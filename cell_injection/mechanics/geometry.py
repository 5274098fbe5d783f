"""Cell and needle geometry, with the paper's two configurations as presets."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ParameterError
from ..validation import positive


@dataclass(frozen=True)
class CellGeometry:
    """
    A spherical cell of radius r0 with membrane thickness h, and a flat needle tip of radius rho0.
    """

    cell_radius_m: float = 500e-6
    membrane_thickness_m: float = 3e-6
    tip_radius_m: float = 40e-6

    def __post_init__(self):
        r0 = positive("cell_radius_m", self.cell_radius_m, "m")
        h = positive("membrane_thickness_m", self.membrane_thickness_m, "m")
        rho0 = positive("tip_radius_m", self.tip_radius_m, "m")
        if h >= r0:
            raise ParameterError(
                "membrane_thickness_m", h, "m", f"must be smaller than cell_radius_m = {r0:g} m"
            )
        if rho0 >= r0:
            raise ParameterError(
                "tip_radius_m", rho0, "m", f"must be smaller than cell_radius_m = {r0:g} m"
            )

    @property
    def tip_ratio(self) -> float:
        """rho0 / r0, the only geometric parameter of the dimensionless problem."""
        return self.tip_radius_m / self.cell_radius_m

    @property
    def volume_m3(self) -> float:
        from math import pi

        return 4.0 / 3.0 * pi * self.cell_radius_m**3

    # scales of the dimensionless problem (the cell radius and C1 h)
    def force_scale_N(self, c1_Pa: float) -> float:
        return c1_Pa * self.membrane_thickness_m * self.cell_radius_m

    def pressure_scale_Pa(self, c1_Pa: float) -> float:
        return c1_Pa * self.membrane_thickness_m / self.cell_radius_m

    def tension_scale_N_per_m(self, c1_Pa: float) -> float:
        return c1_Pa * self.membrane_thickness_m

    def as_dict(self):
        return {"cell_radius_m": self.cell_radius_m,
                "membrane_thickness_m": self.membrane_thickness_m,
                "tip_radius_m": self.tip_radius_m}


#: Section 4 of the paper: r0 = 500 um, h = 3 um, rho0 = 40 um.
SIMULATION_CELL = CellGeometry(500e-6, 3e-6, 40e-6)
#: Section 5.2 of the paper (zebrafish embryos): r0 = 500 um, h = 3 um, rho0 = 50 um.
ZEBRAFISH_CELL = CellGeometry(500e-6, 3e-6, 50e-6)
