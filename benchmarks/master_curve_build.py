"""
Where the build of a tension-field master curve spends its time: the default table
(CellModel's, 49 states from d/r0 0.012 to 0.8) of a new cell, plus the states a switch of the
needle contact inside the range adds (the switch state and knots just above it), split into
collocation states (continuation from a stored seed, face contact below the switch) and
element-solver states (where collocation failed).  CPU time, one run.  Then the cached curve
against direct solves (a fresh backend's own sweep) at probe deformations between the table's
ends: the largest relative force error, below d/r0 0.05 and above.

    python benchmarks/master_curve_build.py [--tips 0.08,0.1,0.2] [--alpha 0.2] [--probes 40]
Writes benchmarks/results/master_curve_build.json and .md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell_injection.mechanics import MooneyRivlin, variational  # noqa: E402
from cell_injection.mechanics.formulations import TensionFieldBackend  # noqa: E402
from cell_injection.mechanics.master_curve import MasterCurve  # noqa: E402
from cell_injection.mechanics.model import DEFAULT_TABLE  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def cached_errors(curve, tip, law, probes):
    """Largest relative force error of the cached curve against direct solves."""
    if probes <= 0:
        return {}
    lo, hi = curve.delta_min, curve.delta_max
    n_low = probes * 6 // 10
    x = np.unique(np.concatenate([np.geomspace(lo * 1.04, 0.1, n_low),
                                  np.linspace(0.1, hi * 0.99, probes - n_low + 1)[1:]]))
    direct = TensionFieldBackend(tip, law).curve(x)
    ok = np.array([s.converged and s.diagnostics.get("method") == "collocation"
                   for s in direct])
    f = np.array([s.force if k else np.nan for s, k in zip(direct, ok)])
    err = np.abs(curve.force(x) / f - 1.0)
    low = x < 0.05
    return {"probes": int(ok.sum()), "cached_error_below_0.05": float(np.nanmax(err[low])),
            "cached_error_above_0.05": float(np.nanmax(err[~low])),
            "worst_probe": float(x[np.nanargmax(err)])}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tips", default="0.08,0.1,0.2")
    ap.add_argument("--alpha", type=float, default=0.2)
    ap.add_argument("--probes", type=int, default=40,
                    help="direct solves the cached curve is checked against (0: none)")
    args = ap.parse_args(argv)
    law = MooneyRivlin(args.alpha)
    TensionFieldBackend(0.08, law).curve([0.3, 0.32])            # imports, stored seeds
    spent = {"elements": 0.0}
    inner = variational.energy_curve

    def timed_energy_curve(*a, **k):
        c0 = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            spent["elements"] += time.process_time() - c0

    variational.energy_curve = timed_energy_curve
    rows = []
    for tip in (float(t) for t in args.tips.split(",")):
        spent["elements"] = 0.0
        c0, t0 = time.process_time(), time.perf_counter()
        be = TensionFieldBackend(tip, law)
        sols = getattr(be, "master_states", be.curve)(DEFAULT_TABLE)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        methods = [s.diagnostics.get("method") for s in sols if s.converged]
        errors = cached_errors(MasterCurve.from_solutions(sols), tip, law, args.probes)
        rows.append({"tip_ratio": tip, "cpu_s": cpu, "wall_s": wall,
                     "elements_cpu_s": spent["elements"],
                     "collocation_cpu_s": cpu - spent["elements"],
                     "collocation_states": methods.count("collocation"),
                     "face_contact_states": sum(s.diagnostics.get("needle_contact") == "partial"
                                                for s in sols if s.converged),
                     "element_states": methods.count("elements"),
                     "failed": sum(not s.converged for s in sols),
                     "breaks": [s.deformation for s in sols if s.diagnostics.get("curve_break")],
                     **errors})
    variational.energy_curve = inner
    lines = ["| rho0/r0 | build CPU (wall) | collocation states (face contact): CPU | "
             "element states: CPU | failed | breaks (d/r0) | cached vs direct, d/r0 < 0.05 / "
             ">= 0.05 |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        err = (f"{r['cached_error_below_0.05']:.1e} / {r['cached_error_above_0.05']:.1e} "
               f"({r['probes']} probes)" if r.get("probes") else "-")
        lines.append(f"| {r['tip_ratio']:g} | {r['cpu_s']:.2f} s ({r['wall_s']:.2f} s) | "
                     f"{r['collocation_states']} ({r['face_contact_states']}): "
                     f"{r['collocation_cpu_s']:.2f} s | "
                     f"{r['element_states']}: {r['elements_cpu_s']:.2f} s | {r['failed']} | "
                     f"{', '.join(f'{b:.5f}' for b in sorted(r['breaks'])) or '-'} | {err} |")
    table = "\n".join(lines)
    print(table)
    OUT.mkdir(exist_ok=True)
    (OUT / "master_curve_build.json").write_text(json.dumps(
        {"alpha": args.alpha, "table": [float(x) for x in DEFAULT_TABLE], "rows": rows},
        indent=2))
    (OUT / "master_curve_build.md").write_text(
        f"Default table ({len(DEFAULT_TABLE)} states), MooneyRivlin(alpha={args.alpha:g}), "
        f"CPU time of one run\n\n{table}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
