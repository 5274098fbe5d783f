"""
Numerical-stability sweep and coverage map of the formulations over the parameter box.

alpha in [0, 1], rho0/r0 in [0.01, 0.5], d/r0 from 0.012 up to where the continuation stops; v in
[0, 5] mm/s and a in [0, 20] mm/s^2 enter only through C1 (checked positive and finite on a
grid, for both presets).  Reports the fraction of states that converge, the worst residuals,
where each cell's model stops having a state and why, checks that every failure is typed, and
draws the coverage map: every requested (d/r0, rho0/r0) coloured by its status, a failed state
of one plain-membrane formulation (paper, energy) drawn apart where the other has a state there.

    python benchmarks/stress_sweep.py [--quick] [--formulation tension-field | all]
    python benchmarks/stress_sweep.py --formulation paper --cells 0.2:0.4   (rerun cells)
Writes benchmarks/results/stress_sweep.json, .md and .png (one file set, every formulation
swept in the run).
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

from cell_injection.mechanics import DEFAULT_FORMULATION, RATE_LAW_PRESETS, MooneyRivlin  # noqa
from cell_injection.mechanics.formulations import FORMULATIONS, backend  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


CLASS_STYLE = {"converged": ("tab:green", "o"), "no state shown": ("tab:gray", "s"),
               "failed": ("tab:red", "x")}
#: failure messages that show why no state exists (not a stall): above the reach the crest
#: meets the needle's side (the model has no contact on the side); below the paper
#: formulation's domain T_m(B), which its tangential departure needs positive, has fallen to 0
SHOWN_ABOVE = "penetrates the needle"
#: a second method for a formulation's failed state: a formulation of the same membrane.  The
#: paper's equations are the stationarity conditions of the plain membrane's energy with a
#: moving contact edge B (tangential departure where T_m(B) > 0): a plain-energy minimum there,
#: with B a moving edge and T_m(B) > 0, is a state of the paper's formulation, and a paper
#: state is a stationary point of the plain energy.  The relaxed (tension-field) energy is
#: another membrane: its states are no evidence for the other two, nor theirs for it.
SAME_MEMBRANE = {"paper": ("energy",), "energy": ("paper",), "tension-field": ()}
#: a failed state where a formulation of the same membrane converged (drawn apart on the map)
ELSEWHERE = "failed, the same membrane has a state (plain energy / paper)"
MAP_STYLE = dict(CLASS_STYLE, **{ELSEWHERE: ("tab:orange", "x")})
SHOWN_BELOW = "T_m at B has fallen"


def state_class(cell, delta, status):
    """'converged', 'no state shown' (the reason is a proof) or 'failed' (a stall)."""
    if status == "converged":
        return "converged"
    d = float(delta)
    if d > cell["reach_delta"] and SHOWN_ABOVE in cell["stop_reason"]:
        return "no state shown"
    if d < cell["smallest_delta"] and SHOWN_BELOW in cell["low_reason"]:
        return "no state shown"
    return "failed"


def states_elsewhere(results):
    """(formulation, alpha, rho0/r0, d/r0) -> the formulations of its membrane converged there."""
    conv = {}
    for r in results:
        for c in r["cells"]:
            for d, st in c["status"].items():
                if st == "converged":
                    conv.setdefault((c["alpha"], c["tip_ratio"], d), set()).add(r["formulation"])
    return {(r["formulation"], c["alpha"], c["tip_ratio"], d):
            sorted(conv.get((c["alpha"], c["tip_ratio"], d), set())
                   & set(SAME_MEMBRANE[r["formulation"]]))
            for r in results for c in r["cells"] for d in c["status"]}


def second_method_counts(res, elsewhere):
    """Of a formulation's 'failed' states: how many a formulation of its membrane has."""
    out = {"failed": 0, "another has a state": 0, "by": {}}
    for c in res["cells"]:
        for d, st in c["status"].items():
            if state_class(c, d, st) != "failed":
                continue
            out["failed"] += 1
            others = elsewhere.get((res["formulation"], c["alpha"], c["tip_ratio"], d), [])
            if others:
                out["another has a state"] += 1
                for o in others:
                    out["by"][o] = out["by"].get(o, 0) + 1
    return out


def class_counts(cell):
    out = dict.fromkeys(CLASS_STYLE, 0)
    for d, st in cell["status"].items():
        out[state_class(cell, d, st)] += 1
    return out


def found_by(sol):
    """How a converged state was found: method, substrate and needle contact, T_m(B)."""
    g = sol.diagnostics
    tm_b = g.get("tension_m_at_B", g.get("tension_m_at_b"))
    return {"method": g.get("method", ""), "substrate_contact": g.get("substrate_contact", ""),
            "needle_contact": g.get("needle_contact", ""),
            "tension_m_at_b": float(tm_b) if tm_b is not None else None}


