"""
The supervisor's parameter table: every threshold, speed and limit in one place.

One declarative table (name, default, unit, bounds, description) drives validation here, the
ROS parameter declarations of the supervisor node, ``config/supervisor.yaml`` and the MCAP
metadata of a log.  Names carry their SI unit.
"""

from __future__ import annotations

from typing import Mapping

from ..errors import ParameterError
from ..parameter_table import ParameterSpec, ParameterTable

_P = ParameterSpec

#: Every parameter of the injection supervisor.  The stage frame pierces towards -z.
SUPERVISOR_PARAMETERS: tuple = (
    # --- where the cell is ------------------------------------------------------------------
    _P(
        "expected_cell_top_z_m",
        0.0,
        "m",
        "z of the top of the cell as expected from the set-up (the fast approach stops above it)",
        -0.1,
        0.1,
    ),
    _P(
        "cell_top_std_m",
        5e-6,
        "m",
        "standard deviation of expected_cell_top_z_m: how well the set-up (the microscope) knows "
        "the cell top",
        0.0,
        1e-3,
    ),
    _P(
        "standoff_m",
        100e-6,
        "m",
        "height above the expected cell top where the fast approach ends (at rest) and the one "
        "constant-velocity or constant-acceleration pierce move starts",
        1e-6,
        10e-3,
    ),
    _P(
        "contact_window_k_sigma",
        5.0,
        "1",
        "the cell may be touched from this many cell_top_std_m above the expected cell top: the "
        "run's label (constant velocity or acceleration) is checked from there to the puncture",
        0.0,
        100.0,
    ),
    _P(
        "search_depth_m",
        500e-6,
        "m",
        "safety: how far below the expected cell top the pierce may go without a detected contact "
        "or puncture (else the run aborts); beyond the deepest puncture (the zebrafish model's "
        "reach is 400 um) plus the travel during the detection's delay",
        0.0,
        10e-3,
    ),
    _P(
        "dish_z_m",
        -1e-3,
        "m",
        "z of the dish plane the cell lies on (default: the default cell, top at 0, 1 mm high); "
        "no move aims below it, and the search and pierce depths must end above it",
        -0.1,
        0.1,
    ),
    # --- approach -----------------------------------------------------------------------------
    _P("approach_velocity_m_s", 2e-3, "m/s", "cruise speed of the fast approach", 1e-6, 0.05),
    _P(
        "approach_acceleration_m_s2",
        20e-3,
        "m/s^2",
        "acceleration of the fast approach and of the retract",
        1e-6,
        10.0,
    ),
    # --- contact detection from the force signal ------------------------------------------------
    _P(
        "baseline_min_samples",
        50,
        "1",
        "force samples needed during the approach before the baseline and noise are trusted",
        2,
        100000,
    ),
    _P(
        "contact_k_sigma",
        5.0,
        "1",
        "contact when the force rises above the baseline by this many noise standard deviations",
        0.5,
        1000.0,
    ),
    _P(
        "contact_force_floor_N",
        1e-6,
        "N",
        "smallest rise above the baseline that counts as contact (guards a noise-free signal)",
        0.0,
        1.0,
    ),
    _P(
        "contact_samples",
        5,
        "1",
        "consecutive samples above the contact threshold needed to declare contact",
        1,
        10000,
    ),
    # --- pierce
    # -----------------------------------------------------------------------------------
    _P(
        "pierce_mode",
        "velocity",
        "",
        "the paper's two injection modes: constant velocity or constant acceleration",
        choices=("velocity", "acceleration"),
    ),
    _P(
        "pierce_velocity_m_s", 1e-3, "m/s", "commanded pierce velocity (velocity mode)", 1e-6, 0.05
    ),
    _P(
        "pierce_max_velocity_m_s",
        5e-3,
        "m/s",
        "speed cap of the pierce in acceleration mode",
        1e-6,
        0.05,
    ),
    _P(
        "pierce_acceleration_m_s2",
        2e-3,
        "m/s^2",
        "commanded pierce acceleration (acceleration mode)",
        1e-6,
        10.0,
    ),
    _P(
        "pierce_ramp_acceleration_m_s2",
        0.05,
        "m/s^2",
        "acceleration from rest at the standoff to the pierce velocity (velocity mode); the ramp "
        "must end above the contact window",
        1e-6,
        100.0,
    ),
    _P(
        "max_pierce_depth_m",
        350e-6,
        "m",
        "safety (pierce overrun): depth below the online contact at which the run aborts without "
        "a puncture; the pierce move ends search_depth_m + max_pierce_depth_m below the expected "
        "cell top (never below dish_z_m); must be smaller than the cell's height "
        "(expected_cell_top_z_m - dish_z_m)",
        1e-6,
        10e-3,
    ),
    _P(
        "label_tolerance",
        0.01,
        "1",
        "relative tolerance of the run's label over the contact interval: the logged velocity "
        "(velocity mode) or acceleration (acceleration mode) against the commanded one",
        1e-6,
        0.5,
    ),
    # --- puncture detection
    # -----------------------------------------------------------------------
    _P(
        "puncture_drop_fraction",
        0.5,
        "1",
        "puncture when the force above the baseline falls below this fraction of its running peak",
        0.01,
        0.99,
    ),
    _P(
        "puncture_min_peak_N",
        5e-6,
        "N",
        "smallest force peak above the baseline that a drop can count as a puncture from",
        0.0,
        1.0,
    ),
    _P(
        "puncture_min_peak_k_sigma",
        10.0,
        "1",
        "the peak a drop counts from must also rise this many baseline noise deviations above the "
        "baseline (a noise excursion that crossed the contact threshold is not a loaded membrane)",
        0.0,
        1000.0,
    ),
    _P(
        "puncture_drop_k_sigma",
        6.0,
        "1",
        "the drop from the running peak must also exceed this many baseline noise deviations (a "
        "small early peak is not mistaken for a breakage by a noise dip)",
        0.0,
        1000.0,
    ),
    _P(
        "puncture_samples",
        3,
        "1",
        "consecutive samples below the drop threshold needed to declare a puncture",
        1,
        10000,
    ),
    _P(
        "early_stop",
        False,
        "",
        "stop the advance as soon as the live estimate says the tip has passed the predicted "
        "puncture with early_stop_probability and the force has fallen from its peak by "
        "early_stop_drop_k_sigma noise deviations (before the full drop above)",
    ),
    _P(
        "early_stop_probability",
        0.99,
        "1",
        "probability that the tip has passed the predicted puncture needed for an early stop",
        0.5,
        0.999999,
    ),
    _P(
        "early_stop_drop_k_sigma",
        3.0,
        "1",
        "an early stop needs the force this many baseline noise deviations below its running peak",
        0.0,
        1000.0,
    ),
    # --- retract --------------------------------------------------------------------------------
    _P(
        "retract_height_m",
        1e-3,
        "m",
        "the retract (normal or after an abort) goes to this height above the expected cell top",
        1e-6,
        0.03,
    ),
    _P("retract_velocity_m_s", 2e-3, "m/s", "cruise speed of the retract", 1e-6, 0.05),
    # --- safety ----------------------------------------------------------------------------------
    _P(
        "max_force_N",
        5e-3,
        "N",
        "safety limit: abort and retract when the force exceeds it",
        1e-9,
        10.0,
    ),
    _P(
        "force_timeout_s",
        0.1,
        "s",
        "abort and retract (\"force signal lost\") when no force sample arrived for this long "
        "while near the cell",
        1e-3,
        60.0,
    ),
    _P(
        "needle_timeout_s",
        0.1,
        "s",
        "abort (\"needle state lost\") when no needle state arrived for this long during a run",
        1e-3,
        60.0,
    ),
    _P(
        "max_input_age_s",
        1.0,
        "s",
        "abort (\"inputs late\") when a needle state or force sample judged during a run was "
        "taken longer ago than this (its header stamp against the node clock: a supervisor that "
        "falls behind its 1 kHz streams would judge the past); the heartbeat pauses too, so the "
        "stage brakes on its deadman",
        1e-3,
        60.0,
    ),
    _P(
        "move_response_timeout_s",
        2.0,
        "s",
        "abort when the stage has not accepted a move within this time",
        1e-3,
        60.0,
    ),
)

