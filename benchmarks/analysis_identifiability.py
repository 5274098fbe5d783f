"""
Benchmark: is one run's C1 unbiased, at the Cramer-Rao bound, with honest 95 % intervals?

    python benchmarks/analysis_identifiability.py [--runs 200] [--workers 2] [--quick]

Monte Carlo per setting (rate law, constant velocity or constant acceleration, prior on the
cell top): each run is simulated in simulated time by the supervisor, the simulated cell and the
PVDF chain (``benchmarks/mc_runs.py``), with the real master curves; the microscope's estimate of
the cell top is drawn from its stated spread (normal, sigma 5 um) around the true top, never at
it, and the supervisor approaches relative to that estimate.  Each run is fitted as
``cell-injection analyze`` fits it (the shape of C1 over an accelerated run from the true law,
the per-run question without the campaign's identification; a constant-velocity run has a
constant C1).  Against the truth of the simulated cell:

- median relative error of C1 and its robust scatter, 1.4826 x MAD;
- the Cramer-Rao bound at the TRUE parameters, computed here independently of the fit code:
  the Jacobian of the simulation's own true force record (C1 scale, contact position,
  post-puncture level, baseline; its master-curve slope for the contact) with the sensor's white
  noise (sensitivity x noise_std_V) and the prior; ``scatter / bound`` is the efficiency;
- the coverage of the reported 95 % interval, and the worst error in units of the interval's
  half-width on the side of the truth (the tails);
- the run's own reported bound (at its fitted parameters, noise from its residual).

Writes benchmarks/results/analysis_identifiability.{json,md}; every run's row as it comes to
``<out>.rows.jsonl`` (the settings interleaved in chunks of ``--chunk`` runs, so a stopped
benchmark has about as many runs of each; ``--from-rows`` summarises such a file).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

PRIOR_SIGMA_M = 5e-6
CONSTANT_C1_PA = 150e3

FULL = [("zebrafish", "v", x) for x in (0.2, 0.5, 1.0, 2.0)] + \
       [("zebrafish", "a", x) for x in (1.0, 3.0, 10.0)] + \
       [("simulation", "v", x) for x in (0.2, 1.0, 2.0)] + \
       [("simulation", "a", x) for x in (1.0, 10.0)] + \
       [("constant", "v", x) for x in (0.2, 1.0, 2.0)] + \
       [("constant", "a", 3.0)]
FORCE_ONLY = [("zebrafish", "v", x) for x in (0.2, 1.0, 2.0)]
QUICK = [("zebrafish", "v", 0.5), ("zebrafish", "a", 3.0)]

_MODELS = {}
_CURVES = []          # one master-curve cache per worker process, kept across its jobs


def model_of(name):
    if name not in _MODELS:
        from cell_injection.mechanics import CellModel
        from cell_injection.mechanics.rate_law import ConstantRateLaw

        if name == "constant":
            z = CellModel.preset("zebrafish")
            m = CellModel(z.geometry, z.law, ConstantRateLaw(CONSTANT_C1_PA), z.formulation)
        else:
            m = CellModel.preset(name)
        _MODELS[name] = m
    return _MODELS[name]


def truth_bound(model, sim, k, window, prior_sigma_m, tau_s=0.005):
    """Relative CRB of C1 at the breakage from the simulation's own true force record."""
    from cell_injection.analysis.bound import c1_bound

    i0, i1 = window
    sl = slice(i0, i1)
    r0, h = model.geometry.cell_radius_m, model.geometry.membrane_thickness_m
    d = np.clip(sim.deformation_m[sl], 0.0, None)
    c1 = sim.c1_Pa[sl]
    phi = model.master_curve.force
    eps = 1e-6
    intact = np.arange(i0, i1) <= k
    # dF/dz_B at fixed tip position: d grows with z_B one to one
    lo = np.clip(d / r0 - eps, 0, None)
    dfz = c1 * h * (np.asarray(phi(d / r0 + eps)) - np.asarray(phi(lo))) / (d / r0 + eps - lo)
    dfz[d <= 0] = 0.0
    f_int = c1 * h * r0 * np.asarray(phi(d / r0))
    f_int[d <= 0] = 0.0
    t = sim.time_s[sl]
    e = np.where(intact, 0.0, np.exp(-(t - sim.time_s[k]) / tau_s))
    jk = k - i0
    col_s = np.where(intact, f_int, f_int[jk] * e)           # d F / d ln C1
    col_z = np.where(intact, dfz, dfz[jk] * e)
    col_p = np.where(intact, 0.0, 1.0 - e)
    J = np.column_stack((col_s, col_z, col_p, np.ones_like(t)))
    sens = sim.metadata["sensor"]
    noise = float(sens["sensitivity_N_per_V"]) * float(sens["noise_std_V"])
    b = c1_bound(J, np.array([1.0, 0, 0, 0]), noise, contact_column=1,
                 prior_sigma_m=prior_sigma_m, c1_Pa=1.0)
    return b.bound_Pa, b.contact_known_Pa