def sweep(formulation, alphas, tips, deltas):
    cells, n_total, n_conv, untyped = [], 0, 0, 0
    worst = {"volume_error": 0.0, "force_balance_error": 0.0, "residual": 0.0}
    for alpha in alphas:
        for tip in tips:
            b = backend(formulation, tip, MooneyRivlin(alpha))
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
            first_fail_below = next((s for s in reversed(fails) if s.deformation < low), None)
            gaps = sum(1 for s in fails if low < s.deformation < reach)
            below = sum(1 for s in fails if s.deformation < low)
            cells.append({"formulation": formulation, "alpha": alpha, "tip_ratio": tip,
                          "converged": len(ok), "of": len(sols), "smallest_delta": low,
                          "reach_delta": reach, "failed_inside": gaps,
                          "failed_below_smallest": below,
                          "stop_reason": first_fail_above.message if first_fail_above else "",
                          "low_reason": first_fail_below.message if first_fail_below else "",
                          "status": {f"{d:.4g}": s.status.value for d, s in zip(deltas, sols)},
                          "found_by": {f"{d:.4g}": found_by(s) for d, s in zip(deltas, sols)
                                       if s.converged},
                          "time_s": time.perf_counter() - t1})
            print(f"{formulation} alpha={alpha:<4} rho0/r0={tip:<5} converged {len(ok):2d}/"
                  f"{len(sols)} d/r0 in [{low:.3f}, {reach:.3f}]  {cells[-1]['time_s']:.1f} s  "
                  f"{cells[-1]['stop_reason'][:70]}", file=sys.stderr)
    return {"formulation": formulation, "fraction_converged": n_conv / n_total,
            "states": n_total, "worst": worst, "untyped_failures": untyped, "cells": cells}


def coverage_map(results, alphas, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    elsewhere = states_elsewhere(results)
    legend = {}
    fig, axes = plt.subplots(len(results), len(alphas), figsize=(4.2 * len(alphas),
                                                                 3.4 * len(results)),
                             squeeze=False, sharex=True, sharey=True)
    for row, res in zip(axes, results):
        for ax, alpha in zip(row, alphas):
            points = {}
            for c in res["cells"]:
                if c["alpha"] == alpha:
                    for d, st in c["status"].items():
                        cls = state_class(c, d, st)
                        if cls == "failed" and elsewhere.get(
                                (res["formulation"], alpha, c["tip_ratio"], d)):
                            cls = ELSEWHERE
                        points.setdefault(cls, []).append((float(d), c["tip_ratio"]))
            for cls, (color, marker) in MAP_STYLE.items():
                if cls not in points:
                    continue
                x, y = np.array(points[cls]).T
                ax.scatter(x, y, c=color, marker=marker, s=14, label=cls)
            tips = np.linspace(0.09, 0.5, 42)
            ax.plot(tips**2, tips, "k:", lw=0.8, label="d/r0 = (rho0/r0)^2")
            ax.set_title(f"{res['formulation']}, alpha = {alpha}", fontsize=9)
            ax.set_xscale("log")
            ax.set_xlim(0.008, 2.0)
            if ax is row[0]:
                ax.set_ylabel("rho0 / r0")
            for handle, label in zip(*ax.get_legend_handles_labels()):
                legend.setdefault(label, handle)
    for ax in axes[-1]:
        ax.set_xlabel("d / r0")
    fig.suptitle("coverage of every requested state: converged, no state shown (the crest "
                 "meets the needle's side; paper: T_m(B) = 0), failed (orange: the other "
                 "formulation of the plain membrane has a state there)")
    # one legend for every panel, below them (inside a panel it hides states)
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=len(legend),
               fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--formulation", default=DEFAULT_FORMULATION,
                    help=f"one of {', '.join(FORMULATIONS)}, a comma-separated list, or all")
    ap.add_argument("--keep-others", action="store_true",
                    help="keep the other formulations' results of the last run in the files")
    ap.add_argument("--replot", action="store_true",
                    help="only rewrite the table and the map from benchmarks/results/"
                         "stress_sweep.json")
    ap.add_argument("--cells", default="",
                    help="rerun only these cells (alpha:rho0/r0,...) of the one formulation "
                         "given; every other cell is kept from benchmarks/results/"
                         "stress_sweep.json and the rerun is listed in it")
    args = ap.parse_args(argv)
    if args.cells:
        return rerun_cells(args.formulation, args.cells)
    if args.replot:
        out = json.loads((OUT / "stress_sweep.json").read_text())
        report(out)
        return 0
    if args.formulation != "all" and not set(args.formulation.split(",")) <= set(FORMULATIONS):
        ap.error(f"--formulation must be among {', '.join(FORMULATIONS)} or all")
    alphas = [0.0, 0.5, 1.0] if args.quick else [0.0, 0.2, 0.5, 1.0]
    tips = ([0.01, 0.1, 0.5] if args.quick
            else [0.01, 0.03, 0.08, 0.1, 0.2, 0.3, 0.35, 0.4, 0.45, 0.5])
    deltas = np.unique(np.concatenate([np.geomspace(0.012, 0.1, 6), np.arange(0.15, 1.51, 0.05)]))
    names = list(FORMULATIONS) if args.formulation == "all" else args.formulation.split(",")
    t0 = time.perf_counter()
    results = [sweep(name, alphas, tips, deltas) for name in names]
    previous = OUT / "stress_sweep.json"
    if args.keep_others and previous.is_file():
        # formulations not swept in this run keep their results (and times) from the last run
        old = json.loads(previous.read_text()).get("formulations", [])
        results = [r for r in old if r["formulation"] not in names] + results
        results.sort(key=lambda r: list(FORMULATIONS).index(r["formulation"]))
    # the rate law over the speed box
    v = np.linspace(0.0, 5.0, 51)
    a = np.linspace(0.0, 20.0, 81)
    c1_ok = all(all(math.isfinite(law.c1_MPa(x, y)) and law.c1_MPa(x, y) > 0 for x in v for y in a)
                for law in RATE_LAW_PRESETS.values())
    out = {"formulations": results, "rate_law_positive_on_box": c1_ok,
           "total_time_s": time.perf_counter() - t0}
    OUT.mkdir(exist_ok=True)
    (OUT / "stress_sweep.json").write_text(json.dumps(out, indent=2, default=float))
    report(out)
    return 0


