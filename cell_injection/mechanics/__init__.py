"""Mechanics layer: pure numpy/scipy, no ROS, no I/O."""

from .constitutive import MembraneLaw, MooneyRivlin, NeoHookean
from .formulations import DEFAULT_FORMULATION, FORMULATIONS
from .geometry import SIMULATION_CELL, ZEBRAFISH_CELL, CellGeometry
from .master_curve import MasterCurve
from .model import CellModel
from .rate_law import RATE_LAW_PRESETS, SIMULATION, ZEBRAFISH, ConstantRateLaw, RateLaw
from .state import (DimensionlessSolution, EquilibriumState, Formulation, MeridianFields,
                    SolveStatus, WrinkleRegion)

__all__ = ["MembraneLaw", "MooneyRivlin", "NeoHookean", "DEFAULT_FORMULATION", "FORMULATIONS",
           "SIMULATION_CELL", "ZEBRAFISH_CELL", "CellGeometry", "MasterCurve", "CellModel",
           "RATE_LAW_PRESETS", "SIMULATION", "ZEBRAFISH", "ConstantRateLaw", "RateLaw",
           "DimensionlessSolution", "EquilibriumState", "Formulation", "MeridianFields",
           "SolveStatus", "WrinkleRegion"]
