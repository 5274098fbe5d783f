"""
Does a model rebuild stall the 1 kHz injection_force stream? (target: no gap > 5 ms from it).

stage_node (1 kHz, needle held 100 um inside the cell) and sensor_node run as processes; this
process records the arrival of every injection_force sample, and after a quiet window sets
``formulation`` on the sensor node (a new master curve: built aside, no disk cache) and records
until the new model is in service (the node logs "sensor rebuilt"). Compared: the largest gap
and the p99 interval in the quiet window and during the rebuild.

    .venv/bin/python benchmarks/ros_rebuild_stall.py [--formulation energy] [--quiet-s 5]

Writes benchmarks/results/ros_rebuild_stall.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--formulation", default="energy")
    ap.add_argument("--quiet-s", type=float, default=5.0)
    ap.add_argument("--timeout-s", type=float, default=180.0)
    ap.add_argument("--domain-id", type=int, default=163)
    ap.add_argument("--out", default=str(RESULTS / "ros_rebuild_stall"))
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="rebuild_")
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_LOG_DIR=tmp,
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", CELL_INJECTION_CACHE=tmp)
    env.pop("ROS_LOCALHOST_ONLY", None)
    stage = subprocess.Popen([sys.executable, "-m", "cell_injection.nodes.stage_node",
                              "--ros-args", "-p", "initial_position_m:=[0.0, 0.0, -0.0001]"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sensor_out = open(Path(tmp) / "sensor.out", "w")
    sensor = subprocess.Popen([sys.executable, "-m", "cell_injection.nodes.sensor_node"],
                              env=env, stdout=sensor_out, stderr=subprocess.STDOUT)
    try:
        return _measure(args, Path(tmp) / "sensor.out")
    finally:
        for p in (sensor, stage):
            p.terminate()
            p.wait(timeout=20)
        sensor_out.close()


def _measure(args, sensor_log):
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from geometry_msgs.msg import WrenchStamped

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    node = Node("rebuild_bench", context=ctx)
    lock, arrivals = threading.Lock(), []

    def on_force(_m):
        t = time.monotonic()
        with lock:
            arrivals.append(t)
    node.create_subscription(WrenchStamped, "injection_force", on_force, 1000, raw=True)
    cli = node.create_client(SetParameters, "sensor_node/set_parameters")
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    deadline = time.monotonic() + args.timeout_s
    while time.monotonic() < deadline and len(arrivals) < 2000:
        time.sleep(0.1)
    assert len(arrivals) >= 2000, "no injection_force stream"
    time.sleep(1.0)
    with lock:
        arrivals.clear()
    time.sleep(args.quiet_s)
    with lock:
        quiet = np.diff(np.array(arrivals))
        arrivals.clear()
    assert cli.wait_for_service(timeout_sec=10.0)
    n_rebuilt = sensor_log.read_text().count("sensor rebuilt")
    t_set = time.monotonic()
    req = SetParameters.Request(parameters=[
        Parameter("formulation", value=args.formulation).to_parameter_msg()])
    done = threading.Event()
    fut = cli.call_async(req)
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(30.0) and fut.result().results[0].successful, "change refused"
    answered_s = time.monotonic() - t_set

    def rebuilt():
        return sensor_log.read_text().count("sensor rebuilt") > n_rebuilt
    while time.monotonic() < deadline and not rebuilt():
        time.sleep(0.05)
    build_s = time.monotonic() - t_set
    time.sleep(0.5)
    with lock:
        during = np.diff(np.array(arrivals))
    ex.shutdown(timeout_sec=2.0)
    ctx.try_shutdown()

    def stats(d):
        return {"samples": int(d.size + 1), "rate_Hz": float(1.0 / d.mean()),
                "p99_interval_ms": float(np.percentile(d, 99) * 1e3),
                "max_gap_ms": float(d.max() * 1e3)}
    result = {"benchmark": "ros_rebuild_stall", "formulation": args.formulation,
              "set_parameters_answered_s": answered_s, "build_s": build_s,
              "quiet": stats(quiet), "during_rebuild": stats(during),
              "load_average": os.getloadavg()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    q, r = result["quiet"], result["during_rebuild"]
    lines = ["| window | samples | rate [Hz] | p99 interval [ms] | max gap [ms] |",
             "|---|---|---|---|---|",
             f"| quiet ({args.quiet_s:g} s) | {q['samples']} | {q['rate_Hz']:.0f} | "
             f"{q['p99_interval_ms']:.2f} | {q['max_gap_ms']:.1f} |",
             f"| rebuild to {args.formulation} ({build_s:.1f} s) | {r['samples']} | "
             f"{r['rate_Hz']:.0f} | {r['p99_interval_ms']:.2f} | {r['max_gap_ms']:.1f} |", "",
             f"set_parameters answered after {answered_s * 1e3:.0f} ms; load average "
             f"{result['load_average'][0]:.1f}"]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
