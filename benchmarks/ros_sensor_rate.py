"""
Achieved rate and jitter of injection_force at 1 kHz, with the model in the loop.

stage_node publishes needle_state at ``publish_rate_Hz`` (1 kHz) with the needle held inside
the cell (so every sample of sensor_node evaluates the cell model: deformation, C1(v, a), the
master-curve force and peak stress, then the PVDF chain); sensor_node answers each needle state
with an injection_force sample.  This process subscribes to both topics (raw, so decoding costs
nothing in the measurement) and records arrival times; the header stamps give the publishers'
own timing.  Target: 1 kHz sustained, p99 jitter <= 0.5 ms (jitter = |inter-arrival - 1 ms|).

stage_node publishes from a dedicated thread (``publish_mode`` 'thread', its default);
``--repeat N`` measures N times with fresh processes (the machine is shared: each run records the
load average and ``uptime``), ``--compare-timer`` then measures once more with the stage's
rclpy-timer mode.  The stage's own count of missed deadlines (logged on SIGINT) goes in the
results, and so does whether any node printed a traceback or an exception on SIGINT.

For comparison, ``--reference`` adds a third publisher that is not an rclpy timer: a dedicated
thread that sleeps to absolute 1 ms deadlines and publishes NeedleState on its own topic.  It
shows what a Python process can hold when the executor's timer is out of the loop.

Run: ``python benchmarks/ros_sensor_rate.py [--duration-s 10] [--repeat 2] [--compare-timer]
[--reference]``
Writes benchmarks/results/ros_sensor_rate.json ("topics": the first run; "runs": every run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import node_processes
from node_processes import start, stop

import numpy as np

HERE = Path(__file__).resolve().parent
RATE_HZ = 1000.0
TARGET_JITTER_P99_MS = 0.5


def node_argv(name, params):
    return node_processes.node_argv(f"cell_injection.nodes.{name}", params)


def interval_stats(t_s, period_s):
    t = np.asarray(t_s, float)
    if t.size < 3:
        return None
    dt = np.diff(t)
    jitter = np.abs(dt - period_s) * 1e3
    span = t[-1] - t[0]
    return {"messages": int(t.size), "rate_Hz": float((t.size - 1) / span) if span > 0 else None,
            "interval_p50_ms": float(np.percentile(dt, 50) * 1e3),
            "interval_p99_ms": float(np.percentile(dt, 99) * 1e3),
            "interval_max_ms": float(dt.max() * 1e3),
            "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)),
            "gaps_over_2ms": int(np.sum(dt > 2 * period_s))}


def latency_stats(ms):
    """Percentiles [ms] of a delay between two instants of each sample."""
    ms = np.asarray(ms, float)
    if ms.size == 0:
        return None
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}


# ------------------------------------------------------------------------------ reference
#: rclpy.experimental.EventsExecutor is left out: in this Jazzy build its spin() did not return
#: after the context shut down (the process had to be killed).
REFERENCE_MODES = ("thread", "timer-single", "timer-multi")


def reference_publisher(mode: str, duration_s: float):
    """
    A NeedleState publisher at 1 kHz on ``reference_state``, driven in one of three ways.

    - ``thread``: a dedicated thread sleeping to absolute 1 ms deadlines (no executor involved);
    - ``timer-single`` / ``timer-multi``: an rclpy timer spun by the SingleThreadedExecutor or
      the MultiThreadedExecutor.
    """
    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)
    from rclpy.node import Node

    from cell_injection_msgs.msg import NeedleState

    rclpy.init()
    node = Node("reference_publisher")
    pub = node.create_publisher(NeedleState, "reference_state", 10)
    msg = NeedleState()

    def publish():
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)

    stop_flag = threading.Event()
    if mode == "thread":
        def loop():
            period = 1.0 / RATE_HZ
            next_t = time.perf_counter()
            while not stop_flag.is_set():
                next_t += period
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                publish()

        th = threading.Thread(target=loop, daemon=True)
        th.start()
        try:
            time.sleep(duration_s)
        except KeyboardInterrupt:
            pass
        stop_flag.set()
        th.join(timeout=1.0)
    else:
        if mode == "timer-multi":
            ex = MultiThreadedExecutor()
        else:
            ex = SingleThreadedExecutor()
        node.create_timer(1.0 / RATE_HZ, publish)
        ex.add_node(node)
        # spin in the main thread; the context's shutdown (by this timer, or rclpy's SIGINT
        # handler) ends spin()
        killer = threading.Timer(duration_s, rclpy.try_shutdown)
        killer.daemon = True
        killer.start()
        try:
            ex.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        killer.cancel()
        rclpy.try_shutdown()
        return
    node.destroy_node()
    rclpy.try_shutdown()


# ------------------------------------------------------------------------------ measurement
class Recorder:
    """Arrival times and raw bytes of the topics it subscribes to, while ``recording`` is set."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile

        from cell_injection_msgs.msg import NeedleState, SimulationTruth
        from geometry_msgs.msg import WrenchStamped

        self.types = {"needle_state": NeedleState, "injection_force": WrenchStamped,
                      "simulation_truth": SimulationTruth, "reference_state": NeedleState}
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("rate_bench", context=self.ctx)
        self.lock = threading.Lock()
        self.recording = threading.Event()
        self.data = {k: [] for k in self.types}
        self.counts = {k: 0 for k in self.types}
        for topic, typ in self.types.items():
            self.node.create_subscription(
                typ, topic, self._callback(topic), QoSProfile(depth=1000), raw=True
            )
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def _callback(self, topic):
        def cb(raw, info):
            t, wall_ns = time.perf_counter(), time.time_ns()
            self.counts[topic] += 1
            if self.recording.is_set():
                with self.lock:
                    self.data[topic].append((t, raw, wall_ns, info["source_timestamp"],
                                             info["received_timestamp"]))
        return cb

    def wait_first(self, topic, procs, log_dir, timeout_s):
        t0 = time.monotonic()
        while self.counts[topic] == 0:
            for name, (p, _) in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited: "
                                       + (Path(log_dir) / f"{name}.out").read_text()[-3000:])
            if time.monotonic() - t0 > timeout_s:
                raise RuntimeError(
                    f"no {topic} message after {timeout_s:g} s (counts {self.counts}, "
                    f"spin thread alive: {self.thread.is_alive()})"
                )
            time.sleep(0.05)
        return time.monotonic() - t0

    def record(self, topics, warmup_s, duration_s):
        for k in topics:
            self.data[k] = []
        time.sleep(warmup_s)
        self.recording.set()
        time.sleep(duration_s)
        self.recording.clear()
        return {k: self.analyse(k) for k in topics if self.data[k]}

    def analyse(self, topic):
        from rclpy.serialization import deserialize_message

        samples = self.data[topic]
        msgs = [deserialize_message(s[1], self.types[topic]) for s in samples]
        stamps = sorted(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs)
        period = 1.0 / RATE_HZ
        wall, source, received = (np.array([s[k] for s in samples], np.int64) for k in (2, 3, 4))
        out = {"arrival": interval_stats([s[0] for s in samples], period),
               "stamps": interval_stats(stamps, period),
               # the DDS timestamps (system clock, one host): when the publisher wrote each
               # sample, when this process's DDS received it; the arrival is the callback
               "published": interval_stats(np.sort(source) * 1e-9, period),
               "dds_received": interval_stats(received * 1e-9, period),
               "latency_ms": {
                   "transport": latency_stats((received - source) * 1e-6),
                   "to_callback": latency_stats((wall - received) * 1e-6),
                   "stamp_to_published": latency_stats(
                       (np.sort(source) - np.round(np.array(stamps) * 1e9).astype(np.int64))
                       * 1e-6)}}
        if topic == "simulation_truth" and msgs:
            last = msgs[-1]
            out.update(in_contact=bool(last.in_contact), deformation_m=last.deformation_m,
                       true_force_N=last.true_force_n, c1_Pa=last.c1_pa,
                       max_stress_Pa=last.max_stress_pa)
        return out

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=2.0)


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def shutdown_report(text: str) -> dict:
    """What a node printed on SIGINT: the stage's publisher summary and any trouble."""
    out = {
        "clean": not any(
            w in text for w in ("Traceback", "xception", "Destroyable", "never awaited")
        )
    }
    m = re.search(r"publisher stopped: (\d+) messages, (\d+) deadlines missed", text)
    if m:
        out.update(published=int(m.group(1)), missed_deadlines=int(m.group(2)))
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc), NaN if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def measure(rec, args, stage_params, sensor_params, log_dir, label):
    """One run: fresh stage_node (and sensor_node) processes, warm-up, record, SIGINT."""
    run = {"label": label, "stage_params": stage_params, "uptime_before": uptime(),
           "load_average_before": os.getloadavg()}
    procs = {}
    try:
        procs["stage_node"] = start(node_argv("stage_node", stage_params), args.domain_id, log_dir,
                                    f"stage_node_{label}")
        topics = ["needle_state"]
        if not args.without_sensor:
            procs["sensor_node"] = start(node_argv("sensor_node", sensor_params), args.domain_id,
                                         log_dir, f"sensor_node_{label}")
            topics += ["simulation_truth", "injection_force"]
        run["startup_s"] = rec.wait_first(topics[-1], procs, log_dir, args.ready_timeout_s)
        cpu0, t0 = {name: cpu_seconds(p.pid) for name, (p, _) in procs.items()}, time.monotonic()
        run["topics"] = rec.record(topics, args.warmup_s, args.duration_s)
        span = time.monotonic() - t0
        # each node's share of one core over the warm-up and the measurement
        run["cpu_percent"] = {name: 100.0 * (cpu_seconds(p.pid) - cpu0[name]) / span
                              for name, (p, _) in procs.items()}
        run["load_average_after"] = os.getloadavg()
        run["uptime_after"] = uptime()
        run["exit_codes"] = {name: stop(p) for name, (p, _) in procs.items()}
    finally:
        for p, f in procs.values():
            stop(p)
            f.close()
    run["shutdown"] = {name: shutdown_report((Path(log_dir) / f"{name}_{label}.out").read_text())
                       for name in procs}
    for k in topics:
        rec.counts[k] = 0
    return run


