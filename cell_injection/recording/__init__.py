"""recording layer: MCAP logs in the ros2 profile (writing, crash-safe, and ROS-free reading)."""

from .reader import InjectionLog, LogReadError, read_log
from .schemas import LOGGED_TYPES, ros2msg_schema
from .writer import METADATA_NAMES, McapLogWriter, install_signal_handlers, metadata_record

__all__ = ["InjectionLog", "LogReadError", "read_log", "LOGGED_TYPES", "ros2msg_schema",
           "METADATA_NAMES", "McapLogWriter", "install_signal_handlers", "metadata_record"]
