"""
Benchmark: do a campaign's 95 % intervals of k0..k2, g0..g2 hold the simulated law?

    python benchmarks/analysis_campaign_coverage.py [--campaigns 100] [--first 0] [--workers 2]

Campaign i draws its runs from seeds fixed by i alone, so a set of campaigns can be computed in
parts: ``--first 16 --campaigns 84`` computes campaigns 16..99, exactly those a single run of
100 would compute.  The rows (one JSON line per campaign) are appended to ``OUT.rows.jsonl``; a
campaign already in that file is not computed again, and the summary is made from every
campaign in the file (``--from-rows`` merges further rows files without simulating).

Each campaign is the paper's size, 50 embryos: 25 constant-velocity runs (5 each at 0.2, 0.65,
1.1, 1.55, 2 mm/s) and 25 accelerated ones (5 each at 1, 2, 4, 7, 10 mm/s^2), simulated in
simulated time (``benchmarks/mc_runs.py``: supervisor, simulated cell with the zebrafish preset,
PVDF chain with its default noise), the cell top's estimate drawn from its 5 um spread around the
truth.  Each campaign is analysed as ``cell-injection analyze`` does (first pass with a constant
C1, then the rate-law refits; no initial law).  Per parameter: the share of campaigns whose 95 %
interval holds the simulated value, the share where the analysis flags the parameter as not
determined, the median interval, the scatter of the estimates; also the campaign's simulation
and analysis throughput (runs/s).  Writes benchmarks/results/analysis_campaign_coverage.{json,md}.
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

SPEEDS_MM_S = (0.2, 0.65, 1.1, 1.55, 2.0)
ACCELERATIONS_MM_S2 = (1.0, 2.0, 4.0, 7.0, 10.0)
PER_SETTING = 5
NAMES = ("k0", "k1", "k2", "g0", "g1", "g2")


def one_campaign(index):
    from mc_runs import simulate_run

    from cell_injection.analysis.campaign import AnalysisOptions, analyze
    from cell_injection.analysis.curves import CurveCache
    from cell_injection.mechanics import CellModel

    model = CellModel.preset("zebrafish")
    t0, c0 = time.perf_counter(), time.process_time()
    runs, failed, truths = [], 0, {}
    plan = [("v", v) for v in SPEEDS_MM_S for _ in range(PER_SETTING)]
    plan += [("a", a) for a in ACCELERATIONS_MM_S2 for _ in range(PER_SETTING)]
    for j, (kind, x) in enumerate(plan):
        kw = {"pierce_velocity_mm_s": x} if kind == "v" else {"pierce_acceleration_mm_s2": x}
        run, truth = simulate_run(model, seed=100_000 * (index + 1) + j, **kw)
        if run is None:
            failed += 1
        else:
            runs.append(run)
            truths[run.source] = truth
    t1, c1 = time.perf_counter(), time.process_time()
    c = analyze([(r.source, (lambda r=r: r)) for r in runs], AnalysisOptions(),
                curves=CurveCache(), progress=None)
    t2, c2 = time.perf_counter(), time.process_time()
    out = {"index": index, "n_simulated": len(plan), "n_no_puncture": failed,
           "n_analysed": len(c.ok_runs), "simulate_s": t1 - t0, "analyse_s": t2 - t1,
           "simulate_cpu_s": c1 - c0, "analyse_cpu_s": c2 - c1}
    for fit in (c.k, c.g):
        rec = {"status": fit.status, "reason": fit.reason}
        if fit.ok:
            rec.update(values=dict(fit.values), ci95={k: list(v) for k, v in fit.ci95.items()},
                       undetermined=list(fit.undetermined))
        out[fit.name] = rec
    # each run's result beside its truth (the simulated C1 at breakage), for the study of the
    # steps' inputs without simulating again
    out["runs"] = [{"source": e.source, "kind": e.kind, "speed_mm_s": e.fit.velocity_mm_s,
                    "acceleration_mm_s2": e.fit.acceleration_mm_s2, "c1_Pa": e.fit.c1_Pa,
                    "c1_stderr_Pa": e.fit.c1_stderr_Pa,
                    "epsilon": e.epsilon if math.isfinite(e.epsilon) else None,
                    "epsilon_stderr": e.epsilon_stderr if math.isfinite(e.epsilon) else None,
                    "c1_true_Pa": truths[e.source]["c1_Pa"],
                    "speed_true_mm_s": truths[e.source]["speed_mm_s"],
                    "acceleration_true_mm_s2": truths[e.source]["acceleration_mm_s2"]}
                   for e in c.ok_runs]
    return out


def _ranges(indices):
    """'0-15, 20' for [0..15, 20]."""
    parts, start = [], None
    for j, i in enumerate(indices):
        if start is None:
            start = i
        if j + 1 == len(indices) or indices[j + 1] != i + 1:
            parts.append(f"{start}" if start == i else f"{start}-{i}")
            start = None
    return ", ".join(parts) or "none"


def load_rows(paths):
    """Rows of the given rows files, one per campaign index (later files do not repeat one)."""
    rows = {}
    for path in paths:
        path = Path(path)
        if not path.exists():
            continue
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                rows.setdefault(int(r["index"]), r)
    return rows


def miss_size(value, lo, hi, truth):
    """The error in half-widths of the interval on the truth's side (> 1: outside)."""
    half = (hi - value) if truth > value else (value - lo)
    return abs(truth - value) / half if half > 0 else math.inf


