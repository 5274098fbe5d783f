"""
Benchmark: the supervisor's early stop (``early_stop``) against its plain puncture detection.

    python benchmarks/early_stop.py [--runs 200] [--workers 2] [--quick]

Each run is one simulated injection in simulated time (``simulate_injection``: stage, the
zebrafish preset's simulated cell with its rate-dependent strength, the PVDF chain at 1 kHz, the
supervisor with the live estimate at 50 Hz), the same seed with the early stop off and on, at the
identification protocol's speeds.  Per setting:

- the overshoot: how far the true tip travelled below the point where the membrane broke
  before it came to rest (detection delay and braking);
- the delay from the breakage to the detected puncture;
- how often the early stop made the decision, and how often it stopped before the membrane had
  broken (a failed injection: must be zero).

Writes benchmarks/results/early_stop.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SETTINGS = [("v", x) for x in (0.2, 0.5, 1.0, 2.0)] + [("a", x) for x in (1.0, 3.0, 10.0)]
_MODEL = {}


def one_run(args):
    kind, value, seed = args
    from cell_injection.mechanics import CellModel
    from cell_injection.sensing.cell_contact import SimulatedCell
    from cell_injection.supervision.simulate import simulate_injection
    from cell_injection.supervision.state_machine import Phase

    if "model" not in _MODEL:
        _MODEL["model"] = CellModel.preset("zebrafish")
    kw = ({"pierce_velocity_m_s": 1e-3 * value} if kind == "v"
          else {"pierce_acceleration_m_s2": 1e-3 * value})
    out = {}
    for early in (False, True):
        cell = SimulatedCell(_MODEL["model"], cell_top_z_m=0.0)
        sim = simulate_injection(cell=cell, seed=seed, supervisor={"early_stop": early},
                                 estimate_rate_Hz=50.0, **kw)
        k = sim.true_puncture_index
        detected = [tr for tr in sim.transitions if tr.to_phase is Phase.PUNCTURED]
        rec = {"final": sim.final_phase.label, "broke": k is not None}
        if k is not None:
            rec["overshoot_m"] = float(sim.true_tip_z_m[k] - sim.true_tip_z_m[k:].min())
            rec["break_s"] = float(sim.time_s[k])
        if detected:
            rec["by_early_stop"] = "early stop" in detected[0].reason
            rec["delay_s"] = (detected[0].time_s - rec["break_s"]) if k is not None else None
        out["on" if early else "off"] = rec
    return out


def summarise(rows):
    s = {}
    for key in ("off", "on"):
        recs = [r[key] for r in rows]
        ov = np.array([r["overshoot_m"] for r in recs if "overshoot_m" in r])
        dl = np.array([r["delay_s"] for r in recs if r.get("delay_s") is not None])
        s[key] = {"runs": len(recs), "done": sum(r["final"] == "done" for r in recs),
                  "broke": sum(r["broke"] for r in recs),
                  "overshoot_um_median": 1e6 * float(np.median(ov)),
                  "overshoot_um_p95": 1e6 * float(np.percentile(ov, 95)),
                  "overshoot_um_max": 1e6 * float(ov.max()),
                  "delay_ms_median": 1e3 * float(np.median(dl)),
                  "delay_ms_max": 1e3 * float(dl.max()),
                  "by_early_stop": sum(bool(r.get("by_early_stop")) for r in recs),
                  "stopped_before_the_break": sum(
                      r.get("delay_s") is not None and r["delay_s"] < 0 for r in recs)}
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="runs per setting")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="10 runs per setting")
    args = ap.parse_args(argv)
    n = 10 if args.quick else args.runs
    t0 = time.perf_counter()
    table = {}
    with mp.get_context("fork").Pool(args.workers) as pool:
        for kind, value in SETTINGS:
            label = f"{value:g} mm/s" if kind == "v" else f"{value:g} mm/s^2"
            rows = pool.map(one_run, [(kind, value, seed) for seed in range(n)])
            table[label] = summarise(rows)
            off, on = table[label]["off"], table[label]["on"]
            print(f"{label:>12}: overshoot median {off['overshoot_um_median']:.1f} -> "
                  f"{on['overshoot_um_median']:.1f} um, delay {off['delay_ms_median']:.1f} -> "
                  f"{on['delay_ms_median']:.1f} ms, early stops {on['by_early_stop']}/{n}, "
                  f"before the break {on['stopped_before_the_break']}", flush=True)
    wall = time.perf_counter() - t0
    result = {"runs_per_setting": n, "wall_s": wall, "settings": table}
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "early_stop.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [f"# Early stop against the plain puncture detection ({n} runs per setting, "
             f"{wall:.0f} s)", "",
             "| setting | overshoot median off / on [um] | p95 off / on [um] | detection delay "
             "median off / on [ms] | early-stop decisions | stopped before the break | "
             "done off / on |", "|---|---|---|---|---|---|---|"]
    for label, s in table.items():
        off, on = s["off"], s["on"]
        lines.append(f"| {label} | {off['overshoot_um_median']:.1f} / "
                     f"{on['overshoot_um_median']:.1f} | {off['overshoot_um_p95']:.1f} / "
                     f"{on['overshoot_um_p95']:.1f} | {off['delay_ms_median']:.1f} / "
                     f"{on['delay_ms_median']:.1f} | {on['by_early_stop']}/{on['runs']} | "
                     f"{on['stopped_before_the_break']} | {off['done']} / {on['done']} |")
    (out / "early_stop.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