TABLE = ParameterTable("supervisor", SUPERVISOR_PARAMETERS)
SUPERVISOR_PARAMETER_SPECS = TABLE.specs

#: The node's own parameters (I/O, not thresholds).
NODE_PARAMETERS: tuple = (
    _P(
        "autostart",
        False,
        "",
        "start a run as soon as the needle state, the force and the stage "
        "action server are all there",
    ),
    _P(
        "log_dir",
        "injection_logs",
        "",
        "directory of the logs, a rosbag2 bag folder per run (created if missing)",
    ),
    _P(
        "log_name",
        "",
        "",
        "bag folder of the next run (empty: injection_<UTC time>; a .mcap suffix is dropped)",
    ),
    _P(
        "log_tail_s",
        0.3,
        "s",
        "keep logging this long after the run ends, then close the log",
        0.0,
        60.0,
    ),
    _P(
        "status_rate_Hz",
        10.0,
        "Hz",
        "rate of the periodic status (it is also sent on every " "phase change)",
        0.1,
        1000.0,
    ),
    _P("tick_rate_Hz", 200.0, "Hz", "rate of the timeout checks", 1.0, 10000.0),
    _P(
        "input_rate_Hz",
        500.0,
        "Hz",
        "rate at which the node takes every needle state and force sample that arrived (in order; "
        "one executor wake per batch instead of one per sample of the 1 kHz streams)",
        10.0,
        10000.0,
    ),
    _P(
        "estimate_rate_Hz",
        50.0,
        "Hz",
        "rate of the live puncture estimate on puncture_estimate, in the time of the force "
        "samples (0: no estimate)",
        0.0,
        1000.0,
    ),
    _P("stage_action", "move_stage", "", "name of the stage's MoveStage action"),
    _P(
        "stage_stop_service",
        "stage_node/stop",
        "",
        "the stage's emergency-stop Trigger service "
        "(relative names resolve in the supervisor's namespace, as every name of the graph)",
    ),
    _P(
        "stage_rejection_topic",
        "stage_node/move_rejected",
        "",
        "std_msgs/String topic where the stage explains a rejected goal",
    ),
    _P(
        "stage_heartbeat_topic",
        "stage_node/heartbeat",
        "",
        "std_msgs/Header topic renewing the stage's deadman lease",
    ),
    _P(
        "heartbeat_rate_Hz",
        50.0,
        "Hz",
        "rate of the heartbeat to the stage (its lease is at " "most 0.1 s; 20 Hz at the least)",
        20.0,
        1000.0,
    ),
    _P(
        "peer_nodes",
        "stage_node,sensor_node,model_node",
        "",
        "comma-separated nodes whose parameters go into the log's metadata (record name: the node "
        "name without its _node suffix)",
    ),
    _P("peer_timeout_s", 2.0, "s", "how long to wait for a peer's parameters", 0.01, 60.0),
    _P(
        "extra_metadata_json",
        "",
        "",
        "JSON object of further metadata records " "({record: {parameter: value}})",
    ),
    _P(
        "best_effort_inputs",
        False,
        "",
        "subscribe to needle_state and injection_force best effort "
        "(match a best-effort publisher)",
    ),
)