def rerun_cells(formulation, cells):
    """Rerun some cells of one formulation of the stored run, keep the others."""
    if formulation not in FORMULATIONS:
        raise SystemExit(f"--cells needs one formulation among {', '.join(FORMULATIONS)}")
    out = json.loads((OUT / "stress_sweep.json").read_text())
    res = next(r for r in out["formulations"] if r["formulation"] == formulation)
    for item in cells.split(","):
        alpha, tip = (float(x) for x in item.split(":"))
        i = next(k for k, c in enumerate(res["cells"])
                 if c["alpha"] == alpha and c["tip_ratio"] == tip)
        deltas = np.array([float(d) for d in res["cells"][i]["status"]])
        new = sweep(formulation, [alpha], [tip], deltas)
        res["cells"][i] = new["cells"][0]
        # the run's worst values: an upper bound over the old run and the rerun
        res["worst"] = {k: max(v, new["worst"][k]) for k, v in res["worst"].items()}
        res["untyped_failures"] += new["untyped_failures"]
        res.setdefault("rerun_cells", []).append({"alpha": alpha, "tip_ratio": tip})
    res["fraction_converged"] = (sum(c["converged"] for c in res["cells"])
                                 / sum(c["of"] for c in res["cells"]))
    (OUT / "stress_sweep.json").write_text(json.dumps(out, indent=2, default=float))
    report(out)
    return 0


def short(msg, width=120, upper=False):
    """The informative part of a failure message, for the table."""
    if upper and "above it: " in msg:
        return msg.split("above it: ")[-1]
    if "has states for" in msg:
        msg = msg[msg.index("has states for"):].split(" (the tangential")[0]
        return msg.replace("has states for delta = d/r0", "states for d/r0")
    if "has no state found: " in msg:
        return "no first state: " + msg.split("has no state found: ")[-1][-90:]
    return msg[:width]