def one_setting(args):
    name, mode, value, prior_sigma_m, seeds = args
    from mc_runs import simulate_run

    from cell_injection.analysis.campaign import AnalysisOptions, _law_shape, contact_prior
    from cell_injection.analysis.chain import ForwardChain
    from cell_injection.analysis.curves import CurveCache
    from cell_injection.analysis.fit import fit_run
    from cell_injection.analysis.specs import cell_spec, chain_spec

    model = model_of(name)
    law = model.rate_law
    shape = None
    if mode == "a" and hasattr(law, "k0"):
        shape = _law_shape(law.k0, law.k1, law.k2, (law.g0, law.g1, law.g2))
    if not _CURVES:
        _CURVES.append(CurveCache())
    curves = _CURVES[0]
    opts = AnalysisOptions()
    rows = []
    for seed in seeds:
        kw = ({"pierce_velocity_mm_s": value} if mode == "v"
              else {"pierce_acceleration_mm_s2": value})
        c0 = time.process_time()
        run, tr = simulate_run(model, seed=seed, prior_sigma_m=prior_sigma_m, **kw)
        sim_cpu = time.process_time() - c0
        if run is None:
            rows.append({"seed": seed, "status": "no puncture"})
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            curve = curves(cell_spec(run.metadata, run.source))
            chain = ForwardChain(chain_spec(run.metadata, run.sample_rate_Hz))
            prior = contact_prior(run.metadata, opts, run.source)
            f = fit_run(run, curve, chain, shape, contact_prior=prior)
        except Exception as exc:                   # noqa: BLE001 (counted, reported)
            rows.append({"seed": seed, "status": f"{type(exc).__name__}: {exc}"})
            continue
        dt, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        c = tr["c1_Pa"]
        lo, hi = f.c1_ci95_Pa
        err = f.c1_Pa - c
        half = (f.c1_Pa - lo) if err > 0 else (hi - f.c1_Pa)
        tb, tb_known = truth_bound(model, tr["sim"], tr["puncture_index"], f.window,
                                   prior_sigma_m)
        rows.append({"seed": seed, "status": "ok", "c1_true_Pa": c, "rel_err": err / c,
                     "rel_se": f.c1_stderr_Pa / c, "covered": bool(lo <= c <= hi),
                     "tail": abs(err) / max(half, 1e-300), "ci_rel": [lo / c - 1, hi / c - 1],
                     "bound_reported": f.bound.rel, "bound_truth": tb,
                     "bound_truth_contact_known": tb_known,
                     "d_err_um": 1e6 * (f.puncture_deformation_m - tr["deformation_m"]),
                     "fit_s": dt, "fit_cpu_s": fit_cpu, "simulate_cpu_s": sim_cpu,
                     "speed_mm_s": tr["speed_mm_s"]})
    return (name, mode, value, prior_sigma_m), rows


def summarise(rows):
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return {"n": 0, "n_failed": len(rows)}
    e = np.array([r["rel_err"] for r in ok])
    med = float(np.median(e))
    mad = 1.4826 * float(np.median(np.abs(e - med)))
    bt = float(np.median([r["bound_truth"] for r in ok]))
    return {"n": len(ok), "n_failed": len(rows) - len(ok),
            "failures": sorted({r["status"] for r in rows if r["status"] != "ok"})[:5],
            "median_err": med, "robust_scatter": mad, "bound_truth": bt,
            "scatter_over_bound": mad / bt,
            "bound_contact_known": float(np.median([r["bound_truth_contact_known"] for r in ok])),
            "bound_reported_median": float(np.median([r["bound_reported"] for r in ok])),
            "coverage95": float(np.mean([r["covered"] for r in ok])),
            "max_tail": float(np.max([r["tail"] for r in ok])),
            "tail_over_1": float(np.mean([r["tail"] > 1.0 for r in ok])),
            "median_ci_width": float(np.median([r["ci_rel"][1] - r["ci_rel"][0] for r in ok])),
            "speed_at_puncture_mm_s": float(np.median([r["speed_mm_s"] for r in ok])),
            "d_median_err_um": float(np.median([r["d_err_um"] for r in ok])),
            "fit_s_median": float(np.median([r["fit_s"] for r in ok])),
            "fit_cpu_s_median": _median_of(ok, "fit_cpu_s"),
            "simulate_cpu_s_median": _median_of(ok, "simulate_cpu_s")}


def _median_of(rows, key):
    """Median of a per-run figure that older rows files may not hold (None then)."""
    x = [r[key] for r in rows if key in r]
    return float(np.median(x)) if x else None


