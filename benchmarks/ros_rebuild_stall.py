"""
Does a model rebuild stall the 1 kHz injection_force stream? (target: no gap > 5 ms from it).

stage_node (1 kHz, needle held ``--depth-um`` inside the cell, within every formulation's
reach) and sensor_node run as processes; this process records the arrival of every
injection_force sample, and after a quiet window sets ``formulation`` on the sensor node (a new
master curve: built aside in a build process, no disk cache) and records until the new model
is in service (the node logs "sensor rebuilt"), then a second quiet window as long as the
rebuild. Compared: the largest gap and the p99 interval in
the quiet windows and during the rebuild, and where the rebuild's CPU went (the sensor process
itself against its finished child processes, from /proc/PID/stat). Gaps are given by arrival
at this process and by the sensor's own DDS writes (the samples' source timestamps), so that a
receiver's own scheduling is told apart from the sensor's. One fresh pair of node
processes per formulation.

    .venv/bin/python benchmarks/ros_rebuild_stall.py [--formulation energy paper] [--quiet-s 5]

Writes benchmarks/results/ros_rebuild_stall.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import node_processes  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> tuple[float, float]:
    """(the process's own CPU, its reaped children's CPU) [s] from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    utime, stime, cutime, cstime = (int(x) for x in fields[11:15])
    return (utime + stime) * _TICK_S, (cutime + cstime) * _TICK_S


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--formulation", nargs="+", default=["energy", "paper"])
    ap.add_argument("--quiet-s", type=float, default=5.0)
    ap.add_argument("--depth-um", type=float, default=250.0)
    ap.add_argument("--timeout-s", type=float, default=300.0)
    ap.add_argument("--domain-id", type=int, default=163)
    ap.add_argument("--out", default=str(RESULTS / "ros_rebuild_stall"))
    args = ap.parse_args(argv)
    node_processes.use_loopback(args.domain_id, "rebuild_")
    runs = [one_run(args, f) for f in args.formulation]
    result = {"benchmark": "ros_rebuild_stall", "runs": runs,
              "command": "benchmarks/ros_rebuild_stall.py " + " ".join(argv or sys.argv[1:])}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["arrival: at this process's callback; published: the sensor's DDS writes (source "
             "timestamps)", "",
             "| formulation | window | samples | rate [Hz] | p99 interval [ms] | max gap [ms] "
             "| published: p99 interval [ms] | max gap [ms] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        for label, key in ((f"quiet before ({args.quiet_s:g} s)", "quiet"),
                           (f"rebuild ({r['build_s']:.1f} s)", "during_rebuild"),
                           ("quiet after (as long)", "quiet_after")):
            w = r[key]
            lines.append(f"| {r['formulation']} | {label} | {w['samples']} | {w['rate_Hz']:.0f} "
                         f"| {w['p99_interval_ms']:.2f} | {w['max_gap_ms']:.1f} "
                         f"| {w['published_p99_interval_ms']:.2f} "
                         f"| {w['published_max_gap_ms']:.1f} |")
    lines.append("")
    for r in runs:
        lines.append(f"{r['formulation']}: set_parameters answered after "
                     f"{r['set_parameters_answered_s'] * 1e3:.0f} ms; CPU during the rebuild: "
                     f"sensor process {r['sensor_cpu_s']['during_rebuild']:.2f} s "
                     f"({r['sensor_cpu_s']['quiet']:.2f} s in the quiet window), its build "
                     f"processes {r['build_process_cpu_s']:.2f} s; load average "
                     f"{r['load_average'][0]:.1f}; largest gaps [s after the set, ms]: "
                     f"{r['largest_gaps_during_rebuild_s_ms']}")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def one_run(args, formulation):
    tmp = tempfile.mkdtemp(prefix="rebuild_")
    os.environ["CELL_INJECTION_CACHE"] = tmp           # no disk cache: a real build
    stage, stage_out = node_processes.start(
        node_processes.node_argv("cell_injection.nodes.stage_node",
                                 [f"initial_position_m:=[0.0, 0.0, {-args.depth_um * 1e-6!r}]"]),
        args.domain_id, tmp, "stage")
    sensor, sensor_out = node_processes.start(
        node_processes.node_argv("cell_injection.nodes.sensor_node"), args.domain_id, tmp,
        "sensor")
    try:
        return _measure(args, formulation, sensor.pid, Path(tmp) / "sensor.out")
    finally:
        for p, out in ((sensor, sensor_out), (stage, stage_out)):
            node_processes.stop(p)
            out.close()