#: Both tables: every parameter the supervisor node declares.
NODE_TABLE = ParameterTable("supervisor node", SUPERVISOR_PARAMETERS + NODE_PARAMETERS)


def defaults_yaml(node_name: str = "supervisor_node") -> str:
    """``config/supervisor.yaml``: every default of both tables, documented."""
    return NODE_TABLE.yaml(node_name, "cell_injection/supervision/parameters.py")


def _check_cell_bounds(v: Mapping):
    """The depths are bounded by the cell: the slow approach and the pierce end above the dish."""
    height = v["expected_cell_top_z_m"] - v["dish_z_m"]
    if not height > 0:
        raise ParameterError("dish_z_m", v["dish_z_m"], "m", "must lie below "
                             f"expected_cell_top_z_m = {v['expected_cell_top_z_m']:g} m")
    for name in ("max_pierce_depth_m", "search_depth_m"):
        if not v[name] < height:
            raise ParameterError(name, v[name], "m", f"must be smaller than the cell's height "
                                 f"expected_cell_top_z_m - dish_z_m = {height:g} m")


class SupervisorParameters:
    """Validated values of :data:`SUPERVISOR_PARAMETERS`, read as attributes."""

    __slots__ = ("_values",)

    def __init__(self, **overrides):
        values = TABLE.complete(overrides)
        _check_cell_bounds(values)
        object.__setattr__(self, "_values", values)

    @classmethod
    def from_dict(cls, values: Mapping) -> "SupervisorParameters":
        return cls(**dict(values))

    def replace(self, **changes) -> "SupervisorParameters":
        return SupervisorParameters(**{**self._values, **changes})

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError("SupervisorParameters is immutable; use replace()")

    def as_dict(self) -> dict:
        return dict(self._values)

    def __repr__(self):
        return f"SupervisorParameters({self._values!r})"
