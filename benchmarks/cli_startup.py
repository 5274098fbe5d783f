"""
Start-up cost of the ``cell-injection`` command: wall and CPU time of a fresh process.

    python benchmarks/cli_startup.py [--runs 5] [--source DIR]

Times ``cell-injection predict --help`` and a ``--formulation paper`` request outside the
formulation's domain (d/r0 = 0.2 for the simulation cell), answered from the domain on disk: the
domain is mapped once into a temporary cache first (that first request is timed too).  Each
command runs ``--runs`` times in a new interpreter (``python -m cell_injection.cli``); CPU time
is the child's user + system time.  ``--source DIR`` times the package in another source tree
(an older commit unpacked there, for a before/after table).  Writes
benchmarks/results/cli_startup.json and .md (or cli_startup_NAME with ``--name``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "results"
PAPER = ["predict", "--deformation-um", "100", "--formulation", "paper", "--json"]


def timed(argv, env, cwd):
    """(wall s, CPU s, exit code) of one fresh ``python -m cell_injection.cli ARGV``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "cell_injection.cli", *argv], env=env, cwd=cwd,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, p.returncode


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--source", default=str(REPO), help="source tree of the package to time")
    ap.add_argument("--name", default="", help="suffix of the result files")
    args = ap.parse_args(argv)
    source = Path(args.source).resolve()
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PYTHONPATH=str(source), CELL_INJECTION_CACHE=cache,
                   PYTHONDONTWRITEBYTECODE="1")
        # the source tree first on the path (the interpreter's own folder is cwd for -m)
        wall, cpu, code = timed(PAPER, env, source)
        rows.append({"command": " ".join(PAPER), "case": "first request (maps the domain)",
                     "wall_s": [wall], "cpu_s": [cpu], "exit_code": code})
        for case, cmd in (("--help", ["predict", "--help"]),
                          ("outside the cached domain", PAPER)):
            runs = [timed(cmd, env, source) for _ in range(args.runs)]
            rows.append({"command": " ".join(cmd), "case": case,
                         "wall_s": [r[0] for r in runs], "cpu_s": [r[1] for r in runs],
                         "exit_code": runs[-1][2]})
    load = os.getloadavg()
    lines = [f"source {source}; load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}; "
             f"medians (min, max) of the runs", "",
             "| command | case | runs | wall s | CPU s | exit |", "|---|---|---|---|---|---|"]
    for r in rows:
        w, c = r["wall_s"], r["cpu_s"]
        lines.append(f"| `cell-injection {r['command']}` | {r['case']} | {len(w)} | "
                     f"{statistics.median(w):.2f} ({min(w):.2f}, {max(w):.2f}) | "
                     f"{statistics.median(c):.2f} ({min(c):.2f}, {max(c):.2f}) | "
                     f"{r['exit_code']} |")
    md = "\n".join(lines)
    print(md)
    stem = "cli_startup" + (f"_{args.name}" if args.name else "")
    OUT.mkdir(exist_ok=True)
    (OUT / f"{stem}.json").write_text(json.dumps({"source": str(source), "load_average": load,
                                                  "rows": rows}, indent=2))
    (OUT / f"{stem}.md").write_text(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
