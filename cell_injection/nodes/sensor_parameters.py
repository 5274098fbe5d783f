"""
The sensor node's parameters: one table drives declaration, validation, defaults and docs.

Pure Python (no ROS import).  The cell, needle and rate-law rows are the model node's own
(:mod:`cell_injection.nodes.model_parameters`), so both nodes describe the same cell the same way;
then the simulated cell under the needle (:mod:`cell_injection.sensing.cell_contact`) and every
constant of the PVDF chain (:mod:`cell_injection.sensing.pvdf`).  :func:`build` turns a full set
of values into the objects the node steps; ``config/sensor.yaml`` holds the defaults
(:func:`defaults_yaml` writes it).
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple, Optional

from ..sensing.cell_contact import DEFAULT_STRENGTH_RATE_EXPONENT, SimulatedCell
from ..sensing.pvdf import DEFAULT_NOISE_STD_V, SensorChain, SensorParameters
from ..parameter_table import ParameterSpec, ParameterTable
from . import model_parameters as mp

P = ParameterSpec
_MODEL_ROWS = tuple(p for p in mp.PARAMETERS if p.name in mp.MODEL_KEYS)

PARAMETERS: tuple[ParameterSpec, ...] = _MODEL_ROWS + (
    # --- the cell under the needle ---
    mp.CELL_TOP_ROW,
    mp.CRITICAL_STRESS_ROW,
    P(
        "strength_rate_exponent",
        DEFAULT_STRENGTH_RATE_EXPONENT,
        "1",
        "the strength follows the rate-dependent stiffness as (C1 / strength_reference_c1_Pa) to "
        "this power: 0 a fixed critical stress, 1 a fixed critical stretch; in between a faster "
        "injection breaks at a smaller deformation and a larger force (the paper's Fig. 11)",
        0.0,
        2.0,
    ),
    P(
        "strength_reference_c1_Pa",
        0.0,
        "Pa",
        "the C1 at which the strength is critical_stress_Pa; 0: the zebrafish preset's C1 at "
        "1 mm/s, replaced by its value at start-up",
        0.0,
        1.0e12,
    ),
    P(
        "post_puncture_force_fraction",
        0.1,
        "1",
        "residual force after breakage, as a fraction of the force at breakage",
        0.0,
        1.0,
    ),
    P(
        "relaxation_time_s",
        0.005,
        "s",
        "time constant of the force drop after breakage",
        0.0,
        10.0,
    ),
    # --- the PVDF sensor chain ---
    P(
        "sensitivity_N_per_V",
        0.0102,
        "N/V",
        "calibrated sensitivity (paper: 0.0102 mN/mV)",
        0.0,
        1.0e6,
        lo_open=True,
    ),
    P(
        "amplifier_time_constant_s",
        10.0,
        "s",
        "charge-amplifier decay time constant (first-order high-pass)",
        0.0,
        1.0e9,
        lo_open=True,
    ),
    P(
        "noise_std_V",
        DEFAULT_NOISE_STD_V,
        "V",
        "white noise on the amplifier output (1 mV: about 2 uN rms after the low-pass)",
        0.0,
        100.0,
    ),
    P(
        "lowpass_cutoff_Hz",
        20.0,
        "Hz",
        "Butterworth low-pass cut-off (paper: 20 Hz)",
        0.0,
        1.0e6,
        lo_open=True,
    ),
    P("lowpass_order", 2, "1", "Butterworth low-pass order", 1, 8),
    P(
        "sample_rate_Hz",
        1000.0,
        "Hz",
        "rate of the needle states the chain is stepped with (the stage's publish_rate_Hz)",
        0.0,
        1.0e6,
        lo_open=True,
    ),
    P(
        "seed",
        -1,
        "1",
        "noise seed; -1: fresh entropy, replaced at start-up by the seed drawn",
        -1,
        2**31 - 1,
    ),
    P("frame_id", "needle", "", "frame_id of the published injection_force headers"),
)

TABLE = ParameterTable("sensor node", PARAMETERS)
SPECS = TABLE.specs
MODEL_KEYS = mp.MODEL_KEYS
CELL_KEYS = ("cell_top_z_m", "critical_stress_Pa", "strength_rate_exponent",
             "strength_reference_c1_Pa", "post_puncture_force_fraction", "relaxation_time_s")
SENSOR_KEYS = (
    "sensitivity_N_per_V",
    "amplifier_time_constant_s",
    "noise_std_V",
    "lowpass_cutoff_Hz",
    "lowpass_order",
    "sample_rate_Hz",
    "seed",
)


def defaults() -> dict:
    return TABLE.defaults()


def validate(values: Mapping) -> dict:
    """Check every value against the table; unknown names are refused.  Returns a typed copy."""
    return TABLE.validate(values)


class SensorSetup(NamedTuple):
    model: object
    cell: SimulatedCell
    chain: SensorChain
    values: dict


def sensor_parameters(values: Mapping) -> SensorParameters:
    v = TABLE.complete(values)
    return SensorParameters(
        sensitivity_N_per_V=v["sensitivity_N_per_V"],
        amplifier_time_constant_s=v["amplifier_time_constant_s"], noise_std_V=v["noise_std_V"],
        lowpass_cutoff_Hz=v["lowpass_cutoff_Hz"], lowpass_order=v["lowpass_order"],
        sample_rate_Hz=v["sample_rate_Hz"], seed=None if v["seed"] < 0 else v["seed"])


def build(values: Mapping, model_factory: Optional[Callable[[Mapping], object]] = None,
          model=None) -> SensorSetup:
    """
    The model, simulated cell and sensor chain the values describe (ParameterError if bad).

    ``model``: reuse this model (when no model parameter changed); ``model_factory``: builds one
    from the values (default: the model node's :func:`~model_parameters.build_model`).
    """
    v = TABLE.complete(values)
    sensor = sensor_parameters(v)                     # checks the chain (e.g. cut-off < Nyquist)
    if model is None:
        factory = model_factory or mp.build_model
        model = factory({k: v[k] for k in MODEL_KEYS})
    cell = SimulatedCell(model, v["cell_top_z_m"],
                         critical_stress_Pa=v["critical_stress_Pa"] or None,
                         strength_rate_exponent=v["strength_rate_exponent"],
                         strength_reference_c1_Pa=v["strength_reference_c1_Pa"] or None,
                         post_puncture_force_fraction=v["post_puncture_force_fraction"],
                         relaxation_time_s=v["relaxation_time_s"],
                         sample_period_s=1.0 / v["sample_rate_Hz"])
    return SensorSetup(model, cell, SensorChain(sensor), v)


def describe(setup: SensorSetup) -> dict:
    """What the node would record as metadata (the seed actually used included)."""
    out = dict(setup.values)
    out["seed_used"] = setup.chain.seed
    out["critical_stress_used_Pa"] = setup.cell.critical_stress_Pa
    out["lowpass_delay_s"] = setup.chain.params.lowpass_delay_s()
    out["force_noise_std_N"] = setup.chain.params.force_noise_std_N()
    return out


def defaults_yaml(node_name: str = "sensor_node") -> str:
    """``config/sensor.yaml``: the ROS parameter file with every default, documented."""
    return TABLE.yaml(node_name, "cell_injection/nodes/sensor_parameters.py")