def report(out):
    """The table (stress_sweep.md) and the coverage map (stress_sweep.png) of a sweep."""
    results, c1_ok = out["formulations"], out["rate_law_positive_on_box"]
    alphas = sorted({c["alpha"] for r in results for c in r["cells"]})
    times = ", ".join(f"{r['formulation']} {sum(c['time_s'] for c in r['cells']):.0f} s"
                      for r in results)
    lines = [f"C1 > 0 on v in [0, 5] mm/s x a in [0, 20] mm/s^2: {c1_ok}.  Time per "
             f"formulation (one run each, a shared 2-core machine): {times}.", "",
             "Fractions count every requested d/r0 up to 1.5, most of them beyond the reach of "
             "the model; 'gaps' are failures between the smallest and the largest converged "
             "d/r0, 'below' failures at small d/r0.  The map "
             "(`stress_sweep.png`) shows the status of every requested state.", "",
             "Reading the map, where no state is given:", "",
             "- `paper` below its domain: T_m at B falls to zero (the message gives the lowest "
             "state and the extrapolated zero); the tangential departure of Eq. (33) needs a "
             "positive tension, so the formulation ends there.  Cells with no state at all "
             "(rho0/r0 >= 0.3 and 0.01): its start procedure (an inflated sphere deflated and "
             "pressed) found no first state; that is not a proof that none exists.",
             "- `energy` and `tension-field` below d/r0 of about (rho0/r0)^2 (dotted line): "
             "the membrane does not reach the needle edge, and a state pinned there needs the "
             "needle face to pull at E (the contact check reports 'needle face pulls on node "
             "E'); the cell then touches only a central disc of the face.  The solver tries "
             "that partial contact (E a free boundary on the face) state by state, each from "
             "its own cold start; where that cold start fails too, the map shows no state.",
             "- `energy` below d/r0 of about 0.25-0.3 Newton with the moving edge B stalls; "
             "the solver then continues with node-wise (active-set) substrate contact, so a "
             "failure there is one of that continuation (its message says which).",
             "- Classes: 'no state shown' where the failure's reason is a proof (above the "
             "reach: the crest meets the needle's side, and the model has no contact on the "
             "side; `paper` below its domain: T_m(B) has fallen to 0), 'failed' where it is "
             "a stall of a method or a start that was not found.",
             "- Above the reach: the crest folds onto the needle's side ('free membrane "
             "penetrates the needle').",
             "- Second method (last column, orange on the map): a 'failed' state of `paper` "
             "where the plain `energy` has a minimum, or the reverse.  Both are the plain "
             "membrane: a plain-energy minimum with a moving edge B and T_m(B) > 0 satisfies "
             "the paper's equations (tangential departure at B), so there the paper's failure "
             "is one of its method (its start procedure), not an absence of states; a "
             "node-wise-contact minimum (small d/r0, T_m(B) about 0) is not such a state.  "
             "`found_by` in the json gives, per converged state, the contact and T_m(B) "
             "(runs after this field was added).  The tension-field membrane has no second "
             "formulation here; its element solver (the collocation's fallback) is its second "
             "method inside the backend.", ""]
    elsewhere = states_elsewhere(results)
    lines += ["| formulation | converged | no state shown | failed | of the failed: the same "
              "membrane has a state there (second method) |", "|---|---|---|---|---|"]
    for res in results:
        k = {cls: sum(class_counts(c)[cls] for c in res["cells"]) for cls in CLASS_STYLE}
        second = second_method_counts(res, elsewhere)
        by = ", ".join(f"{n} {name}" for name, n in sorted(second["by"].items()))
        lines.append(f"| {res['formulation']} | {k['converged']} | {k['no state shown']} | "
                     f"{k['failed']} | {second['another has a state']}"
                     + (f" ({by})" if by else "") + " |")
    lines.append("")
    for res in results:
        w = res["worst"]
        n = res["states"]
        lines += [f"## {res['formulation']}", "",
                  f"{round(res['fraction_converged'] * n)}/{n} states converged "
                  f"({100 * res['fraction_converged']:.1f} %); worst volume error "
                  f"{w['volume_error']:.1e}, worst force-balance error "
                  f"{w['force_balance_error']:.1e}, worst residual {w['residual']:.1e}; "
                  f"untyped failures: {res['untyped_failures']}"
                  + ("; cells rerun after the run (`--cells`): " + ", ".join(
                      f"alpha {c['alpha']} rho0/r0 {c['tip_ratio']}"
                      for c in res["rerun_cells"]) if res.get("rerun_cells") else ""), "",
                  "| alpha | rho0/r0 | converged / no state shown / failed | d/r0 range | gaps "
                  "| below | below because | stops because |",
                  "|---|---|---|---|---|---|---|---|"]
        for c in res["cells"]:
            k = class_counts(c)
            lines.append(f"| {c['alpha']} | {c['tip_ratio']} | {k['converged']} / "
                         f"{k['no state shown']} / {k['failed']} of {c['of']} | "
                         f"{c['smallest_delta']:.3f} .. {c['reach_delta']:.3f} | "
                         f"{c['failed_inside']} | {c['failed_below_smallest']} | "
                         f"{short(c['low_reason'])} | {short(c['stop_reason'], upper=True)} |")
        lines.append("")
    md = "\n".join(lines)
    print(md)
    (OUT / "stress_sweep.md").write_text(md + "\n")
    coverage_map(results, alphas, OUT / "stress_sweep.png")


if __name__ == "__main__":
    sys.exit(main())
