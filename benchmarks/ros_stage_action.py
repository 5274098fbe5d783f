"""
MoveStage action latency and needle_state rate of stage_node, across processes.

stage_node runs in its own process (loopback discovery, its own domain). This process sends N
short trapezoid moves (0.1 mm, the stage limits) one after the other and records:
- accept latency: send_goal_async -> goal accepted;
- result lag: the result arrival minus the plan's own duration after acceptance (what the
  feedback loop and the action round trip add to the kinematics);
- reject latency: a goal breaking the velocity limit -> rejection;
and, meanwhile, the arrival rate and inter-arrival jitter of needle_state at 1 kHz.

Run: ``python benchmarks/ros_stage_action.py [--moves 20]`` (inside tools/setup-env's venv).
Writes benchmarks/results/ros_stage_action.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def wait(fut, timeout_s=10.0):
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout_s):
        raise TimeoutError("no answer from stage_node")
    return fut.result()


def pct(x, q):
    return float(np.percentile(np.asarray(x) * 1e3, q))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--moves", type=int, default=20)
    ap.add_argument(
        "--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "77")) + 3
    )
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node

    from cell_injection.motion import StageLimits, StageSimulator
    from cell_injection_msgs.action import MoveStage
    from cell_injection_msgs.msg import NeedleState

    log_dir = tempfile.mkdtemp(prefix="bench_stage_")
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(args.domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_LOG_DIR=log_dir,
    )
    env.pop("ROS_LOCALHOST_ONLY", None)
    exe = shutil.which("stage_node") or sys.executable
    cmd = [exe] if exe != sys.executable else [exe, "-m", "cell_injection.nodes.stage_node"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    ex = MultiThreadedExecutor(num_threads=4, context=ctx)
    node = Node("bench_stage_client", context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    arrivals = []
    node.create_subscription(
        NeedleState, "needle_state", lambda _m: arrivals.append(time.perf_counter()), 1000
    )
    client = ActionClient(node, MoveStage, "move_stage")
    results = {}
    try:
        if not client.wait_for_server(timeout_sec=30.0):
            raise TimeoutError("stage_node did not come up")
        lim = StageLimits()
        accept, lag, reject = [], [], []
        z_hi, z_lo = 0.002, 0.0019
        t_rate0 = time.perf_counter()
        for i in range(args.moves):
            z = z_lo if i % 2 == 0 else z_hi
            g = MoveStage.Goal(profile=0, velocity_m_s=lim.max_velocity_m_s,
                               acceleration_m_s2=lim.max_acceleration_m_s2, stop_at_target=True)
            g.target_m.z = z
            # the plan's duration from rest, computed by the same pure kinematics
            sim = StageSimulator(lim, position_m=(0.0, 0.0, z_hi if z == z_lo else z_lo))
            duration = sim.check_move((0.0, 0.0, z)).duration_s
            t0 = time.perf_counter()
            handle = wait(client.send_goal_async(g))
            t1 = time.perf_counter()
            assert handle.accepted
            res = wait(handle.get_result_async())
            t2 = time.perf_counter()
            assert res.result.success, res.result.message
            accept.append(t1 - t0)
            lag.append(t2 - t1 - duration)
            bad = MoveStage.Goal(profile=0, velocity_m_s=1.0, acceleration_m_s2=0.01)
            t0 = time.perf_counter()
            h = wait(client.send_goal_async(bad))
            reject.append(time.perf_counter() - t0)
            assert not h.accepted
        t_rate1 = time.perf_counter()
        arr = np.array([t for t in arrivals if t_rate0 <= t <= t_rate1])
        dt = np.diff(arr)
        results = {
            "moves": args.moves,
            "accept_latency_ms": {"p50": pct(accept, 50), "p99": pct(accept, 99)},
            "result_lag_ms": {"p50": pct(lag, 50), "p99": pct(lag, 99)},
            "reject_latency_ms": {"p50": pct(reject, 50), "p99": pct(reject, 99)},
            "needle_state_rate_Hz": float(len(arr) / (t_rate1 - t_rate0)),
            "needle_state_jitter_ms": {
                "p50": pct(np.abs(dt - 1e-3), 50),
                "p99": pct(np.abs(dt - 1e-3), 99),
            },
            "machine": {
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
                "loadavg_1min": os.getloadavg()[0],
            },
        }
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        ctx.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        shutil.rmtree(log_dir, ignore_errors=True)

    print(f"{'quantity':<28}{'p50':>10}{'p99':>10}")
    for key in (
        "accept_latency_ms",
        "result_lag_ms",
        "reject_latency_ms",
        "needle_state_jitter_ms",
    ):
        print(f"{key:<28}{results[key]['p50']:>10.3f}{results[key]['p99']:>10.3f}")
    print(f"{'needle_state_rate_Hz':<28}{results['needle_state_rate_Hz']:>10.1f}")
    out = HERE / "results" / "ros_stage_action.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
