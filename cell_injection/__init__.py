"""cell_injection: membrane-theory model of robotic cell microinjection, and its ROS 2 nodes."""

__version__ = "0.1.0"