def misses(rows, law):
    """Every campaign whose 95 % interval of a parameter misses the truth."""
    out = []
    for r in sorted(rows, key=lambda r: r["index"]):
        for n in NAMES:
            step = r["k" if n.startswith("k") else "g"]
            if step["status"] != "ok":
                continue
            truth, value, (lo, hi) = getattr(law, n), step["values"][n], step["ci95"][n]
            if not lo <= truth <= hi:
                out.append({"index": r["index"], "parameter": n, "truth": truth, "value": value,
                            "ci95": [lo, hi], "half_widths": miss_size(value, lo, hi, truth),
                            "side": "over" if value > truth else "under",
                            "flagged_undetermined": n in step["undetermined"]})
    return out


def summarise(rows, law):
    truth = {n: getattr(law, n) for n in NAMES}
    table = []
    for n in NAMES:
        step = "k" if n.startswith("k") else "g"
        ok = [r for r in rows if r[step]["status"] == "ok"]
        inside = [r[step]["ci95"][n][0] <= truth[n] <= r[step]["ci95"][n][1] for r in ok]
        und = [n in r[step]["undetermined"] for r in ok]
        det = [i for i, u in zip(inside, und) if not u]
        vals = np.array([r[step]["values"][n] for r in ok]) if ok else np.array([np.nan])
        lo = np.array([r[step]["ci95"][n][0] for r in ok]) if ok else np.array([np.nan])
        hi = np.array([r[step]["ci95"][n][1] for r in ok]) if ok else np.array([np.nan])
        cover = float(np.mean(inside)) if ok else None
        table.append({"parameter": n, "truth": truth[n], "n_campaigns": len(rows),
                      "n_posed": len(ok), "coverage95": cover,
                      # binomial standard error of the coverage at its own value
                      "coverage95_stderr": math.sqrt(cover * (1 - cover) / len(ok))
                      if ok else None, "n_outside": int(len(ok) - np.sum(inside)),
                      "n_flagged": int(np.sum(und)),
                      "flagged_undetermined": float(np.mean(und)) if ok else None,
                      "coverage95_determined": float(np.mean(det)) if det else None,
                      "median_estimate": float(np.median(vals)),
                      "robust_scatter": 1.4826 * float(np.median(np.abs(vals - np.median(vals)))),
                      "median_ci95": [float(np.median(lo)), float(np.median(hi))]})
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n\n")[0])
    ap.add_argument("--campaigns", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2, help="processes (at most 2)")
    ap.add_argument("--first", type=int, default=0,
                    help="index of the first campaign (campaign i uses the seeds of index i)")
    ap.add_argument("--from-rows", metavar="FILE.jsonl", nargs="+",
                    help="summarise these rows files and OUT.rows.jsonl (merged by campaign "
                         "index) instead of simulating")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" /
                                         "analysis_campaign_coverage"))
    args = ap.parse_args(argv)
    from cell_injection.mechanics.rate_law import ZEBRAFISH

    workers = max(1, min(2, args.workers))
    t0 = time.perf_counter()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows_file = out.with_suffix(".rows.jsonl")
    done = load_rows([rows_file] + list(args.from_rows or []))
    todo = [] if args.from_rows else [i for i in range(args.first, args.first + args.campaigns)
                                      if i not in done]
    if not args.from_rows:
        print(f"{len(done)} campaigns in {rows_file.name}; computing {len(todo)}",
              file=sys.stderr)
    if todo:
        with open(rows_file, "a") as raw, mp.get_context("fork").Pool(workers) as pool:
            for n_done, r in enumerate(pool.imap_unordered(one_campaign, todo), 1):
                done[int(r["index"])] = r
                raw.write(json.dumps(r, default=str) + "\n")
                raw.flush()
                print(f"\r{n_done}/{len(todo)} campaigns, {time.perf_counter() - t0:.0f} s",
                      end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
    elapsed = time.perf_counter() - t0
    rows = [done[i] for i in sorted(done)]
    table = summarise(rows, ZEBRAFISH)
    missed = misses(rows, ZEBRAFISH)
    sim_s = sum(r["simulate_s"] for r in rows)
    ana_s = sum(r["analyse_s"] for r in rows)
    n_sim = sum(r["n_simulated"] for r in rows)
    n_ana = sum(r["n_analysed"] for r in rows)
    # CPU seconds (the process's own): what a run costs whatever else the machine does; older
    # rows without them count with their wall time
    sim_cpu = sum(r.get("simulate_cpu_s", r["simulate_s"]) for r in rows)
    ana_cpu = sum(r.get("analyse_cpu_s", r["analyse_s"]) for r in rows)
    posed = {s: sum(r[s]["status"] == "ok" for r in rows) for s in ("k", "g")}
    lines = ["# Campaign identification: coverage of the 95 % intervals of k and g", "",
             f"{len(rows)} simulated campaigns of 50 embryos (5 runs at each of "
             f"{', '.join(f'{v:g}' for v in SPEEDS_MM_S)} mm/s and of "
             f"{', '.join(f'{a:g}' for a in ACCELERATIONS_MM_S2)} mm/s^2), zebrafish preset, "
             "default noise, cell-top prior 5 um (centre drawn from its spread). Truth: the "
             "simulated law (paper Section 5.2). `flagged` = share of campaigns where the "
             "analysis reports the parameter as not determined.", "",
             f"Step 1 posed in {posed['k']} / {len(rows)}, step 2 in {posed['g']} / {len(rows)}.",
             "", f"Campaigns {_ranges(sorted(r['index'] for r in rows))}; coverage with its "
             "binomial standard error; `outside` = campaigns whose interval misses the truth.",
             "", "| parameter | truth | coverage 95 % | outside | flagged | coverage where "
             "determined | median estimate | robust scatter | median 95 % interval |",
             "|---|---|---|---|---|---|---|---|---|"]

    def pct(x):
        return "-" if x is None else f"{100 * x:.0f} %"

    for s in table:
        se = "" if s["coverage95_stderr"] is None else f" +- {100 * s['coverage95_stderr']:.0f}"
        lines.append(f"| {s['parameter']} | {s['truth']:g} | {pct(s['coverage95'])}{se} | "
                     f"{s['n_outside']} / {s['n_posed']} | {s['n_flagged']} / {s['n_posed']} | "
                     f"{pct(s['coverage95_determined'])} | "
                     f"{s['median_estimate']:.4g} | {s['robust_scatter']:.3g} | "
                     f"[{s['median_ci95'][0]:.3g}, {s['median_ci95'][1]:.3g}] |")
    lines += ["", f"Throughput ({workers} worker(s), the machine shared): simulation "
              f"{n_sim / max(sim_s, 1e-9):.2f} runs/s per worker, analysis "
              f"{n_ana / max(ana_s, 1e-9):.2f} runs/s per worker (with the rate-law refits); "
              f"per CPU second of a worker: simulation {n_sim / max(sim_cpu, 1e-9):.2f} runs/s, "
              f"analysis {n_ana / max(ana_cpu, 1e-9):.2f} runs/s; {elapsed:.0f} s in all "
              f"this invocation."]
    lines += ["", "Misses (error in half-widths of the interval on the truth's side; flagged: "
              "reported as not determined):", ""]
    lines += ["| campaign | parameter | estimate | 95 % interval | truth | half-widths | "
              "flagged |", "|---|---|---|---|---|---|---|"]
    for m in missed:
        lines.append(f"| {m['index']} | {m['parameter']} | {m['value']:.4g} | "
                     f"[{m['ci95'][0]:.4g}, {m['ci95'][1]:.4g}] | {m['truth']:.4g} | "
                     f"{m['half_widths']:.2f} ({m['side']}) | "
                     f"{'yes' if m['flagged_undetermined'] else 'no'} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(
        {"benchmark": "analysis_campaign_coverage", "campaigns": len(rows), "workers": workers,
         "elapsed_s": elapsed, "simulate_runs_per_s": n_sim / max(sim_s, 1e-9),
         "analyse_runs_per_s": n_ana / max(ana_s, 1e-9),
         "simulate_runs_per_cpu_s": n_sim / max(sim_cpu, 1e-9),
         "analyse_runs_per_cpu_s": n_ana / max(ana_cpu, 1e-9), "table": table,
         "misses": missed,
         # the per-run values stay in the rows file
         "campaign_rows": [{k: v for k, v in r.items() if k != "runs"} for r in rows]},
        indent=2, default=lambda x: None if isinstance(x, float)
        and not math.isfinite(x) else str(x)) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