def _cpu(x):
    return "-" if x is None else f"{x:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=200, help="runs per setting")
    ap.add_argument("--workers", type=int, default=2, help="processes (at most 2 on this machine)")
    ap.add_argument("--quick", action="store_true", help="two settings only")
    ap.add_argument("--only", metavar="LAW:v|a:VALUE,...",
                    help="these settings only (with the prior), e.g. zebrafish:v:2,constant:a:3")
    ap.add_argument("--no-force-only", action="store_true",
                    help="skip the rows without a prior on the cell top")
    ap.add_argument("--chunk", type=int, default=10,
                    help="runs per job (the jobs go round the settings chunk by chunk)")
    ap.add_argument("--from-rows", metavar="FILE.jsonl",
                    help="summarise the rows of an earlier (or stopped) run instead of simulating")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" /
                                         "analysis_identifiability"))
    args = ap.parse_args(argv)
    chosen = QUICK if args.quick else FULL
    if args.only:
        chosen = [(n, m, float(x))
                  for n, m, x in (item.split(":") for item in args.only.split(","))]
    settings = [s + (PRIOR_SIGMA_M,) for s in chosen]
    if not args.quick and not args.only and not args.no_force_only:
        settings += [s + (None,) for s in FORCE_ONLY]
    chunk = max(1, args.chunk)
    jobs = [(n, m, x, p, list(range(i, min(i + chunk, args.runs))))
            for i in range(0, args.runs, chunk) for (n, m, x, p) in settings]
    t0 = time.perf_counter()
    results = {}
    workers = max(1, min(2, args.workers))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.from_rows:
        for line in Path(args.from_rows).read_text().splitlines():
            if line:
                r = json.loads(line)
                key = tuple(r.pop("setting"))
                key = key[:3] + (None if key[3] is None else float(key[3]),)
                results.setdefault(key, []).append(r)
        elapsed = float("nan")
    else:
        with open(out.with_suffix(".rows.jsonl"), "w") as raw, \
                mp.get_context("fork").Pool(workers) as pool:
            for key, rows in pool.imap_unordered(one_setting, jobs):
                results.setdefault(key, []).extend(rows)
                for r in rows:
                    raw.write(json.dumps({"setting": list(key), **r}) + "\n")
                raw.flush()
                done = sum(len(v) for v in results.values())
                print(f"\r{done}/{len(settings) * args.runs} runs, "
                      f"{time.perf_counter() - t0:.0f} s", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        elapsed = time.perf_counter() - t0
    n_min = min((len(results.get(k, [])) for k in settings), default=0)
    n_max = max((len(results.get(k, [])) for k in settings), default=0)
    runs_done = f"{n_min}" if n_min == n_max else f"{n_min} to {n_max}"
    table = []
    for key in settings:
        s = summarise(results.get(key, []))
        name, mode, value, prior = key
        table.append({"rate_law": name, "mode": "velocity" if mode == "v" else "acceleration",
                      "value": value, "unit": "mm/s" if mode == "v" else "mm/s^2",
                      "prior_sigma_um": None if prior is None else 1e6 * prior, **s})
    lines = ["# Per-run C1: bias, efficiency against the Cramer-Rao bound, 95 % interval coverage",
             "",
             f"{runs_done} simulated runs per setting (of {args.runs} asked for; supervisor in "
             "simulated time, real master curves, default sensor: 1 mV rms white before the "
             "20 Hz low-pass). Prior: the cell top from the microscope, its centre drawn from "
             "N(true top, sigma). `scatter` = "
             "1.4826 MAD of the relative error; `bound` = CRB at the true parameters from the "
             "simulation's own force record; `cover` = share of reported 95 % intervals holding "
             "the truth; `tail` = largest error in half-widths of the interval.", "",
             "| rate law | setting | prior | n | median err | scatter | bound | scatter/bound "
             "| reported bound | cover 95 % | max tail | contact known | CPU s simulate / fit |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in table:
        if not s.get("n"):
            lines.append(f"| {s['rate_law']} | {s['value']:g} {s['unit']} | - | 0 | "
                         "| | | | | | | | |")
            continue
        pr = "none" if s["prior_sigma_um"] is None else f"{s['prior_sigma_um']:g} um"
        lines.append(
            f"| {s['rate_law']} | {s['value']:g} {s['unit']} | {pr} | {s['n']} | "
            f"{100 * s['median_err']:+.1f} % | {100 * s['robust_scatter']:.1f} % | "
            f"{100 * s['bound_truth']:.1f} % | {s['scatter_over_bound']:.2f} | "
            f"{100 * s['bound_reported_median']:.1f} % | {100 * s['coverage95']:.1f} % | "
            f"{s['max_tail']:.2f} | {100 * s['bound_contact_known']:.1f} % | "
            f"{_cpu(s.get('simulate_cpu_s_median'))} / {_cpu(s.get('fit_cpu_s_median'))} |")
    lines += ["", f"Total {elapsed:.0f} s with {workers} worker(s)." if math.isfinite(elapsed)
              else f"Summarised from {args.from_rows}."]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(
        {"benchmark": "analysis_identifiability", "runs_per_setting": args.runs,
         "runs_per_setting_done": n_min, "workers": workers,
         "elapsed_s": elapsed if math.isfinite(elapsed) else None, "table": table},
        indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
