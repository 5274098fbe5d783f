"""
Benchmark: the live estimate of the puncture (cell_injection.analysis.live) during the pierce.

    python benchmarks/live_estimate.py [--runs 200] [--workers 2] [--quick]

Monte Carlo per setting (zebrafish preset, the supervisor's protocol, constant velocity or
constant acceleration): each run is simulated in simulated time (``benchmarks/mc_runs.py``: the
supervisor, the simulated cell with its puncture criterion, the PVDF chain); the microscope's
estimate of the cell top is drawn from its spread (normal, 5 um) around the true top and enters
as the estimator's contact prior.  The force record up to the true puncture is fed to a
:class:`LiveEstimator` in blocks of 20 samples (50 Hz at 1 kHz), with the criterion and the
rate law's shape of the simulated cell.  At the first update where the true deformation reaches
50 / 70 / 90 % of the true deformation at puncture:

- the share of runs with an estimate (status ok);
- the median relative error of the predicted deformation at puncture, and of the force;
- the share of runs whose 95 % interval covers the true deformation at puncture.

The cost of an update (add 20 samples + estimate) is timed over all updates.  Writes
benchmarks/results/live_estimate.{json,md} and live_estimate.png (one run's prediction as the
needle advances, with its interval).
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
sys.path.insert(0, str(ROOT / "benchmarks"))

PRIOR_SIGMA_M = 5e-6
BLOCK = 20
FRACTIONS = (0.5, 0.7, 0.9)
SETTINGS = [("v", x) for x in (0.2, 0.5, 1.0, 2.0)] + [("a", x) for x in (1.0, 3.0, 10.0)]

_CTX = {}


def _context():
    if not _CTX:
        from cell_injection.analysis.curves import CurveCache
        from cell_injection.analysis.live import PunctureCriterion
        from cell_injection.mechanics import CellModel
        from cell_injection.sensing.cell_contact import SimulatedCell

        model = CellModel.preset("zebrafish")
        cell = SimulatedCell(model, cell_top_z_m=0.0)
        _CTX.update(model=model, cell=cell, criterion=PunctureCriterion.of_cell(cell),
                    curves=CurveCache())
    return _CTX


def one_run(args):
    """Per-fraction outcome of one run, the update costs and (optionally) the whole trace."""
    kind, value, seed, keep_trace = args
    from mc_runs import simulate_run

    from cell_injection.analysis.chain import ForwardChain
    from cell_injection.analysis.live import LiveEstimator, rate_law_shape
    from cell_injection.analysis.specs import cell_spec, chain_spec

    ctx = _context()
    ctx["cell"].reset()
    kw = {"pierce_velocity_mm_s": value} if kind == "v" else {"pierce_acceleration_mm_s2": value}
    run, truth = simulate_run(ctx["model"], seed=seed, prior_sigma_m=PRIOR_SIGMA_M,
                              cell=ctx["cell"], **kw)
    if run is None:
        return {"seed": seed, "punctured": False}
    sim = truth["sim"]
    k = truth["puncture_index"]
    d_true = float(sim.deformation_m[k - 1])
    f_true = float(sim.true_force_N[k - 1])
    sup = sim.metadata["supervisor"]
    top = truth["cell_top_estimate_z_m"]
    est = LiveEstimator(ctx["curves"](cell_spec(sim.metadata, "run")),
                        ForwardChain(chain_spec(sim.metadata, 1000.0)), ctx["criterion"],
                        z_top_m=top + float(sup["standoff_m"]),
                        z_bottom_m=top - float(sup["search_depth_m"]),
                        c1_shape=rate_law_shape(ctx["model"].rate_law),
                        contact_prior=(top, PRIOR_SIGMA_M),
                        max_velocity_m_s=float(sup["pierce_max_velocity_m_s"]))
    costs, out, trace = [], {}, []
    pending = list(FRACTIONS)
    for i0 in range(0, k, BLOCK):
        sl = slice(i0, min(i0 + BLOCK, k))
        t0, c0 = time.perf_counter(), time.thread_time()
        est.add(sim.time_s[sl], sim.tip_z_m[sl], sim.velocity_m_s[sl], sim.acceleration_m_s2[sl],
                sim.force_N[sl], sim.motion[sl])
        e = est.estimate()
        costs.append((time.perf_counter() - t0, time.thread_time() - c0))
        d_now = float(sim.deformation_m[sl.stop - 1])
        if keep_trace and d_now > 0:
            trace.append((d_now, e.puncture_deformation_m, e.puncture_deformation_ci95_m))
        while pending and d_now >= pending[0] * d_true:
            frac = pending.pop(0)
            rec = {"ok": e.ok and e.puncture_deformation_m is not None}
            if rec["ok"]:
                lo, hi = e.puncture_deformation_ci95_m
                rec.update(d_rel=e.puncture_deformation_m / d_true - 1.0,
                           f_rel=e.puncture_force_N / f_true - 1.0,
                           covered=bool(lo <= d_true <= hi),
                           half_rel=0.5 * (hi - lo) / d_true)
            out[f"{frac:g}"] = rec
    return {"seed": seed, "punctured": True, "d_true_m": d_true, "f_true_N": f_true,
            "at": out, "costs_s": costs, "trace": trace if keep_trace else None}


def summarise(results):
    rows = [r for r in results if r["punctured"]]
    summary = {"runs": len(results), "punctured": len(rows)}
    if not rows:
        return summary
    summary["true_deformation_um_median"] = 1e6 * float(np.median([r["d_true_m"] for r in rows]))
    for frac in FRACTIONS:
        key = f"{frac:g}"
        recs = [r["at"].get(key, {"ok": False}) for r in rows]
        ok = [x for x in recs if x["ok"]]
        s = {"with_estimate": len(ok) / len(recs)}
        if ok:
            d = np.array([x["d_rel"] for x in ok])
            s.update(median_d_rel=float(np.median(d)),
                     scatter_d_rel=float(1.4826 * np.median(np.abs(d - np.median(d)))),
                     median_f_rel=float(np.median([x["f_rel"] for x in ok])),
                     coverage95=float(np.mean([x["covered"] for x in ok])),
                     coverage95_all_runs=float(np.sum([x["covered"] for x in ok]) / len(recs)),
                     median_half_width_rel=float(np.median([x["half_rel"] for x in ok])))
        summary[key] = s
    costs = np.concatenate([np.asarray(r["costs_s"]).reshape(-1, 2) for r in rows])
    summary["update_cost_ms"] = {"median": 1e3 * float(np.median(costs[:, 0])),
                                 "p99": 1e3 * float(np.percentile(costs[:, 0], 99)),
                                 "cpu_median": 1e3 * float(np.median(costs[:, 1])),
                                 "cpu_p99": 1e3 * float(np.percentile(costs[:, 1], 99)),
                                 "updates": int(costs.shape[0])}
    return summary


def draw_trace(ax, trace, d_true, truth_label="true deformation at puncture"):
    """
    The predicted deformation at puncture (with its 95 % interval) against the deformation
    now, the span without an estimate, and the truth.
    """
    pts = [(d, p, ci) for d, p, ci in trace if p is not None]
    if pts:
        d = 1e6 * np.array([x[0] for x in pts])
        p = 1e6 * np.array([x[1] for x in pts])
        lo = 1e6 * np.array([x[2][0] for x in pts])
        hi = 1e6 * np.array([min(x[2][1], 2 * d_true) for x in pts])
        ax.fill_between(d, lo, hi, alpha=0.3, label="95 % interval")
        ax.errorbar(d, p, yerr=[p - lo, hi - p], marker="o", ms=3, capsize=2,
                    label="predicted")
    ax.axvspan(0.0, d[0] if pts else 1e6 * d_true, color="grey", alpha=0.15,
               label="no estimate (its status)")
    ax.axhline(1e6 * d_true, color="k", ls="--", label=truth_label)
    ax.set_xlabel("deformation now [um]")
    ax.set_ylabel("deformation at puncture [um]")
    ax.set_ylim(0, 2e6 * d_true)
    ax.set_xlim(0, 1.02e6 * d_true)


def figure(trace, d_true, label, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    draw_trace(ax, trace, d_true)
    ax.axvline(0.9e6 * d_true, color="grey", ls=":", label="90 % of it")
    ax.set_title(f"live prediction, {label}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="runs per setting")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="10 runs per setting")
    ap.add_argument("--figure-only", action="store_true", help="only the example run's figure")
    args = ap.parse_args(argv)
    if args.figure_only:
        r = one_run(("v", 1.0, 1000, True))
        figure(r["trace"], r["d_true_m"], "1 mm/s", ROOT / "benchmarks" / "results" /
               "live_estimate.png")
        return
    n = 10 if args.quick else args.runs
    t0 = time.perf_counter()
    table = {}
    example = None
    with mp.get_context("fork").Pool(args.workers) as pool:
        for kind, value in SETTINGS:
            jobs = [(kind, value, 1000 + i, kind == "v" and value == 1.0 and i == 0)
                    for i in range(n)]
            res = pool.map(one_run, jobs, chunksize=4)
            label = f"{value:g} mm/s" if kind == "v" else f"{value:g} mm/s^2"
            table[label] = summarise(res)
            if res[0].get("trace"):
                example = (res[0]["trace"], res[0]["d_true_m"], label)
            s = table[label]
            s90 = s.get("0.9", {})
            print(f"{label:>12}: {s['punctured']}/{s['runs']} punctured; at 90 %: estimate in "
                  f"{s90.get('with_estimate', 0):.0%}, median error "
                  f"{100 * s90.get('median_d_rel', float('nan')):+.2f} %, coverage "
                  f"{100 * s90.get('coverage95', float('nan')):.1f} %", flush=True)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    doc = {"runs_per_setting": n, "block_samples": BLOCK, "prior_sigma_m": PRIOR_SIGMA_M,
           "wall_s": time.perf_counter() - t0, "settings": table}
    (out / "live_estimate.json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [f"# Live estimate of the puncture ({n} runs per setting, zebrafish preset, "
             f"cell-top prior 5 um drawn around the truth)", "",
             "| setting | punctured | at | with estimate | median error of d_p | scatter | "
             "median error of F_p | 95 % coverage (of all runs) | median half-width |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, s in table.items():
        for frac in FRACTIONS:
            x = s.get(f"{frac:g}", {})
            if "median_d_rel" not in x:
                lines.append(f"| {label} | {s['punctured']}/{s['runs']} | {frac:.0%} | "
                             f"{x.get('with_estimate', 0):.0%} | - | - | - | - | - |")
                continue
            lines.append(f"| {label} | {s['punctured']}/{s['runs']} | {frac:.0%} | "
                         f"{x['with_estimate']:.0%} | {100 * x['median_d_rel']:+.2f} % | "
                         f"{100 * x['scatter_d_rel']:.2f} % | {100 * x['median_f_rel']:+.2f} % | "
                         f"{100 * x['coverage95']:.1f} % "
                         f"({100 * x['coverage95_all_runs']:.1f} %) | "
                         f"{100 * x['median_half_width_rel']:.1f} % |")
    costs = {k: v.get("update_cost_ms") for k, v in table.items()}
    lines += ["", "Cost of one update (20 new samples + estimate), ms, wall (CPU of the thread):",
              ""]
    lines += [f"- {k}: median {c['median']:.3f} ({c['cpu_median']:.3f}), p99 {c['p99']:.3f} "
              f"({c['cpu_p99']:.3f}) over {c['updates']} updates" for k, c in costs.items() if c]
    (out / "live_estimate.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if example is not None:
        figure(*example, out / "live_estimate.png")
    print(f"wall {doc['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
