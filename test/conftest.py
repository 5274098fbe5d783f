"""
Shared pytest fixtures.

ROS fixtures (only usable where rclpy is installed; pure-layer tests never touch them):
- ``ros_context``: a fresh ``rclpy.Context`` per test on this worker's own DDS domain.
- ``spin``: ``spin(node)`` gives the node its own SingleThreadedExecutor in its own daemon thread
  (as the node processes run; a MultiThreadedExecutor collapses to a few Hz at times in these
  wheels, see cell_injection/nodes/runtime.py) and returns it; afterwards every node's ``close()``
  (if any) runs, the executors are shut down and the nodes destroyed.
- ``node_process``: factory for :class:`rosutil.NodeProcess` (a node in a subprocess on the same
  domain, loopback discovery); every started process is stopped (SIGINT, then SIGKILL) afterwards.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # make test/rosutil.py importable from tests

import rosutil  # noqa: E402

# Every ROS process the tests start stays on the loopback interface and logs to a temp dir, also
# when pytest is run directly instead of through tools/test.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="cell_injection_roslog_"))
os.environ.setdefault("MPLBACKEND", "Agg")
if os.environ.get("VIRTUAL_ENV") and not os.environ.get("AMENT_PREFIX_PATH"):
    os.environ["AMENT_PREFIX_PATH"] = os.environ["VIRTUAL_ENV"]


@pytest.fixture
def ros_domain_id() -> int:
    return rosutil.domain_id()


@pytest.fixture
def ros_context(ros_domain_id):
    rclpy = pytest.importorskip("rclpy")
    ctx = rclpy.Context()                       # never the global context
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


@pytest.fixture
def spin(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    from cell_injection.nodes.rebuild import SWITCH_INTERVAL_S

    sys.setswitchinterval(SWITCH_INTERVAL_S)     # as in the node processes (nodes/runtime.py)
    spun = []         # (node, executor, thread)
    stop = threading.Event()

    def run(ex):
        # a loop of our own, so that the executor is shut down only once its thread has left
        # it (rclpy's shutdown() beside a running spin() can pull the executor's guard condition
        # from under a callback: "'NoneType' object has no attribute 'trigger'")
        while not stop.is_set() and ros_context.ok():
            ex.spin_once(timeout_sec=0.05)

    def add(node):
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(node)
        th = threading.Thread(target=run, args=(ex,), daemon=True,
                              name=f"spin {node.get_name()}")
        th.start()
        spun.append((node, ex, th))
        return node

    yield add
    for node, _, _ in spun:
        close = getattr(node, "close", None)
        if close is not None:
            close()
    time.sleep(0.05)              # finished goals and answers go out
    stop.set()
    for node, _, th in spun:
        th.join(timeout=2.0)
        assert not th.is_alive(), f"executor thread of {node.get_name()} did not stop"
    for node, ex, _ in spun:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()


@pytest.fixture
def node_process(ros_domain_id):
    started = []

    def start(cmd, ros_args=(), env=None):
        p = rosutil.NodeProcess(cmd, domain=ros_domain_id, ros_args=ros_args, env=env)
        started.append(p)
        return p.start()

    yield start
    for p in started:
        p.stop()
