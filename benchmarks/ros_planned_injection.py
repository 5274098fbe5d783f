"""
A planned injection on the graph: ``cell-injection demo --plan`` run a handful of times, the
plan's prediction at puncture against the simulated cell.

Each run computes the plan of least deformation for the demo's cell within the stage's limits
(the S-curve of ``cell-injection plan``), the supervisor sends it to the stage node as a sampled
trajectory, the sensor node's simulated cell breaks.  From each run's summary (read back from its
log): the deformation and force of the simulated cell at its last intact sample against the
plan's, the deformations of the samples either side of the breakage (the bracket) and their
spacing (1 ms when the sensor node kept its rate there), and the live estimate's last prediction
before the breakage, if it had one.

    .venv/bin/python benchmarks/ros_planned_injection.py [--runs 5] [--domain-id 94]

Writes benchmarks/results/ros_planned_injection.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from node_processes import run_demo, use_loopback

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"


def _run(k: int, domain: int, tmp: str) -> dict:
    s = run_demo(f"/planned_{os.getpid()}_{k}", domain, f"{tmp}/run_{k}", "--plan")
    plan = s.get("plan") or {}
    rec = {"status": s.get("status"), "reason": s.get("reason", ""),
           "load_1min": os.getloadavg()[0]}
    if s.get("puncture_deformation_m") is None or not plan:
        return rec
    lo, hi = s["puncture_bracket_m"]
    rec.update(predicted_um=1e6 * plan["predicted_deformation_m"],
               simulated_um=1e6 * s["puncture_deformation_m"],
               bracket_um=[1e6 * lo, 1e6 * hi], gap_ms=1e3 * s["puncture_sample_gap_s"],
               deformation_rel=plan["deformation_rel"], force_rel=plan["force_rel"],
               predicted_in_bracket=plan["predicted_in_bracket"],
               predicted_force_uN=1e6 * plan["predicted_force_N"],
               simulated_force_uN=1e6 * s["puncture_force_N"],
               velocity_mm_s=s.get("velocity_mm_s"),
               acceleration_mm_s2=s.get("acceleration_mm_s2"),
               live_ok_estimates=s.get("live_ok_estimates"),
               live_um=None if s.get("live_deformation_m") is None
               else 1e6 * s["live_deformation_m"],
               live_ci95_um=None if s.get("live_deformation_ci95_m") is None
               else [1e6 * x for x in s["live_deformation_ci95_m"]],
               live_lead_ms=None if s.get("live_lead_s") is None else 1e3 * s["live_lead_s"],
               profile=plan["profile"])
    return rec


def _va(r) -> str:
    if r["velocity_mm_s"] is None:          # its needle state was not in the log
        return "n/a"
    return f"{r['velocity_mm_s']:.3f} mm/s, {r['acceleration_mm_s2']:.2f} mm/s^2"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--domain-id", type=int, default=94)
    ap.add_argument("--out", default=str(RESULTS / "ros_planned_injection"))
    args = ap.parse_args(argv)
    if not 1 <= args.runs <= 50:
        ap.error(f"--runs = {args.runs} is outside [1, 50]")
    use_loopback(args.domain_id, "planned_roslog_")
    with tempfile.TemporaryDirectory(prefix="planned_") as tmp:
        runs = []
        for k in range(args.runs):
            runs.append(_run(k, args.domain_id, tmp))
            r = runs[-1]
            print(f"run {k + 1}: {r['status']}"
                  + (f", simulated {r['simulated_um']:.2f} um against {r['predicted_um']:.2f} um "
                     f"({100 * r['deformation_rel']:+.2f} %), gap {r['gap_ms']:.1f} ms"
                     if "simulated_um" in r else f" ({r['reason']})"), flush=True)
    done = [r for r in runs if "simulated_um" in r]
    one_ms = [r for r in done if r["gap_ms"] <= 1.5]
    doc = {"runs": runs, "done": len(done),
           "within_5_percent": sum(abs(r["deformation_rel"]) <= 0.05 for r in done),
           "in_bracket": sum(r["predicted_in_bracket"] for r in done),
           "at_1kHz": len(one_ms)}
    if done:
        rel = [100 * r["deformation_rel"] for r in done]
        doc.update(median_deformation_rel_pct=statistics.median(rel),
                   worst_deformation_rel_pct=max(rel, key=abs),
                   median_force_rel_pct=statistics.median(100 * r["force_rel"] for r in done))
    if one_ms:
        doc["median_deformation_rel_pct_at_1kHz"] = statistics.median(
            100 * r["deformation_rel"] for r in one_ms)
    Path(args.out + ".json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [f"# A planned injection on the graph ({len(done)} of {args.runs} runs punctured)", "",
             f"`python benchmarks/ros_planned_injection.py --runs {args.runs}`: "
             "`cell-injection demo --plan` (the four nodes as processes, 1 kHz); the plan's "
             "deformation and force at puncture against the simulated cell's last intact sample; "
             "the bracket: the deformations of the sensor samples either side of the breakage.",
             "",
             "| run | status | plan d_p [um] | simulated [um] | rel | bracket [um] | samples "
             "apart [ms] | plan F_p [uN] | simulated F_p [uN] | v, a at the last intact sample "
             "| live prediction [um] (95 %), lead | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, r in enumerate(runs, 1):
        if "simulated_um" not in r:
            lines.append(f"| {k} | {r['status']}: {r['reason']} |  |  |  |  |  |  |  |  |  | "
                         f"{r['load_1min']:.1f} |")
            continue
        live = ("none" if r["live_um"] is None else
                f"{r['live_um']:.1f} ({r['live_ci95_um'][0]:.1f}-{r['live_ci95_um'][1]:.1f}), "
                f"{r['live_lead_ms']:.0f} ms")
        status = r["status"] if r["status"] == "done" else f"{r['status']}: {r['reason']}"
        lines.append(
            f"| {k} | {status} | {r['predicted_um']:.2f} | {r['simulated_um']:.2f} | "
            f"{100 * r['deformation_rel']:+.2f} % | {r['bracket_um'][0]:.2f}-"
            f"{r['bracket_um'][1]:.2f} | {r['gap_ms']:.1f} | {r['predicted_force_uN']:.1f} | "
            f"{r['simulated_force_uN']:.1f} | {_va(r)} | {live} | {r['load_1min']:.1f} |")
    if done:
        lines += ["", f"- deformation within 5 % of the plan in {doc['within_5_percent']} of "
                  f"{len(done)} runs (median {doc['median_deformation_rel_pct']:+.2f} %, worst "
                  f"{doc['worst_deformation_rel_pct']:+.2f} %); the plan's deformation inside the "
                  f"bracket in {doc['in_bracket']} of {len(done)}; the sensor's samples 1 ms "
                  f"apart "
                  f"at the breakage in {len(one_ms)} of {len(done)}"]
    Path(args.out + ".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
