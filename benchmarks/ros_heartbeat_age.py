"""
The deadman's heartbeat as the stage sees it, in full demo runs.

Runs the full demo (the four nodes as processes, an acceleration-mode injection at 5 mm/s^2, the
case that aborted most) ``--runs`` times, and reads from the stage's
``/diagnostics`` ("stage_node: deadman") the age of the newest heartbeat (from its send stamp) at
every needle sample while a move runs: p50, p99, p99.9 and maximum, and the samples older than
50 ms. The lease lapses (the stage brakes) where that age passes lease_s = 100 ms. Also counts the
runs that ended done, aborted by the deadman, or aborted otherwise.

    .venv/bin/python benchmarks/ros_heartbeat_age.py [--runs 10]

Writes benchmarks/results/ros_heartbeat_age.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from node_processes import StatusListener, run_demo, use_loopback

RESULTS = Path(__file__).resolve().parent / "results"
KEYS = ("heartbeat_age_p50_ms", "heartbeat_age_p99_ms", "heartbeat_age_p99.9_ms",
        "heartbeat_age_max_ms", "samples_age_over_50ms", "moving_samples", "lease_lapses")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="demo runs")
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--out", default=str(RESULTS / "ros_heartbeat_age"))
    args = ap.parse_args(argv)
    if not 1 <= args.runs <= 1000:
        ap.error(f"--runs = {args.runs} is outside [1, 1000]")
    sources = ["thread (SCHED_FIFO where permitted)"]
    use_loopback(args.domain_id, "heartbeat_age_roslog_")
    listener = StatusListener(args.domain_id, "stage_node: deadman",
                              "heartbeat_age_benchmark")
    rows, runs = [], []
    try:
        with tempfile.TemporaryDirectory(prefix="heartbeat_age_") as tmp:
            for source in sources:
                for k in range(args.runs):
                    ns = f"/hb_{os.getpid()}_{k}"
                    t0 = time.monotonic()
                    summary = run_demo(ns, args.domain_id, f"{tmp}/run_{k}",
                                       "--pierce-acceleration-mm-s2", "5.0")
                    time.sleep(1.5)              # the stage's last diagnostics (1 Hz)
                    deadman = listener.take(f"{ns}/stage_node") or {}
                    run = {"source": source, "status": summary.get("status"),
                           "reason": summary.get("reason", ""),
                           "wall_s": round(time.monotonic() - t0, 1),
                           "load_1min": os.getloadavg()[0]}
                    run.update({key: float(deadman[key]) for key in KEYS if key in deadman})
                    runs.append(run)
                    print(f"[{k + 1}/{args.runs}] {run['status']}: "
                          f"age p99 {run.get('heartbeat_age_p99_ms', float('nan')):.0f} ms, "
                          f"max {run.get('heartbeat_age_max_ms', float('nan')):.0f} ms "
                          f"{run['reason'][:70]}", file=sys.stderr, flush=True)
    finally:
        listener.close()
    for source in sources:
        rs = [r for r in runs if r["source"] == source]
        measured = [r for r in rs if "heartbeat_age_max_ms" in r]

        def med(key):
            vals = [r[key] for r in measured if key in r]
            return statistics.median(vals) if vals else float("nan")

        rows.append({
            "source": source, "runs": len(rs),
            "done": sum(r["status"] == "done" for r in rs),
            "deadman_aborts": sum("deadman" in r["reason"] for r in rs),
            "other_aborts": sum(r["status"] != "done" and "deadman" not in r["reason"]
                                for r in rs),
            "median_p50_ms": med("heartbeat_age_p50_ms"),
            "median_p99_ms": med("heartbeat_age_p99_ms"),
            "median_p99.9_ms": med("heartbeat_age_p99.9_ms"),
            "max_ms": max((r["heartbeat_age_max_ms"] for r in measured), default=float("nan")),
            "samples_over_50ms": sum(r.get("samples_age_over_50ms", 0) for r in measured),
            "moving_samples": sum(r.get("moving_samples", 0) for r in measured),
            "median_load_1min": statistics.median(r["load_1min"] for r in rs),
        })
    header = ("| source | runs | done | deadman aborts | other aborts | age p50 [ms] | p99 [ms] "
              "| p99.9 [ms] | max [ms] | samples > 50 ms / moving | load |")
    lines = [header, "|" + "---|" * 11]
    for r in rows:
        lines.append(f"| {r['source']} | {r['runs']} | {r['done']} | {r['deadman_aborts']} | "
                     f"{r['other_aborts']} | {r['median_p50_ms']:.0f} | {r['median_p99_ms']:.0f} "
                     f"| {r['median_p99.9_ms']:.0f} | {r['max_ms']:.0f} | "
                     f"{r['samples_over_50ms']:.0f} / {r['moving_samples']:.0f} | "
                     f"{r['median_load_1min']:.1f} |")
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"rows": rows, "runs": runs}, indent=1) + "\n")
    out.with_suffix(".md").write_text(
        "# Heartbeat age at the stage\n\n"
        f"`{' '.join(['python', 'benchmarks/ros_heartbeat_age.py'] + (argv or sys.argv[1:]))}`"
        f", {args.runs} acceleration-mode demo runs; quantiles are medians over the "
        "runs of each run's quantile (1 ms bins, upper edges), max the largest of all; the "
        "lease is 100 ms.\n\n" + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
