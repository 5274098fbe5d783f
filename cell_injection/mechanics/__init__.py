"""
Mechanics layer: pure numpy/scipy, no ROS.

Its one I/O is a cache: the master curves (``model.CellModel``, ``master-curve-<key>.npz``) and
the paper formulation's domain (``ode_solver.PaperSolver.domain``, ``paper-domain-<key>.json``)
are kept on disk in :func:`model.cache_dir` (``$CELL_INJECTION_CACHE``, else
``~/.cache/cell_injection``; empty disables it), written atomically and read only when their
key (geometry, law, formulation, solver version) matches. Everything else computes.
``cli.py`` is the command-line edge (``cell-injection predict`` and ``curve``) and
``prediction.py`` the model node's request handling, both without ROS.
"""

from .constitutive import MembraneLaw, MooneyRivlin, NeoHookean
from .formulations import DEFAULT_FORMULATION, FORMULATIONS
from .geometry import SIMULATION_CELL, ZEBRAFISH_CELL, CellGeometry
from .model import CellModel
from .rate_law import RATE_LAW_PRESETS, SIMULATION, ZEBRAFISH, ConstantRateLaw, RateLaw
from .state import (DimensionlessSolution, EquilibriumState, Formulation, MeridianFields,
                    SolveStatus, WrinkleRegion)

__all__ = ["MembraneLaw", "MooneyRivlin", "NeoHookean", "DEFAULT_FORMULATION", "FORMULATIONS",
           "SIMULATION_CELL", "ZEBRAFISH_CELL", "CellGeometry", "MasterCurve", "CellModel",
           "RATE_LAW_PRESETS", "SIMULATION", "ZEBRAFISH", "ConstantRateLaw", "RateLaw",
           "DimensionlessSolution", "EquilibriumState", "Formulation", "MeridianFields",
           "SolveStatus", "WrinkleRegion"]


def __getattr__(name):
    # MasterCurve on first use: its module imports scipy.interpolate (about 0.5 s), which a
    # command that only solves (``cell-injection predict``) never needs
    if name == "MasterCurve":
        from .master_curve import MasterCurve

        return MasterCurve
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
