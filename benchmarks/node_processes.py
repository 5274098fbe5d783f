"""
Node processes for the ROS benchmarks: started on a domain of their own with loopback-only
discovery and their output in a file, stopped with SIGINT (SIGKILL after a timeout).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def node_argv(module: str, params=()) -> list:
    """``python -m MODULE --ros-args -p NAME:=VALUE ...`` for a node module."""
    argv = [sys.executable, "-m", module]
    if params:
        argv += ["--ros-args"] + [x for p in params for x in ("-p", p)]
    return argv


def start(argv, domain: int, log_dir, name: str):
    """Start ``argv``; (the process, its open output file ``<log_dir>/<name>.out``)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(log_dir))
    env.pop("ROS_LOCALHOST_ONLY", None)
    out = open(Path(log_dir) / f"{name}.out", "w")
    return subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT), out


def stop(proc, timeout_s: float = 10.0):
    """SIGINT, then SIGKILL after ``timeout_s``; the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
    return proc.returncode


def use_loopback(domain_id: int, log_prefix: str):
    """This process and the nodes it starts: loopback discovery on ``domain_id``, a ROS log dir."""
    import tempfile

    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id))
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix=log_prefix))


def run_demo(namespace: str, domain_id: int, log_dir: str, *demo_args) -> dict:
    """One ``cell-injection demo --json`` run in ``namespace``; its summary (or why it failed)."""
    import json

    cmd = [sys.executable, "-m", "cell_injection.cli", "demo", "--json", "--namespace", namespace,
           "--domain-id", str(domain_id), "--log-dir", log_dir, "--timeout-s", "120", *demo_args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    try:
        return json.loads(proc.stdout)
    except json.JSONDecodeError:
        return {"status": "failed", "reason": f"exit {proc.returncode}: {proc.stderr[-300:]}"}


class StatusListener:
    """
    Keeps the last values of every ``/diagnostics`` status whose name ends with ``suffix``, per
    node (hardware id), from a node of its own on ``domain_id``.
    """

    def __init__(self, domain_id: int, suffix: str, node_name: str):
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.suffix = suffix
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node(node_name, context=self.ctx)
        self.lock = threading.Lock()
        self.last = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 50)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on(self, msg):
        for s in msg.status:
            if s.name.endswith(self.suffix):
                with self.lock:
                    self.last[s.hardware_id] = {kv.key: kv.value for kv in s.values}

    def take(self, hardware_id: str):
        """The last values of ``hardware_id``'s status (None if none came), forgotten here."""
        with self.lock:
            return self.last.pop(hardware_id, None)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()