def _measure(args, formulation, sensor_pid, sensor_log):
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from geometry_msgs.msg import WrenchStamped

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    node = Node("rebuild_bench", context=ctx)
    lock, arrivals, published = threading.Lock(), [], []      # [s]; [ns] (the sensor's write)

    def on_force(_m, info):
        t = time.monotonic()
        with lock:
            arrivals.append(t)
            published.append(info["source_timestamp"])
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

    def window(duration_s):
        """The arrival intervals [s] and the sensor's CPU [s] over the next ``duration_s``."""
        clear()
        cpu0 = cpu_s(sensor_pid)[0]
        time.sleep(duration_s)
        return intervals(), cpu_s(sensor_pid)[0] - cpu0

    def clear():
        with lock:
            arrivals.clear()
            published.clear()

    def intervals():
        """(arrival intervals, intervals of the sensor's DDS writes) [s] so far."""
        with lock:
            return np.diff(np.array(arrivals)), np.diff(np.sort(published)) * 1e-9
    quiet, quiet_cpu = window(args.quiet_s)
    assert cli.wait_for_service(timeout_sec=10.0)
    n_rebuilt = sensor_log.read_text().count("sensor rebuilt")
    cpu0, children0 = cpu_s(sensor_pid)
    clear()
    t_set = time.monotonic()
    req = SetParameters.Request(parameters=[
        Parameter("formulation", value=formulation).to_parameter_msg()])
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
    assert rebuilt(), f"no rebuild within {args.timeout_s:g} s"
    during = intervals()
    with lock:                    # when the largest gaps of the rebuild began [s after the set]
        t_arr = np.array(arrivals)
        t_pub = np.sort(published) * 1e-9
    largest = {
        "arrival": [[round(float(t_arr[i] - t_set), 3), round(float(during[0][i]) * 1e3, 1)]
                    for i in np.argsort(during[0])[-5:][::-1]],
        "published": [[round(float(t_pub[i] - t_pub[0]), 3), round(float(during[1][i]) * 1e3, 1)]
                      for i in np.argsort(during[1])[-5:][::-1]]}
    cpu1, children1 = cpu_s(sensor_pid)
    after, _ = window(build_s)
    ex.shutdown(timeout_sec=2.0)
    ctx.try_shutdown()

    def stats(d):
        d, w = d
        assert d.size > 0, "no injection_force in the window (the needle outside the model?)"
        return {"samples": int(d.size + 1), "rate_Hz": float(1.0 / d.mean()),
                "p99_interval_ms": float(np.percentile(d, 99) * 1e3),
                "max_gap_ms": float(d.max() * 1e3),
                "published_p99_interval_ms": float(np.percentile(w, 99) * 1e3),
                "published_max_gap_ms": float(w.max() * 1e3)}
    return {"formulation": formulation, "set_parameters_answered_s": answered_s,
            "build_s": build_s, "quiet": stats(quiet), "during_rebuild": stats(during),
            "quiet_after": stats(after),
            "largest_gaps_during_rebuild_s_ms": largest,
            "sensor_cpu_s": {"quiet": quiet_cpu, "quiet_window_s": args.quiet_s,
                             "during_rebuild": cpu1 - cpu0},
            "build_process_cpu_s": children1 - children0, "load_average": os.getloadavg(),
            "benchmark_niceness": os.getpriority(os.PRIO_PROCESS, 0)}


if __name__ == "__main__":
    sys.exit(main())
