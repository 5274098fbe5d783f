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
