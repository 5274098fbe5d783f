"""Achieved rate and jitter of injection_force at 1 kHz, with the model in the loop.

stage_node publishes needle_state at ``publish_rate_hz`` (1 kHz) with the needle held inside
the cell (so every sample of sensor_node evaluates the cell model: deformation, C1(v, a), the
master-curve force and peak stress, then the PVDF chain); sensor_node answers each needle state
with an injection_force sample.  This process subscribes to both topics (raw, so decoding costs
nothing in the measurement) and records arrival times; the header stamps give the publishers'
own timing.  Target: 1 kHz sustained, p99 jitter <= 0.5 ms (jitter = |inter-arrival - 1 ms|).

For comparison, ``--reference`` adds a third publisher that is not an rclpy timer: a dedicated
thread that sleeps to absolute 1 ms deadlines and publishes NeedleState on its own topic.  It
shows what a Python process can hold when the executor's timer is out of the loop.

Run: ``python benchmarks/ros_sensor_rate.py [--duration-s 10] [--reference]``
Writes benchmarks/results/ros_sensor_rate.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RATE_HZ = 1000.0
TARGET_JITTER_P99_MS = 0.5


def start(argv, domain, log_dir, name):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=log_dir)
    env.pop("ROS_LOCALHOST_ONLY", None)
    out = open(Path(log_dir) / f"{name}.out", "w")
    return subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT), out


def stop(proc, timeout_s=10.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
    return proc.returncode


def node_argv(name, params):
    argv = [sys.executable, "-m", f"cell_injection.nodes.{name}"]
    if params:
        argv += ["--ros-args"] + [x for p in params for x in ("-p", p)]
    return argv


def interval_stats(t_s, period_s):
    t = np.asarray(t_s, float)
    if t.size < 3:
        return None
    dt = np.diff(t)
    jitter = np.abs(dt - period_s) * 1e3
    span = t[-1] - t[0]
    return {"messages": int(t.size), "rate_hz": float((t.size - 1) / span) if span > 0 else None,
            "interval_p50_ms": float(np.percentile(dt, 50) * 1e3),
            "interval_p99_ms": float(np.percentile(dt, 99) * 1e3),
            "interval_max_ms": float(dt.max() * 1e3),
            "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)),
            "gaps_over_2ms": int(np.sum(dt > 2 * period_s))}


# ------------------------------------------------------------------------------ reference
def reference_publisher(duration_s: float):
    """A NeedleState publisher on a dedicated thread with absolute 1 ms deadlines."""
    import rclpy
    from rclpy.node import Node

    from cell_injection_msgs.msg import NeedleState

    rclpy.init()
    node = Node("reference_publisher")
    pub = node.create_publisher(NeedleState, "reference_state", 10)
    stop_flag = threading.Event()

    def loop():
        period = 1.0 / RATE_HZ
        next_t = time.perf_counter()
        msg = NeedleState()
        while not stop_flag.is_set():
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        time.sleep(duration_s)
    except KeyboardInterrupt:
        pass
    stop_flag.set()
    th.join(timeout=1.0)
    node.destroy_node()
    rclpy.try_shutdown()


# ------------------------------------------------------------------------------ measurement
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=3.0)
    ap.add_argument("--ready-timeout-s", type=float, default=900.0)
    ap.add_argument("--domain-id", type=int, default=96)
    ap.add_argument("--depth-um", type=float, default=100.0,
                    help="needle held this far inside the cell (model in the loop)")
    ap.add_argument("--without-sensor", action="store_true",
                    help="stage_node alone (isolates the 1 kHz timer of the stage)")
    ap.add_argument("--reference", action="store_true", help="also measure a dedicated-thread publisher")
    ap.add_argument("--stage-param", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument("--sensor-param", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument("--run-reference-publisher", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "results" / "ros_sensor_rate.json"))
    args = ap.parse_args(argv)
    if args.run_reference_publisher:
        reference_publisher(args.run_reference_publisher)
        return 0

    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    log_dir = tempfile.mkdtemp(prefix="bench_rate_")
    os.environ["ROS_LOG_DIR"] = log_dir

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message

    from cell_injection_msgs.msg import InjectionForce, NeedleState

    cell_top_z = 0.0
    tip_z = cell_top_z - args.depth_um * 1e-6
    stage_params = [f"publish_rate_hz:={RATE_HZ}", f"initial_position_m:=[0.0, 0.0, {tip_z!r}]"]
    stage_params += args.stage_param
    sensor_params = [f"cell_top_z_m:={cell_top_z!r}"] + args.sensor_param

    procs = {}
    try:
        procs["stage_node"] = start(node_argv("stage_node", stage_params), args.domain_id, log_dir,
                                    "stage_node")
        if not args.without_sensor:
            procs["sensor_node"] = start(node_argv("sensor_node", sensor_params), args.domain_id,
                                         log_dir, "sensor_node")
        if args.reference:
            total = args.ready_timeout_s + args.warmup_s + args.duration_s + 5
            procs["reference"] = start([sys.executable, __file__, "--run-reference-publisher",
                                        str(total)], args.domain_id, log_dir, "reference")

        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=args.domain_id)
        node = Node("rate_bench", context=ctx)
        lock = threading.Lock()
        recording = threading.Event()
        data = {"needle_state": [], "injection_force": [], "reference_state": []}
        qos = QoSProfile(depth=1000)

        def recorder(topic):
            store = data[topic]

            def cb(raw):
                t = time.perf_counter()
                if recording.is_set():
                    with lock:
                        store.append((t, raw))
            return cb

        node.create_subscription(NeedleState, "needle_state", recorder("needle_state"), qos, raw=True)
        node.create_subscription(InjectionForce, "injection_force", recorder("injection_force"), qos,
                                 raw=True)
        if args.reference:
            node.create_subscription(NeedleState, "reference_state", recorder("reference_state"),
                                     qos, raw=True)
        seen = {"first": 0}
        ready_type, ready_topic = ((NeedleState, "needle_state") if args.without_sensor
                                   else (InjectionForce, "injection_force"))
        node.create_subscription(ready_type, ready_topic,
                                 lambda _m: seen.__setitem__("first", seen["first"] + 1), 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        th = threading.Thread(target=ex.spin, daemon=True)
        th.start()

        t0 = time.monotonic()
        while seen["first"] == 0:
            for name, (p, _) in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited: " + (Path(log_dir) / f"{name}.out").read_text()[-3000:])
            if time.monotonic() - t0 > args.ready_timeout_s:
                raise RuntimeError(f"no {ready_topic} message")
            time.sleep(0.1)
        startup_s = time.monotonic() - t0
        time.sleep(args.warmup_s)
        recording.set()
        time.sleep(args.duration_s)
        recording.clear()
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        ctx.try_shutdown()
    finally:
        codes = {name: stop(p) for name, (p, _) in procs.items()}
        for _, f in procs.values():
            f.close()

    period = 1.0 / RATE_HZ
    result = {"benchmark": "ros_sensor_rate",
              "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "platform": platform.platform(),
                          "load_average": os.getloadavg()},
              "rate_hz": RATE_HZ, "duration_s": args.duration_s, "depth_um": args.depth_um,
              "startup_s": startup_s, "sensor": not args.without_sensor,
              "stage_params": stage_params, "sensor_params": sensor_params, "exit_codes": codes, "topics": {}}
    types = {"needle_state": NeedleState, "injection_force": InjectionForce,
             "reference_state": NeedleState}
    for topic, samples in data.items():
        if not samples:
            continue
        arrival = [t for t, _ in samples]
        stamps = []
        extra = {}
        for _, raw in samples:
            msg = deserialize_message(raw, types[topic])
            stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        if topic == "injection_force":
            last = deserialize_message(samples[-1][1], InjectionForce)
            extra = {"in_contact": bool(last.in_contact), "deformation_m": last.deformation_m,
                     "true_force_N": last.true_force_n, "c1_Pa": last.c1_pa}
        result["topics"][topic] = {"arrival": interval_stats(arrival, period),
                                   "stamps": interval_stats(sorted(stamps), period), **extra}

    print(f"1 kHz topics over {args.duration_s:g} s ({os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}); jitter = |interval - 1 ms|")
    print(f"{'topic':17s} {'clock':8s} {'msgs':>6s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} "
          f"{'max ms':>7s} {'jit p99':>8s} {'gaps>2ms':>8s}")
    for topic, r in result["topics"].items():
        for clock in ("arrival", "stamps"):
            s = r[clock]
            if s is None:
                continue
            print(f"{topic:17s} {clock:8s} {s['messages']:6d} {s['rate_hz']:8.1f} "
                  f"{s['interval_p50_ms']:7.3f} {s['interval_p99_ms']:7.3f} {s['interval_max_ms']:7.2f} "
                  f"{s['jitter_p99_ms']:8.3f} {s['gaps_over_2ms']:8d}")
    f = result["topics"].get("injection_force", {}).get("arrival")
    if f:
        ok_rate = f["rate_hz"] >= 0.99 * RATE_HZ
        ok_jit = f["jitter_p99_ms"] <= TARGET_JITTER_P99_MS
        print(f"injection_force: rate {f['rate_hz']:.1f} Hz ({'met' if ok_rate else 'MISSED'}), "
              f"p99 jitter {f['jitter_p99_ms']:.3f} ms (target <= {TARGET_JITTER_P99_MS} ms: "
              f"{'met' if ok_jit else 'MISSED by %.3f ms' % (f['jitter_p99_ms'] - TARGET_JITTER_P99_MS)})")
        result["verdict"] = {"rate_met": ok_rate, "jitter_met": ok_jit}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
