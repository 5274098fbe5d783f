"""
Samples lost on the 1 kHz needle_state stream: a reliable subscription against the
sensor-data profile (best effort, depth 5), both listening to the same stage node.

The stage node runs in its own process (``python -m cell_injection.nodes.stage_node``, 1 kHz,
its default publish mode) on a private domain with loopback discovery.  This process holds two
subscriber nodes, each spun by its own SingleThreadedExecutor thread: one with the recording
profile (:data:`cell_injection.topics.STREAM`, reliable, keep last 100), one with
:data:`cell_injection.topics.SENSOR_DATA`.  Over ``--duration`` seconds every needle-state stamp
either received is collected; a stamp one of them missed is a lost sample for it.  With
``--slow-ms`` each callback also sleeps that long (a subscriber that cannot keep up).

Run: ``python benchmarks/ros_stream_qos.py [--duration 10] [--slow-ms 0] [--domain-id 124]``
Writes benchmarks/results/ros_stream_qos.json (one entry per --slow-ms value run).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--slow-ms", type=float, default=0.0)
    ap.add_argument("--domain-id", type=int, default=124)
    args = ap.parse_args()

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from cell_injection import topics
    from cell_injection.nodes.qos import qos_profile
    from cell_injection_msgs.msg import NeedleState

    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    stage = subprocess.Popen([sys.executable, "-m", "cell_injection.nodes.stage_node"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    got = {"reliable": set(), "sensor_data": set()}
    recording = threading.Event()
    executors = []
    try:
        for name, qos in (("reliable", topics.STREAM), ("sensor_data", topics.SENSOR_DATA)):
            node = Node(f"qos_{name}", context=ctx)

            def cb(msg, seen=got[name]):
                if recording.is_set():
                    seen.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
                if args.slow_ms:
                    time.sleep(args.slow_ms * 1e-3)

            node.create_subscription(NeedleState, topics.NEEDLE_STATE.name, cb, qos_profile(qos))
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            threading.Thread(target=ex.spin, daemon=True).start()
            executors.append((ex, node))
        time.sleep(3.0)                                # discovery and warm-up
        recording.set()
        time.sleep(args.duration)
        recording.clear()
        time.sleep(0.5)
    finally:
        for ex, node in executors:
            ex.shutdown(timeout_sec=2.0)
            node.destroy_node()
        ctx.try_shutdown()
        stage.send_signal(signal.SIGINT)
        try:
            stage.wait(timeout=10)
        except subprocess.TimeoutExpired:
            stage.kill()
    union = got["reliable"] | got["sensor_data"]
    row = {"duration_s": args.duration, "slow_ms": args.slow_ms, "stamps_seen": len(union),
           "rate_Hz": len(union) / args.duration,
           "lost": {k: len(union - v) for k, v in got.items()},
           "load_average": os.getloadavg()}
    print(json.dumps(row, indent=2))
    out = HERE / "results" / "ros_stream_qos.json"
    rows = json.loads(out.read_text()) if out.exists() else []
    rows = [r for r in rows if r.get("slow_ms") != args.slow_ms] + [row]
    out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
