"""Benchmark: analysing a campaign of 50 injection logs (MCAP), time per log, reading vs fitting.

    python benchmarks/analysis_campaign.py [--n 50] [--logs DIR]

Without ``--logs`` it writes a synthetic campaign first (the zebrafish rate law through the PVDF
sensor chain, half constant-velocity runs from 0.2 to 2 mm/s, half accelerated from 0.25 to
12 mm/s^2; the test fixture test/analysis_synthetic.py, with its stand-in master curve), then
analyses it as ``cell-injection analyze`` does.  With ``--logs DIR`` it analyses the *.mcap files
there with the real CellModel master curve.  Prints a table and writes
benchmarks/results/analysis_campaign.json.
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from cell_injection.analysis.campaign import AnalysisOptions, analyze      # noqa: E402
from cell_injection.analysis.curves import CurveCache                     # noqa: E402
from cell_injection.analysis.loaders import load_mcap                     # noqa: E402


def write_synthetic(folder: Path, n: int):
    from analysis_synthetic import make_run, write_mcap

    n_v = n // 2
    speeds = np.linspace(0.2, 2.0, n_v)
    accels = np.geomspace(0.25, 12.0, n - n_v)
    paths = []
    for i, v in enumerate(speeds):
        run, _ = make_run(velocity_mm_s=float(v), seed=i, source=f"v{i:02d}")
        paths.append(write_mcap(run, folder / f"v{i:02d}_{v:.3f}mm_s.mcap"))
    for i, a in enumerate(accels):
        run, _ = make_run(acceleration_mm_s2=float(a), seed=100 + i, source=f"a{i:02d}")
        paths.append(write_mcap(run, folder / f"a{i:02d}_{a:.3f}mm_s2.mcap"))
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50, help="number of synthetic logs")
    ap.add_argument("--logs", help="analyse the *.mcap files in this directory instead")
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "analysis_campaign.json"))
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        if args.logs:
            paths = sorted(Path(args.logs).glob("*.mcap"))
            curves, source = CurveCache(), f"logs in {args.logs}, CellModel master curve"
        else:
            from analysis_synthetic import fake_curve_factory

            t0 = time.perf_counter()
            paths = write_synthetic(Path(tmp), args.n)
            print(f"wrote {len(paths)} synthetic logs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
            curves, source = CurveCache(fake_curve_factory), "synthetic (test fixture), stand-in master curve"
        sizes = [p.stat().st_size for p in paths]
        t0 = time.perf_counter()
        c = analyze([(str(p), (lambda p=p: load_mcap(p))) for p in paths], AnalysisOptions(),
                    curves=curves, progress=None)
        total = time.perf_counter() - t0

    read = np.array([e.read_time_s for e in c.runs])
    fit = np.array([e.fit_time_s for e in c.runs])
    per_log = read + fit
    ident = total - per_log.sum()
    n_ok = len(c.ok_runs)
    samples = [e.run.time_s.size for e in c.runs if e.run is not None]
    result = {
        "benchmark": "analysis_campaign",
        "source": source,
        "n_logs": len(paths), "n_analysed": n_ok,
        "samples_per_log_median": int(np.median(samples)) if samples else 0,
        "log_size_bytes_median": int(np.median(sizes)) if sizes else 0,
        "total_s": total,
        "per_log_s": {"median": float(np.median(per_log)), "p90": float(np.percentile(per_log, 90)),
                      "max": float(per_log.max()), "mean": float(per_log.mean())},
        "read_s_total": float(read.sum()), "fit_s_total": float(fit.sum()),
        "identification_s": float(ident),
        "share_read": float(read.sum() / total), "share_fit": float(fit.sum() / total),
        "share_identification": float(ident / total),
        "fit_passes": "first fit with constant C1, then refits with the identified rate law until k and g settle",
        "k": c.k.as_dict(), "g": c.g.as_dict(),
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "platform": platform.platform()},
    }
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"{'logs':>5s} {'analysed':>8s} {'total [s]':>10s} {'per log median [ms]':>20s} "
          f"{'p90 [ms]':>9s} {'read':>6s} {'fit':>6s} {'identify':>9s}")
    print(f"{len(paths):5d} {n_ok:8d} {total:10.2f} {1e3 * np.median(per_log):20.1f} "
          f"{1e3 * np.percentile(per_log, 90):9.1f} {100 * result['share_read']:5.1f}% "
          f"{100 * result['share_fit']:5.1f}% {100 * result['share_identification']:8.1f}%")
    print(f"samples per log (median) {result['samples_per_log_median']}, "
          f"log size (median) {result['log_size_bytes_median'] / 1024:.0f} KiB")
    print(f"results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