def print_rows(title, topics):
    print(title)
    print(
        f"  {'topic':26s} {'clock':12s} {'msgs':>6s} {'rate Hz':>8s} {'p50 ms':>7s} "
        f"{'p99 ms':>7s} {'max ms':>7s} {'jit p99':>8s} {'gaps>2ms':>8s}"
    )
    for topic, r in topics.items():
        if "error" in r:
            print(f"  {topic:26s} not measured: {r['error']}")
            continue
        for clock in ("arrival", "dds_received", "published", "stamps"):
            s = r.get(clock)
            if s is None:
                continue
            print(
                f"  {topic:26s} {clock:12s} {s['messages']:6d} {s['rate_Hz']:8.1f} "
                f"{s['interval_p50_ms']:7.3f} {s['interval_p99_ms']:7.3f} "
                f"{s['interval_max_ms']:7.2f} "
                f"{s['jitter_p99_ms']:8.3f} {s['gaps_over_2ms']:8d}"
            )
        lat = r.get("latency_ms") or {}
        if lat:
            print(f"  {topic:26s} delays [ms] p50/p99/max: " + "; ".join(
                f"{k} {v['p50']:.3f}/{v['p99']:.3f}/{v['max']:.2f}"
                for k, v in lat.items() if v))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=2.0)
    ap.add_argument("--ready-timeout-s", type=float, default=900.0)
    ap.add_argument("--domain-id", type=int, default=96)
    ap.add_argument("--depth-um", type=float, default=100.0,
                    help="needle held this far inside the cell (model in the loop)")
    ap.add_argument("--without-sensor", action="store_true",
                    help="stage_node alone (isolates the 1 kHz timer of the stage)")
    ap.add_argument(
        "--reference",
        action="store_true",
        help="then measure reference publishers: a dedicated thread, and a timer under "
        "each rclpy executor",
    )
    ap.add_argument(
        "--repeat", type=int, default=1, help="measure this many times (fresh processes)"
    )
    ap.add_argument("--compare-timer", action="store_true",
                    help="then measure once with the stage's rclpy timer (publish_mode:=timer)")
    ap.add_argument("--stage-param", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument("--sensor-param", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument("--run-reference-publisher", nargs=2, metavar=("MODE", "SECONDS"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "results" / "ros_sensor_rate.json"))
    args = ap.parse_args(argv)
    if args.run_reference_publisher:
        reference_publisher(
            args.run_reference_publisher[0], float(args.run_reference_publisher[1])
        )
        return 0

    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    log_dir = tempfile.mkdtemp(prefix="bench_rate_")
    os.environ["ROS_LOG_DIR"] = log_dir

    cell_top_z = 0.0
    tip_z = cell_top_z - args.depth_um * 1e-6
    stage_params = [f"publish_rate_Hz:={RATE_HZ}", f"initial_position_m:=[0.0, 0.0, {tip_z!r}]"]
    stage_params += args.stage_param
    sensor_params = [f"cell_top_z_m:={cell_top_z!r}"] + args.sensor_param
    load_before = os.getloadavg()

    rec = Recorder(args.domain_id)
    procs = {}
    result = {"benchmark": "ros_sensor_rate",
              "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "platform": platform.platform(), "load_average_before": load_before},
              "rate_Hz": RATE_HZ, "duration_s": args.duration_s, "depth_um": args.depth_um,
              "sensor": not args.without_sensor, "stage_params": stage_params,
              "sensor_params": sensor_params, "runs": [], "reference": {}}
    try:
        for i in range(args.repeat):
            run = measure(rec, args, stage_params, sensor_params, log_dir, f"run{i + 1}")
            result["runs"].append(run)
        if args.compare_timer:
            run = measure(
                rec, args, stage_params + ["publish_mode:=timer"], sensor_params, log_dir, "timer"
            )
            result["runs"].append(run)
        first = result["runs"][0]
        result["topics"], result["exit_codes"] = first["topics"], first["exit_codes"]
        result["startup_s"] = first["startup_s"]
        if args.reference:
            for mode in REFERENCE_MODES:
                total = args.warmup_s + args.duration_s + 30.0
                procs = {
                    "reference": start(
                        [sys.executable, __file__, "--run-reference-publisher", mode, str(total)],
                        args.domain_id,
                        log_dir,
                        "reference",
                    )
                }
                try:
                    rec.wait_first("reference_state", procs, log_dir, 60.0)
                    got = rec.record(["reference_state"], args.warmup_s, args.duration_s)
                    result["reference"][mode] = got.get(
                        "reference_state", {"error": "no messages"}
                    )
                except RuntimeError as exc:
                    result["reference"][mode] = {"error": str(exc)[:300]}
                stop(procs["reference"][0])
                procs["reference"][1].close()
                procs = {}
                rec.counts["reference_state"] = 0
    finally:
        for p, f in procs.values():
            stop(p)
            f.close()
        rec.close()
    result["machine"]["load_average_after"] = os.getloadavg()

    print(
        f"1 kHz topics over {args.duration_s:g} s ({os.cpu_count()} CPUs); jitter = |interval - "
        "1 ms|; "
        f"arrival: this subscriber's callback, dds_received: its DDS layer, published: the "
        f"publisher's DDS write (source timestamp), stamps: the header stamps"
    )
    for run in result["runs"]:
        stage_sd = run["shutdown"].get("stage_node", {})
        missed = (f", stage missed {stage_sd['missed_deadlines']} of "
                  f"{stage_sd['published'] + stage_sd['missed_deadlines']} deadlines"
                  if "missed_deadlines" in stage_sd else "")
        clean = all(r["clean"] for r in run["shutdown"].values())
        cpu = ", ".join(f"{n} {c:.0f} %" for n, c in run.get("cpu_percent", {}).items())
        print_rows(
            f"{run['label']}: load {run['load_average_before'][0]:.2f} -> "
            f"{run['load_average_after'][0]:.2f}{missed}; SIGINT "
            f"{'clean' if clean else 'PRINTED ERRORS'} (exit {run['exit_codes']}); CPU of a "
            f"core: {cpu}",
            run["topics"],
        )
    if result["reference"]:
        print_rows("reference publishers (reference_state), one at a time:",
                   {f"reference {m}": r for m, r in result["reference"].items()})
    for run in result["runs"]:
        f = run["topics"].get("injection_force", {}).get("arrival")
        if not f:
            continue
        ok_rate = f["rate_Hz"] >= 0.99 * RATE_HZ
        ok_jit = f["jitter_p99_ms"] <= TARGET_JITTER_P99_MS
        print(
            f"{run['label']}: injection_force rate {f['rate_Hz']:.1f} Hz "
            f"({'met' if ok_rate else 'MISSED'}), p99 jitter {f['jitter_p99_ms']:.3f} ms (target "
            f"<= {TARGET_JITTER_P99_MS} ms: "
            + ("met" if ok_jit
               else "MISSED by %.3f ms" % (f["jitter_p99_ms"] - TARGET_JITTER_P99_MS)) + ")"
        )
        run["verdict"] = {"rate_met": ok_rate, "jitter_met": ok_jit}
    if result["runs"] and "verdict" in result["runs"][0]:
        result["verdict"] = result["runs"][0]["verdict"]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
