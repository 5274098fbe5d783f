"""
The stage node's parameters: one table drives ROS declaration, validation, config/stage.yaml
and the documentation. Pure Python (no ROS import).
"""

from __future__ import annotations

from typing import Mapping

from ..parameter_table import ParameterSpec, ParameterTable
from .limits import StageLimits

_P = ParameterSpec

#: The dish plane under the default cell: its top at z = 0 (the sensor's cell_top_z_m default)
#: minus its diameter (2 x the default cell_radius_um = 500 um); a test keeps the two in step.
DEFAULT_DISH_Z_M = -1e-3

#: Every parameter of the stage node (defaults: the Section 5 set-up, 30 mm travel per axis).
STAGE_PARAMETERS: tuple = (
    _P("publish_rate_Hz", 1000.0, "Hz", "rate of needle_state messages", 1.0, 10000.0),
    # 'thread': a dedicated thread publishing to absolute deadlines; 'timer': an rclpy timer, each
    # tick an executor wake that rebuilds the node's wait set (with the four nodes at 1 kHz the
    # stage took 63 % of a core with the timer, 30 % with the thread; nodes/input_thread.py)
    _P(
        "publish_mode",
        "thread",
        "",
        "what drives the needle_state publisher",
        read_only=True,
        choices=("thread", "timer"),
    ),
    _P(
        "feedback_rate_Hz",
        50.0,
        "Hz",
        "rate of MoveStage feedback during a move",
        1.0,
        1000.0,
    ),
    _P(
        "travel_lower_m",
        [-0.015, -0.015, -0.015],
        "m",
        "lower travel limit of each axis (x, y, z)",
        -1.0,
        1.0,
    ),
    _P(
        "travel_upper_m",
        [0.015, 0.015, 0.015],
        "m",
        "upper travel limit of each axis (x, y, z); must exceed the lower one",
        -1.0,
        1.0,
    ),
    _P(
        "initial_position_m",
        [0.0, 0.0, 0.002],
        "m",
        "position of the needle tip at start-up (inside the travel limits)",
        -1.0,
        1.0,
        read_only=True,
    ),
    _P("max_velocity_m_s", 5e-3, "m/s", "speed limit along the path of a move", 1e-9, 1.0),
    _P(
        "max_acceleration_m_s2",
        5e-2,
        "m/s^2",
        "acceleration limit; also the deceleration of an emergency stop",
        1e-9,
        100.0,
    ),
    _P(
        "max_jerk_m_s3",
        2.0,
        "m/s^3",
        "jerk limit of a sampled trajectory (MoveStage PROFILE_TRAJECTORY; the other profiles "
        "are constant-acceleration segments)",
        1e-6,
        1e6,
    ),
    _P(
        "encoder_resolution_m",
        0.25e-6,
        "m",
        "step of the reported position (the stage's positioning accuracy)",
        1e-12,
        1e-3,
    ),
    _P(
        "dish_z_m",
        DEFAULT_DISH_Z_M,
        "m",
        "hard floor: z of the dish plane the cell lies on (cell top minus the cell diameter); no "
        "move, stop or lease brake takes the tip below it",
        -1.0,
        1.0,
    ),
    _P(
        "lease_s",
        0.1,
        "s",
        "deadman lease of every move: the commanding client renews it on ~/heartbeat; when no "
        "heartbeat came for this long the stage brakes to rest at max_acceleration_m_s2",
        0.005,
        0.1,
    ),
    _P("frame_id", "stage", "", "frame_id of the published needle_state"),
)

TABLE = ParameterTable("stage node", STAGE_PARAMETERS)
STAGE_PARAMETER_SPECS = TABLE.specs
LIMIT_KEYS = ("travel_lower_m", "travel_upper_m", "max_velocity_m_s", "max_acceleration_m_s2",
              "max_jerk_m_s3", "encoder_resolution_m", "dish_z_m")


def defaults() -> dict:
    return TABLE.defaults()


def validate(values: Mapping) -> dict:
    """Check each value against the table (unknown names refused); a typed copy."""
    return TABLE.validate(values)


def build_limits(values: Mapping) -> StageLimits:
    """The StageLimits the (complete or partial) parameter values describe."""
    v = TABLE.complete(values)
    return StageLimits(lower_m=tuple(v["travel_lower_m"]), upper_m=tuple(v["travel_upper_m"]),
                       max_velocity_m_s=v["max_velocity_m_s"],
                       max_acceleration_m_s2=v["max_acceleration_m_s2"],
                       max_jerk_m_s3=v["max_jerk_m_s3"],
                       encoder_resolution_m=v["encoder_resolution_m"], dish_z_m=v["dish_z_m"])


def defaults_yaml(node_name: str = "stage_node") -> str:
    """``config/stage.yaml``: the ROS parameter file with every default, documented."""
    return TABLE.yaml(node_name, "cell_injection/motion/parameters.py")
