"""
Benchmark: simulating the paper's identification campaign (``cell-injection campaign``).

    python benchmarks/campaign_simulation.py [--workers 2] [--repeats 2] [--runs-per-setting 5]

The paper's campaign (Section 5.2): 50 embryos, 5 constant velocities (0.2-2 mm/s) and 5
constant accelerations (1-10 mm/s^2), 5 embryos each, the default population (radius 500 +- 10
um, C1 factor +- 5 %), every run logged as a rosbag2 bag in the supervisor's format.  Each repeat
writes a fresh campaign into a temporary directory; the first repeat may build master curves for
radii not yet in the disk cache (reported apart), the others load them.  Prints a table and
writes benchmarks/results/campaign_simulation.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cell_injection.supervision.campaign import CampaignSpec, run_campaign       # noqa: E402


def one(spec, workers):
    lines = []
    with tempfile.TemporaryDirectory(prefix="campaign_bench_") as tmp:
        cpu0 = os.times()
        t0 = time.perf_counter()
        summary = run_campaign(spec, tmp, workers=workers, progress=lines.append)
        wall = time.perf_counter() - t0
        cpu1 = os.times()
    curve_s = sum(float(m.split("(")[-1].split(" s")[0]) for m in lines
                  if m.startswith("master curve"))
    runs = summary["runs"]
    cpu = (cpu1.children_user + cpu1.children_system + cpu1.user + cpu1.system
           - cpu0.children_user - cpu0.children_system - cpu0.user - cpu0.system)
    return {"runs": len(runs), "done": sum(r["final_phase"] == "done" for r in runs),
            "wall_s": wall, "runs_per_s": len(runs) / wall, "curve_build_s": curve_s,
            "per_run_wall_s_median": sorted(r["wall_s"] for r in runs)[len(runs) // 2],
            "cpu_s": cpu, "load_average_1min": os.getloadavg()[0]}


def cpu_split(seed):
    """
    CPU per run of the three parts of a logged run, in this process (1 worker, one run per
    setting): the simulation alone (no log), + the log (no live estimate), + the live estimate.
    """
    from cell_injection.supervision import simulate as sim

    spec = CampaignSpec(runs_per_setting=1, seed=seed)
    original = sim.simulate_injection
    out = {}
    try:
        with tempfile.TemporaryDirectory(prefix="campaign_split_") as tmp:
            run_campaign(spec, f"{tmp}/warm", workers=1)          # imports, master curves
            for name, over in (("simulation", {"log_path": None}),
                               ("simulation + log", {"estimate_rate_Hz": 0.0}),
                               ("simulation + log + live estimate", {})):
                sim.simulate_injection = lambda _o=over, **kw: original(**{**kw, **_o})
                t0 = time.process_time()
                run_campaign(spec, f"{tmp}/{len(out)}", workers=1)
                out[name] = (time.process_time() - t0) / spec.n_runs
    finally:
        sim.simulate_injection = original
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--runs-per-setting", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for k in range(args.repeats):
        spec = CampaignSpec(runs_per_setting=args.runs_per_setting, seed=args.seed + k)
        row = one(spec, args.workers)
        rows.append(row)
        print(f"repeat {k}: {row['runs']} runs ({row['done']} done) in {row['wall_s']:.1f} s = "
              f"{row['runs_per_s']:.2f} runs/s; master curves {row['curve_build_s']:.1f} s; "
              f"median run {row['per_run_wall_s_median']:.2f} s; CPU {row['cpu_s']:.1f} s; "
              f"load {row['load_average_1min']:.1f}", flush=True)
    split = cpu_split(args.seed)
    print("CPU per run (1 worker, in process): " + ", ".join(
        f"{k} {v * 1e3:.0f} ms" for k, v in split.items()), flush=True)
    out = {"benchmark": "campaign_simulation", "workers": args.workers,
           "cpu_per_run_s": split, "load_average_1min_after": os.getloadavg()[0],
           "runs_per_setting": args.runs_per_setting, "repeats": rows,
           "cpus": len(os.sched_getaffinity(0)), "python": platform.python_version(),
           "command": "python benchmarks/campaign_simulation.py " + " ".join(argv or sys.argv[1:])}
    res = ROOT / "benchmarks" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "campaign_simulation.json").write_text(json.dumps(out, indent=1))
    md = ["# Campaign simulation (the paper's 50 embryos, `cell-injection campaign`)", "",
          f"{args.workers} workers on {out['cpus']} CPUs; {out['command']}", "",
          "| repeat | runs (done) | wall [s] | runs/s | master curves [s] | median run [s] | "
          "CPU [s] | load (1 min) |", "|---|---|---|---|---|---|---|---|"]
    for k, r in enumerate(rows):
        md.append(f"| {k} | {r['runs']} ({r['done']}) | {r['wall_s']:.1f} | "
                  f"{r['runs_per_s']:.2f} | {r['curve_build_s']:.1f} | "
                  f"{r['per_run_wall_s_median']:.2f} | {r['cpu_s']:.1f} | "
                  f"{r['load_average_1min']:.1f} |")
    parts = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in split.items())
    md += ["", f"CPU per run, one run per setting in one process (1 worker): {parts}."]
    (res / "campaign_simulation.md").write_text("\n".join(md) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
