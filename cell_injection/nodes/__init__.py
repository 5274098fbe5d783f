"""
ROS 2 adapters: one rclpy node per module, thin over the pure layers.

Importing this package changes nothing in the process. A node process started by
:func:`cell_injection.nodes.runtime.run_node` (every ``python -m cell_injection.nodes.*``, the
launch file, the demo) makes loopback-only DDS discovery its default
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment sets it): a lab that runs the
nodes on several machines widens it explicitly (see the README).
"""
