"""Numerical-stability sweep of the default formulation over the issue's parameter box.

alpha in [0, 1], rho0/r0 in [0.01, 0.5], d/r0 from 0.012 up to where the continuation stops; v in
[0, 5] mm/s and a in [0, 20] mm/s^2 enter only through C1 (checked positive and finite on a
grid, for both presets).  Reports the fraction of states that converge, the worst residuals,
where each cell's model stops having a state and why, and checks that every failure is typed.

    python benchmarks/stress_sweep.py [--quick] [--formulation tension-field]
Writes benchmarks/results/stress_sweep.json and .md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell_injection.mechanics import DEFAULT_FORMULATION, RATE_LAW_PRESETS, MooneyRivlin  # noqa: E402
from cell_injection.mechanics.formulations import backend  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--formulation", default=DEFAULT_FORMULATION)
    args = ap.parse_args(argv)
    alphas = [0.0, 0.5, 1.0] if args.quick else [0.0, 0.2, 0.5, 1.0]
    tips = [0.01, 0.1, 0.5] if args.quick else [0.01, 0.03, 0.08, 0.1, 0.2, 0.35, 0.5]
    deltas = np.unique(np.concatenate([np.geomspace(0.012, 0.1, 6), np.arange(0.15, 1.51, 0.05)]))
    cells, n_total, n_conv, untyped = [], 0, 0, 0
    worst = {"volume_error": 0.0, "force_balance_error": 0.0, "residual": 0.0}
    t0 = time.perf_counter()
    for alpha in alphas:
        for tip in tips:
            b = backend(args.formulation, tip, MooneyRivlin(alpha))
            t1 = time.perf_counter()
            sols = b.curve(deltas)
            ok = [s for s in sols if s.converged]
            fails = [s for s in sols if not s.converged]
            for s in ok:
                for k in worst:
                    v = abs(getattr(s, k))
                    if math.isfinite(v):
                        worst[k] = max(worst[k], v)
                if not (math.isfinite(s.force) and s.force > 0):
                    untyped += 1
            untyped += sum(1 for s in fails if not s.message or s.status is None)
            n_total += len(sols)
            n_conv += len(ok)
            reach = max((s.deformation for s in ok), default=float("nan"))
            low = min((s.deformation for s in ok), default=float("nan"))
            first_fail_above = next((s for s in fails if s.deformation > reach), None)
            gaps = sum(1 for s in fails if low < s.deformation < reach)
            below = sum(1 for s in fails if s.deformation < low)
            cells.append({"alpha": alpha, "tip_ratio": tip, "converged": len(ok), "of": len(sols),
                          "smallest_delta": low, "reach_delta": reach, "failed_inside": gaps,
                          "failed_below_smallest": below,
                          "stop_reason": first_fail_above.message if first_fail_above else "",
                          "time_s": time.perf_counter() - t1})
            print(f"alpha={alpha:<4} rho0/r0={tip:<5} converged {len(ok):2d}/{len(sols)} "
                  f"d/r0 in [{low:.3f}, {reach:.3f}]  {cells[-1]['time_s']:.1f} s  "
                  f"{cells[-1]['stop_reason'][:70]}", file=sys.stderr)
    # the rate law over the speed box
    v = np.linspace(0.0, 5.0, 51)
    a = np.linspace(0.0, 20.0, 81)
    c1_ok = all(all(math.isfinite(law.c1_MPa(x, y)) and law.c1_MPa(x, y) > 0 for x in v for y in a)
                for law in RATE_LAW_PRESETS.values())
    result = {"formulation": args.formulation, "fraction_converged": n_conv / n_total,
              "states": n_total, "worst": worst, "untyped_failures": untyped,
              "rate_law_positive_on_box": c1_ok, "cells": cells,
              "total_time_s": time.perf_counter() - t0}
    lines = [f"formulation {args.formulation}: {n_conv}/{n_total} states converged "
             f"({100 * n_conv / n_total:.1f} %); worst volume error {worst['volume_error']:.1e}, "
             f"worst force-balance error {worst['force_balance_error']:.1e}, worst residual "
             f"{worst['residual']:.1e}; untyped failures: {untyped}; C1 > 0 on v in [0, 5] mm/s x "
             f"a in [0, 20] mm/s^2: {c1_ok}", "",
             "Fractions count every requested d/r0 up to 1.5, most of them beyond the reach of the "
             "model; 'gaps' are failures between the smallest and the largest converged d/r0, "
             "'below' failures at small d/r0 (where the continuation could not start).", "",
             "| alpha | rho0/r0 | converged | d/r0 range | gaps | below | stops because |",
             "|---|---|---|---|---|---|---|"]
    for c in cells:
        lines.append(f"| {c['alpha']} | {c['tip_ratio']} | {c['converged']}/{c['of']} | "
                     f"{c['smallest_delta']:.3f} .. {c['reach_delta']:.3f} | {c['failed_inside']} | "
                     f"{c['failed_below_smallest']} | {c['stop_reason'][:90]} |")
    md = "\n".join(lines)
    print(md)
    OUT.mkdir(exist_ok=True)
    (OUT / "stress_sweep.json").write_text(json.dumps(result, indent=2, default=float))
    (OUT / "stress_sweep.md").write_text(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
