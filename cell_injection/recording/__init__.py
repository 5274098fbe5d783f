"""
recording layer: rosbag2 bags (MCAP, ros2 profile): writing, crash-safe, reading and recovery
without ROS.
"""

from .bag import BagWriter
from .reader import InjectionLog, LogReadError, read_log
from .schemas import LOGGED_TYPES, ros2msg_schema
from .writer import McapLogWriter, install_signal_handlers, metadata_record

__all__ = [
    "BagWriter",
    "InjectionLog",
    "LogReadError",
    "read_log",
    "LOGGED_TYPES",
    "ros2msg_schema",
    "McapLogWriter",
    "install_signal_handlers",
    "metadata_record",
]
