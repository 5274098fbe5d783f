"""Test fixture: the real ModelNode adapter serving the stand-in model of fake_cell_model.py.

Started as a subprocess by the cross-process test (``python test/fake_model_node.py``), so that
the DDS round trip between processes is tested without paying for a master-curve build.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from cell_injection.nodes.model_node import ModelNode
from fake_cell_model import fake_model_factory


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = ModelNode(model_factory=fake_model_factory)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
