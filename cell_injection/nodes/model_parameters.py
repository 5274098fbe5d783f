"""
The model node's parameters: one table drives declaration, validation, defaults and docs.

Pure Python (no ROS import), so the table and the model it builds can be tested without a ROS
graph.  :mod:`cell_injection.nodes.model_node` declares one ROS parameter per row, checks every
change with :func:`validate` and :func:`build_model`, and rejects a change that fails (keeping
the old model).  ``config/model.yaml`` holds the same defaults (:func:`defaults_yaml` writes it).
"""

from __future__ import annotations

from typing import Mapping

from ..mechanics.formulations import DEFAULT_FORMULATION, FORMULATIONS
from ..mechanics.rate_law import ZEBRAFISH
from ..parameter_table import ParameterSpec, ParameterTable

RATE_LAW_CHOICES = ("zebrafish", "simulation", "constant", "custom")
LAW_CHOICES = ("mooney-rivlin", "neo-hookean")
#: The coefficients of a custom rate law, in the paper's units (C1 in MPa, v in mm/s, a in mm/s^2).
_CUSTOM_LAW_ROWS = (("k0", "MPa", "static stiffness k0"), ("k1", "MPa s/mm", "k1 (linear in v)"),
                    ("k2", "MPa s^2/mm^2", "k2 (quadratic in v)"), ("g0", "1", "g0"),
                    ("g1", "1", "g1"), ("g2", "s^2/mm", "g2 (acceleration)"))

#: Where the cell is and when it breaks: rows of the sensor node (the simulated cell) that the
#: model node shares to draw the cell (cell_markers) at the needle's depth, coloured up to the
#: critical stress.
CELL_TOP_ROW = ParameterSpec(
    "cell_top_z_m", 0.0, "m",
    "stage z of the top of the cell, where the needle first touches it (the needle pierces "
    "towards -z)", -1.0, 1.0)
CRITICAL_STRESS_ROW = ParameterSpec(
    "critical_stress_Pa", 0.0, "Pa",
    "strength of the membrane (the largest stress it bears before it breaks) when its C1 is "
    "strength_reference_c1_Pa (a sensor-node parameter); 0: the default calibration (the "
    "zebrafish preset breaks at 220 um when injected at 1 mm/s), replaced by its value at "
    "start-up", 0.0, 1.0e12)

# : The zebrafish embryo of the paper's Section 5.2 (r0 = 500 um, h = 3 um, rho0 = 50 um, alpha =
# 0.2).
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "cell_radius_um",
        500.0,
        "um",
        "radius r0 of the undeformed spherical cell",
        0.0,
        1.0e5,
        lo_open=True,
    ),
    ParameterSpec(
        "membrane_thickness_um",
        3.0,
        "um",
        "membrane thickness h (< r0)",
        0.0,
        1.0e4,
        lo_open=True,
    ),
    ParameterSpec(
        "tip_radius_um",
        50.0,
        "um",
        "radius rho0 of the flat needle tip (< r0)",
        0.0,
        1.0e4,
        lo_open=True,
    ),
    ParameterSpec(
        "law",
        "mooney-rivlin",
        "",
        "membrane strain-energy law, Eq. (24)",
        choices=LAW_CHOICES,
    ),
    ParameterSpec(
        "alpha",
        0.2,
        "1",
        "C2 / C1 of the Mooney-Rivlin law (ignored for neo-hookean)",
        0.0,
        10.0,
    ),
    ParameterSpec(
        "rate_law",
        "zebrafish",
        "",
        "C1(v, a) of Eq. (27): a preset of the paper, 'constant' (c1_Pa, "
        "rate-independent) or 'custom' (the coefficients k0 ... g2)",
        choices=RATE_LAW_CHOICES,
    ),
    ParameterSpec(
        "c1_Pa",
        6.24e4,
        "Pa",
        "elastic coefficient C1 when rate_law is 'constant'",
        0.0,
        1.0e10,
        lo_open=True,
    ),
    *(
        ParameterSpec(
            name,
            getattr(ZEBRAFISH, name),
            unit,
            f"{what} of Eq. (27) when rate_law is 'custom' (default: the zebrafish value)",
            -1.0e6,
            1.0e6,
        )
        for name, unit, what in _CUSTOM_LAW_ROWS
    ),
    ParameterSpec(
        "formulation",
        DEFAULT_FORMULATION,
        "",
        "which mathematical problem is solved: the paper's ODEs or an energy minimum "
        "(plain, or with the tension-field relaxation where the membrane wrinkles)",
        choices=FORMULATIONS,
    ),
    ParameterSpec(
        "default_samples",
        101,
        "1",
        "samples along the meridian when a request asks for 0",
        16,
        10001,
    ),
    ParameterSpec(
        "max_samples",
        10001,
        "1",
        "largest sample count a request may ask for",
        16,
        1000001,
    ),
    ParameterSpec(
        "shape_cache_size",
        256,
        "1",
        "solved states kept (LRU, keyed by the dimensionless request)",
        1,
        1000000,
    ),
    CELL_TOP_ROW,
    CRITICAL_STRESS_ROW,
)

TABLE = ParameterTable("model node", PARAMETERS)
SPECS = TABLE.specs
MODEL_KEYS = ("cell_radius_um", "membrane_thickness_um", "tip_radius_um", "law", "alpha",
              "rate_law", "c1_Pa", "k0", "k1", "k2", "g0", "g1", "g2", "formulation")


def defaults() -> dict:
    return TABLE.defaults()


def validate(values: Mapping) -> dict:
    """Check every value against the table; unknown names are refused.  Returns a typed copy."""
    return TABLE.validate(values)


def build_model(values: Mapping):  # -> CellModel
    """
    The :class:`~cell_injection.mechanics.CellModel` the parameter values describe.

    Raises ParameterError for a value out of the table's bounds and for inconsistent values
    (a tip wider than the cell, a membrane thicker than the cell); the geometry and the
    mechanics constructors raise those themselves.
    """
    from ..mechanics import CellModel
    from ..mechanics.constitutive import MooneyRivlin, NeoHookean
    from ..mechanics.geometry import CellGeometry
    from ..mechanics.rate_law import RATE_LAW_PRESETS, ConstantRateLaw, RateLaw

    v = TABLE.complete(values)
    geometry = CellGeometry(cell_radius_m=v["cell_radius_um"] * 1e-6,
                            membrane_thickness_m=v["membrane_thickness_um"] * 1e-6,
                            tip_radius_m=v["tip_radius_um"] * 1e-6)
    law = NeoHookean() if v["law"] == "neo-hookean" else MooneyRivlin(alpha=v["alpha"])
    if v["rate_law"] == "constant":
        rate_law = ConstantRateLaw(v["c1_Pa"])
    elif v["rate_law"] == "custom":
        rate_law = RateLaw(*(v[k] for k in ("k0", "k1", "k2", "g0", "g1", "g2")))
    else:
        rate_law = RATE_LAW_PRESETS[v["rate_law"]]
    return CellModel(geometry, law, rate_law, v["formulation"])


def defaults_yaml(node_name: str = "model_node") -> str:
    """``config/model.yaml``: the ROS parameter file with every default, documented."""
    return TABLE.yaml(node_name, "cell_injection/nodes/model_parameters.py")
