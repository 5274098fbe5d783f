"""
How far the needle goes when its commanding client falls silent (the stage's deadman).

A stage_node process (1 kHz, default limits, lease_s 0.1 s) runs a constant-velocity move
commanded from this process, which renews the lease at 50 Hz from a thread, then stops renewing
at a random instant during the cruise (what a SIGKILL of the supervisor does). From the recorded
needle states: the delay from the last heartbeat sent to the first braking sample, and the travel
from the last heartbeat to rest, against the bound v (lease + 5 ms) + v^2 / (2 a_max).

    .venv/bin/python benchmarks/ros_deadman_stop.py [--runs 20] [--velocities-mm-s 1,5]

Writes benchmarks/results/ros_deadman_stop.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
LEASE_S, A_MAX, Z0 = 0.1, 0.05, 0.002


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs per speed")
    ap.add_argument("--velocities-mm-s", default="1,5")
    ap.add_argument("--domain-id", type=int, default=161)
    ap.add_argument("--out", default=str(RESULTS / "ros_deadman_stop"))
    args = ap.parse_args(argv)

    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=tempfile.mkdtemp(prefix="deadman_"))
    env.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    stage = subprocess.Popen([sys.executable, "-m", "cell_injection.nodes.stage_node"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return _measure(args, stage)
    finally:                               # the stage never outlives the benchmark
        stage.terminate()
        stage.wait(timeout=10)


def _measure(args, stage):
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Header

    from cell_injection_msgs.action import MoveStage
    from cell_injection_msgs.msg import NeedleState
    from cell_injection.nodes.deadline_loop import DeadlineLoop

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    node = Node("deadman_bench", context=ctx)
    lock, states = threading.Lock(), []

    def on_state(m):
        with lock:
            states.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.position_m.z,
                           m.velocity_m_s.z, m.motion))

    node.create_subscription(NeedleState, "needle_state", on_state, 1000)
    pub = node.create_publisher(Header, "stage_node/heartbeat", 10)
    beating = threading.Event()
    last_sent = [0.0]

    def beat():
        if beating.is_set():
            msg = Header()
            msg.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
            last_sent[0] = msg.stamp.sec + 1e-9 * msg.stamp.nanosec
    loop = DeadlineLoop(beat, 0.02, name="heartbeat")
    loop.start()
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    client = ActionClient(node, MoveStage, "move_stage")
    assert client.wait_for_server(timeout_sec=60.0), "no stage"

    def send(goal):
        # rclpy drops a goal response that arrives before send_goal_async() has registered the
        # request ("Ignoring unexpected goal response"): sent again (the new goal supersedes)
        for _ in range(5):
            done = threading.Event()
            fut = client.send_goal_async(goal)
            fut.add_done_callback(lambda _f: done.set())
            if done.wait(2.0):
                assert fut.result().accepted, "the stage refused the move"
                return
        raise RuntimeError("no answer from the stage")

    rng = random.Random(13)
    rows, runs = [], []
    load_before = os.getloadavg()
    z = Z0
    with lock:
        states.clear()
    for v_mm_s in (float(x) for x in args.velocities_mm_s.split(",")):
        v = v_mm_s * 1e-3
        for k in range(args.runs):
            beating.set()
            if abs(z - Z0) > 1e-6:              # back to the start (a trapezoid, beating)
                back = MoveStage.Goal(profile=MoveStage.Goal.PROFILE_TRAPEZOID,
                                      velocity_m_s=5e-3, acceleration_m_s2=A_MAX,
                                      stop_at_target=True)
                back.target_m.z = Z0
                send(back)
                time.sleep(abs(z - Z0) / 5e-3 + 0.25)
            goal = MoveStage.Goal(profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY,
                                  velocity_m_s=v, acceleration_m_s2=A_MAX, stop_at_target=True)
            goal.target_m.z = Z0 - 1.5e-3
            send(goal)
            cruise = 1.5e-3 / v - 2 * v / A_MAX
            time.sleep(v / A_MAX + rng.uniform(0.1, 0.6) * cruise)
            beating.clear()                   # the client falls silent
            time.sleep(0.02)
            t_last = last_sent[0]
            time.sleep(LEASE_S + v / A_MAX + 1.0)      # the recorder may lag on a busy machine
            with lock:
                rec = [s for s in states if s[0] >= t_last - 0.05]
                states.clear()
            before = [s for s in rec if s[0] <= t_last]
            rest = [s for s in rec if s[0] > t_last and s[3] == NeedleState.MOTION_IDLE]
            braking = [s for s in rec if s[0] > t_last and s[3] == NeedleState.MOTION_STOPPING]
            if any(s[3] == NeedleState.MOTION_STOPPING for s in before):
                # a stall of this process or the stage's longer than the lease, before the
                # client fell silent: the deadman braked early (the safe side), nothing to measure
                runs.append({"speed_mm_s": v_mm_s, "error": "lease lapsed before the silence"})
                z = rec[-1][1] if rec else z
                continue
            if not before or not rest or not braking:
                runs.append({"speed_mm_s": v_mm_s, "error": "no samples around the lapse"})
                continue
            # where the tip was when the last heartbeat went out (the cruise carried on from
            # the last sample before it), and when the brake began (from the speed of the first
            # braking sample: it decelerates at a_max)
            t0, z0, vz0, _ = before[-1]
            z_last = z0 + vz0 * (t_last - t0)
            travel = abs(rest[0][1] - z_last)
            brake_start = braking[0][0] - (v - abs(braking[0][2])) / A_MAX
            bound = v * (LEASE_S + 0.005) + v * v / (2 * A_MAX)
            runs.append({"speed_mm_s": v_mm_s, "brake_delay_s": brake_start - t_last,
                         "travel_um": travel * 1e6, "bound_um": bound * 1e6,
                         "within_bound": travel <= bound + 0.5e-6})
            z = rest[0][1]
        rs = [r for r in runs if r["speed_mm_s"] == v_mm_s and "travel_um" in r]
        if rs:
            rows.append({"speed_mm_s": v_mm_s, "runs": len(rs),
                         "within_bound": sum(r["within_bound"] for r in rs),
                         "brake_delay_max_ms": 1e3 * max(r["brake_delay_s"] for r in rs),
                         "brake_delay_median_ms": 1e3 * sorted(
                             r["brake_delay_s"] for r in rs)[len(rs) // 2],
                         "travel_max_um": max(r["travel_um"] for r in rs),
                         "bound_um": rs[0]["bound_um"]})
    loop.stop()
    ex.shutdown(timeout_sec=2.0)
    ctx.try_shutdown()
    for row in rows:
        errs = [r["error"] for r in runs if r["speed_mm_s"] == row["speed_mm_s"] and "error" in r]
        row["early_lapses"] = errs.count("lease lapsed before the silence")
        row["unmeasured"] = len(errs) - row["early_lapses"]
    result = {"benchmark": "ros_deadman_stop", "lease_s": LEASE_S,
              "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "table": rows, "runs": runs}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["| speed [mm/s] | measured runs | within bound | brake delay median / max [ms] | "
             "travel max [um] | bound [um] | early lapses | unmeasured |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['speed_mm_s']:g} | {r['runs']} | {r['within_bound']} | "
              f"{r['brake_delay_median_ms']:.1f} / {r['brake_delay_max_ms']:.1f} | "
              f"{r['travel_max_um']:.1f} | {r['bound_um']:.1f} | {r['early_lapses']} | "
              f"{r['unmeasured']} |" for r in rows]
    lines.append("")
    lines.append(f"lease {LEASE_S} s; load average before {load_before[0]:.1f}, "
                 f"after {os.getloadavg()[0]:.1f}")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
