"""
Helpers shared by the ROS graph tests (imported by test/conftest.py and by tests).

- ``domain_id()``: the DDS domain of this pytest process, ``ROS_DOMAIN_ID`` (the base chosen by
  tools/test) plus the pytest-xdist worker number, so parallel workers never see each other.
- ``wait_future(fut, timeout_s)``: wait for an rclpy future that a background executor completes
  (never spin the node from the test thread: that moves it off the executor).
- ``wait_until(predicate, timeout_s)``: bounded polling for a condition set by callbacks.
- ``send_goal(client, goal)``: send an action goal from the client node's executor thread.
- ``NodeProcess``: start a node executable or ``python -m module`` in a subprocess with loopback
  discovery and a given domain id; stop it with SIGINT, falling back to SIGKILL.
- ``start_heartbeat(node)``: renew the stage's deadman lease from a test's client node.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time


def domain_id() -> int:
    base = int(os.environ.get("ROS_DOMAIN_ID", "42"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return base + int(worker[2:] or 0)


def wait_future(fut, timeout_s: float = 5.0):
    """Block until ``fut`` is done (bounded); return its result or raise TimeoutError."""
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout_s):
        raise TimeoutError(f"future not done after {timeout_s} s")
    return fut.result()


def send_goal(client, goal, feedback=None, timeout_s: float = 10.0):
    """
    ``client.send_goal_async`` called from the client node's executor thread, and its goal
    handle. Called from another thread, rclpy's ActionClient can take the server's answer before
    it has registered the request, drops it ("Ignoring unexpected goal response") and never
    completes the future.
    """
    async def _send():
        return await client.send_goal_async(goal, feedback_callback=feedback)

    executor = client._node.executor       # the node's executor (rclpy keeps no public handle)
    return wait_future(executor.create_task(_send), timeout_s)


def wait_until(predicate, timeout_s: float = 5.0, period_s: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` passes; return its last value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return bool(value)
        time.sleep(period_s)


def node_env(domain: int, **extra) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update({k: str(v) for k, v in extra.items()})
    return env


class NodeProcess:
    """
    A ROS node in a subprocess. Use as a context manager; ``stop()`` returns the exit code.

    ``cmd`` is an executable name on PATH (e.g. ``"stage_node"``), a module (``"-m pkg.mod"``) or a
    list. ROS arguments go in ``ros_args`` (e.g. ``["-p", "publish_rate_Hz:=100.0"]``).
    """

    def __init__(self, cmd, domain: int | None = None, ros_args=(), env=None):
        if isinstance(cmd, str):
            if cmd.startswith("-m "):
                argv = [sys.executable, "-m", cmd[3:].strip()]
            else:
                exe = shutil.which(cmd)
                if exe is None:
                    raise FileNotFoundError(f"executable {cmd!r} not on PATH")
                argv = [exe]
        else:
            argv = list(cmd)
        if ros_args:
            argv += ["--ros-args", *ros_args]
        self.argv = argv
        self.domain = domain_id() if domain is None else domain
        self._env = node_env(self.domain, **(env or {}))
        self.proc: subprocess.Popen | None = None

    def start(self) -> "NodeProcess":
        # Python's own SIGINT handler must be active in the child (it is: Popen does not ignore
        # SIGINT), so rclpy shuts down cleanly on stop().
        self.proc = subprocess.Popen(self.argv, env=self._env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        return self

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        return self.proc.returncode

    def output(self) -> str:
        """Everything the process printed (only after stop())."""
        if self.proc is None or self.proc.stdout is None:
            return ""
        try:
            return self.proc.stdout.read() or ""
        except ValueError:
            return ""

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False


#: what a run may abort for when the machine is loaded (a node stalled longer than the stage's
#: deadman lease or an input timeout; the supervisor behind its streams; contact detected late:
#: overrun, or none in the search): the safe outcomes, each named in the supervisor's reason
LOAD_ABORT_REASONS = ("deadman", "needle state lost", "force signal lost", "inputs late",
                      "pierce overrun", "no online contact")


def named_load_abort(summary: dict) -> bool:
    """True if a demo summary is an abort for one of LOAD_ABORT_REASONS, every node exiting 0."""
    reason = summary.get("reason") or ""
    return summary.get("status") == "aborted" and any(r in reason for r in LOAD_ABORT_REASONS)


def start_heartbeat(node, stage: str = "stage_node", rate_Hz: float = 50.0):
    """
    Renew the stage's deadman lease from ``node`` as a commanding client must (the supervisor
    does the same, from its own thread): a std_msgs/Header on ``<stage>/heartbeat`` at
    ``rate_Hz``. Returns the loop (``stop()`` it to let the lease lapse); it ends by itself when
    the node is destroyed.
    """
    from std_msgs.msg import Header

    from cell_injection.nodes.deadline_loop import DeadlineLoop

    pub = node.create_publisher(Header, f"{stage}/heartbeat", 10)
    msg, loop = Header(frame_id=node.get_name()), None

    def beat():
        try:
            msg.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
        except Exception:        # the node or its context went away: the client is gone
            loop.stop()

    loop = DeadlineLoop(beat, 1.0 / rate_Hz, name=f"heartbeat {node.get_name()}")
    loop.start()
    return loop
