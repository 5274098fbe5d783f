"""
The supervisor node's live estimate on the graph: its cost, its rate, and what it does to the
1 kHz streams.

Runs the full demo (the four nodes as processes, 1 kHz, a 1 mm/s injection of the zebrafish
preset) ``--runs`` times with the estimate on (``estimate_rate_Hz`` 50) and as many times off
(0), alternating.  From each run's log: the latency of every ``injection_force`` and
``needle_state`` sample at the supervisor (the log time, taken in the subscription callback,
less the header stamp, the stage's): p50, p99, max; the rate the supervisor received each at;
and, with the estimate on, the estimates
logged, their spacing in sample time, the statuses, and the prediction at the last update before
the membrane broke against the truth.  From the supervisor's ``/diagnostics`` ("live estimate"):
the cost of an update, wall and CPU.  On against off: each mode's median and range over its
runs, and the paired difference of the interleaved runs (run k on less run k off), so a
difference is read against the run-to-run spread.

    .venv/bin/python benchmarks/ros_live_estimate.py [--runs 5] [--domain-id 93]

Writes benchmarks/results/ros_live_estimate.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

from node_processes import StatusListener, run_demo, use_loopback

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"
COST_KEYS = ("update_ms_median", "update_ms_max", "update_cpu_ms_median", "update_cpu_ms_max",
             "estimates")


def _latencies(bag):
    """Per topic: log time less header stamp [ms] of every message (in log order)."""
    from mcap.reader import make_reader

    from cell_injection.recording.bag import bag_paths

    out = {}
    with open(bag_paths(bag)[0], "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/injection_force", "/needle_state"]):
            sec, nsec = struct.unpack_from("<iI", message.data, 4)
            out.setdefault(channel.topic, []).append(
                (message.log_time - (sec * 1_000_000_000 + nsec)) * 1e-6)
    return {t: np.asarray(v) for t, v in out.items()}


def _rates(bag):
    """
    Per topic: the rate the supervisor received it at [Hz], messages over the span of their
    log times (the run, from the start to the log's close).
    """
    from mcap.reader import make_reader

    from cell_injection.recording.bag import bag_paths

    times = {}
    with open(bag_paths(bag)[0], "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/injection_force", "/needle_state"]):
            times.setdefault(channel.topic, []).append(message.log_time)
    return {t: (len(v) - 1) / ((max(v) - min(v)) * 1e-9) for t, v in times.items() if len(v) > 1}


def _estimates(bag):
    from cell_injection.recording.reader import read_log

    log = read_log(bag)
    est, truth = log.estimate, log.truth
    if est is None or len(est) < 2:
        return {"estimates": 0 if est is None else len(est)}
    rec = {"estimates": len(est),
           "spacing_ms_mean": float(np.mean(np.diff(est.stamp_ns))) * 1e-6,
           "spacing_ms_max": float(np.max(np.diff(est.stamp_ns))) * 1e-6,
           "statuses": {s: est.status.count(s) for s in sorted(set(est.status))}}
    k = np.flatnonzero(truth.punctured)
    if k.size:
        t_break, d_true = truth.stamp_ns[k[0]], float(truth.deformation_m[k[0] - 1])
        ok = [i for i in range(len(est)) if est.status[i] == "ok" and est.stamp_ns[i] < t_break]
        if ok:
            i = ok[-1]
            rec.update(true_deformation_um=1e6 * d_true,
                       predicted_um=1e6 * float(est.puncture_deformation_m[i]),
                       interval_um=[1e6 * float(est.puncture_deformation_low_m[i]),
                                    1e6 * float(est.puncture_deformation_high_m[i])])
    return rec


AB_KEYS = (("needle_state_rate_Hz", "needle_state received [Hz]"),
           ("injection_force_rate_Hz", "injection_force received [Hz]"),
           ("injection_force_latency_ms_p50", "force latency p50 [ms]"),
           ("injection_force_latency_ms_p99", "force latency p99 [ms]"),
           ("needle_state_latency_ms_p50", "needle-state latency p50 [ms]"))


def _ab(runs) -> dict:
    """
    Estimate on against off, per metric: each mode's runs (median, min, max) and the paired
    differences of the interleaved runs (on k less off k: median, min, max).
    """
    on = [r for r in runs if r["estimate_rate_Hz"] > 0]
    off = [r for r in runs if r["estimate_rate_Hz"] == 0]
    out = {}
    for key, _ in AB_KEYS:
        a = [r[key] for r in on if key in r]
        b = [r[key] for r in off if key in r]
        pairs = [x[key] - y[key] for x, y in zip(on, off) if key in x and key in y]
        if not (a and b and pairs):
            continue
        out[key] = {"on": [statistics.median(a), min(a), max(a)],
                    "off": [statistics.median(b), min(b), max(b)],
                    "paired_difference": [statistics.median(pairs), min(pairs), max(pairs)],
                    "pairs": len(pairs)}
    return out


def _ab_table(runs) -> list:
    ab = _ab(runs)
    lines = ["| metric | estimate 50 Hz: median (min-max) | off: median (min-max) | on less off, "
             "paired runs: median (min-max) |", "|---|---|---|---|"]
    for key, label in AB_KEYS:
        if key not in ab:
            continue
        r = ab[key]

        def fmt(x):
            return f"{x[0]:.1f} ({x[1]:.1f}-{x[2]:.1f})"
        lines.append(f"| {label} | {fmt(r['on'])} | {fmt(r['off'])} | "
                     f"{r['paired_difference'][0]:+.1f} ({r['paired_difference'][1]:+.1f} to "
                     f"{r['paired_difference'][2]:+.1f}), {r['pairs']} pairs |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="demo runs per mode")
    ap.add_argument("--domain-id", type=int, default=93)
    ap.add_argument("--out", default=str(RESULTS / "ros_live_estimate"))
    args = ap.parse_args(argv)
    if not 1 <= args.runs <= 100:
        ap.error(f"--runs = {args.runs} is outside [1, 100]")
    use_loopback(args.domain_id, "live_estimate_roslog_")
    listener = StatusListener(args.domain_id, "live estimate",
                              "live_estimate_benchmark")
    runs = []
    try:
        with tempfile.TemporaryDirectory(prefix="live_estimate_") as tmp:
            for k in range(args.runs):
                for rate in (50.0, 0.0):
                    ns = f"/le_{os.getpid()}_{k}_{int(rate)}"
                    log_dir = f"{tmp}/run_{k}_{int(rate)}"
                    summary = run_demo(ns, args.domain_id, log_dir,
                                       "--pierce-velocity-mm-s", "1.0", "--node-param",
                                       f"supervisor_node:estimate_rate_Hz:={rate}")
                    time.sleep(1.5)              # the supervisor's last diagnostics (1 Hz)
                    cost = listener.take(f"{ns}/supervisor_node") or {}
                    run = {"estimate_rate_Hz": rate, "status": summary.get("status"),
                           "reason": summary.get("reason", ""),
                           "load_1min": os.getloadavg()[0]}
                    run.update({key: float(cost[key]) for key in COST_KEYS if key in cost})
                    bags = sorted(Path(log_dir).glob("*")) if Path(log_dir).exists() else []
                    if bags:
                        for topic, hz in _rates(bags[-1]).items():
                            run[f"{topic.strip('/')}_rate_Hz"] = hz
                        for topic, lat in _latencies(bags[-1]).items():
                            name = topic.strip("/")
                            run[f"{name}_latency_ms_p50"] = float(np.percentile(lat, 50))
                            run[f"{name}_latency_ms_p99"] = float(np.percentile(lat, 99))
                            run[f"{name}_latency_ms_max"] = float(lat.max())
                        if rate > 0:
                            run["log"] = _estimates(bags[-1])
                    runs.append(run)
                    print(f"[{k + 1}/{args.runs} rate {rate:g}] {run['status']}: force latency "
                          f"p99 {run.get('injection_force_latency_ms_p99', float('nan')):.1f} ms"
                          f", update {run.get('update_ms_median', float('nan')):.2f} ms "
                          f"{run['reason'][:60]}", file=sys.stderr, flush=True)
    finally:
        listener.close()

    def med(rs, key):
        vals = [r[key] for r in rs if key in r]
        return statistics.median(vals) if vals else float("nan")

    rows = []
    for rate in (50.0, 0.0):
        rs = [r for r in runs if r["estimate_rate_Hz"] == rate]
        row = {"estimate_rate_Hz": rate, "runs": len(rs),
               "done": sum(r["status"] == "done" for r in rs),
               "median_load_1min": med(rs, "load_1min")}
        for key in ("injection_force_latency_ms_p50", "injection_force_latency_ms_p99",
                    "needle_state_latency_ms_p50", "needle_state_latency_ms_p99",
                    "update_ms_median", "update_cpu_ms_median"):
            row[key] = med(rs, key)
        for key in ("injection_force_latency_ms_max", "needle_state_latency_ms_max",
                    "update_ms_max", "update_cpu_ms_max"):
            row[key] = max((r[key] for r in rs if key in r), default=float("nan"))
        rows.append(row)
    header = ("| estimate | runs | done | force latency p50 / p99 / max [ms] | needle-state "
              "latency p50 / p99 / max [ms] | update wall median / max [ms] | update CPU median "
              "/ max [ms] | load |")
    lines = [header, "|" + "---|" * 8]
    for r in rows:
        lines.append(
            f"| {'50 Hz' if r['estimate_rate_Hz'] else 'off'} | {r['runs']} | {r['done']} | "
            f"{r['injection_force_latency_ms_p50']:.2f} / "
            f"{r['injection_force_latency_ms_p99']:.1f} / "
            f"{r['injection_force_latency_ms_max']:.0f} | "
            f"{r['needle_state_latency_ms_p50']:.2f} / {r['needle_state_latency_ms_p99']:.1f} / "
            f"{r['needle_state_latency_ms_max']:.0f} | {r['update_ms_median']:.2f} / "
            f"{r['update_ms_max']:.1f} | {r['update_cpu_ms_median']:.2f} / "
            f"{r['update_cpu_ms_max']:.1f} | {r['median_load_1min']:.1f} |")
    est_lines = ["| run | estimates | spacing mean / max [ms] | statuses | predicted [um] "
                 "(95 % interval) | true [um] |", "|---|---|---|---|---|---|"]
    for i, r in enumerate(x for x in runs if x["estimate_rate_Hz"] > 0):
        e = r.get("log", {})
        if "spacing_ms_mean" not in e:
            est_lines.append(f"| {i + 1} | {e.get('estimates', 0)} | | | | |")
            continue
        pred = (f"{e['predicted_um']:.1f} ({e['interval_um'][0]:.1f}-{e['interval_um'][1]:.1f})"
                if "predicted_um" in e else "none")
        est_lines.append(f"| {i + 1} | {e['estimates']} | {e['spacing_ms_mean']:.1f} / "
                         f"{e['spacing_ms_max']:.1f} | "
                         + ", ".join(f"{k} {v}" for k, v in e["statuses"].items())
                         + f" | {pred} | {e.get('true_deformation_um', float('nan')):.1f} |")
    ab_lines = _ab_table(runs)
    text = "\n".join(lines) + "\n\n" + "\n".join(ab_lines) + "\n\n" + "\n".join(est_lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"rows": rows, "runs": runs,
                                                    "ab": _ab(runs)}, indent=1) + "\n")
    out.with_suffix(".md").write_text(
        "# The live estimate on the graph\n\n"
        f"`{' '.join(['python', 'benchmarks/ros_live_estimate.py'] + (argv or sys.argv[1:]))}`"
        f": {args.runs} demo runs (1 kHz, 1 mm/s) with the estimate on and off, alternating; "
        "latencies are medians over the runs of each run's quantile, max the largest of all "
        "(log time in the supervisor's callback less the stage's header stamp); the rates are "
        "the messages the supervisor logged over their span (the nominal rate is 1000 Hz).\n\n"
        + text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
