"""
The plain membrane (`energy`) below the moving edge's reach: node-wise substrate contact.

    python benchmarks/plain_energy_reach.py [--quick]

For rho0/r0 = 0.08, alpha = 0.2 and d/r0 from 0.012 to 0.35: the force at 200, 400 and 800
elements (which substrate contact answered), the discrete KKT margins, the second-order check,
force balance, F = dU/dd (central differences of warm solves, step 1e-4, 400 elements), the
relaxed (tension-field) collocation force and energy beside the plain ones, and node-wise
contact with the relaxed energy against that collocation solution.  CPU time
(time.process_time) beside wall time: the machine may be shared.
Writes benchmarks/results/plain_energy_reach.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from cell_injection.mechanics.constitutive import MooneyRivlin
from cell_injection.mechanics.formulations import backend
from cell_injection.mechanics.variational import energy_curve, envelope_check, solve_energy

TIP = 0.08
LAW = MooneyRivlin(0.2)
DELTAS = (0.012, 0.02, 0.05, 0.1, 0.2, 0.25, 0.28, 0.3, 0.35)
ELEMENTS = (200, 400, 800)
HERE = os.path.dirname(os.path.abspath(__file__))


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def run(elements, deltas):
    curves, timing = {}, {}
    for n in elements:
        sols, wall, cpu = _timed(lambda: energy_curve(TIP, LAW, deltas, n_elements=n))
        curves[n], timing[n] = sols, {"wall_s": wall, "cpu_s": cpu}
        print(f"{n} elements: {sum(s.converged for s in sols)}/{len(sols)} converged, "
              f"wall {wall:.1f} s, CPU {cpu:.1f} s", flush=True)
    relaxed = backend("tension-field", TIP, LAW)
    mid = 400 if 400 in elements else elements[-1]
    rows = []
    for i, d in enumerate(deltas):
        row = {"delta": d}
        for n in elements:
            s = curves[n][i]
            row[f"force_{n}"] = s.force
            row[f"contact_{n}"] = s.diagnostics.get("substrate_contact") if s.converged else \
                s.message
        s = curves[mid][i]
        if s.converged:
            dg = s.diagnostics
            row.update(kkt=dg.get("kkt"), second_order_minimum=dg["second_order_minimum"],
                       force_balance_error=s.force_balance_error)
            row["envelope_error"] = envelope_check(s, LAW, step=1e-4)[1]
            row["energy_plain"] = s.energy
        tf = relaxed.solve(d, fields=False)
        row["force_relaxed"] = tf.force if tf.converged else None
        row["energy_relaxed"] = tf.energy if tf.converged else None
        if d <= 0.3 and tf.converged:
            nw, wall, cpu = _timed(lambda: solve_energy(TIP, LAW, d, n_elements=mid,
                                                        tension_field=True,
                                                        substrate_contact="nodes", fields=False))
            row["relaxed_node_wise_vs_collocation"] = (
                abs(nw.force / tf.force - 1.0) if nw.converged else None)
        rows.append(row)
        print({k: v for k, v in row.items() if k != "kkt"}, flush=True)
    return rows, timing


def _fmt(x, spec=".6g"):
    return "-" if x is None else format(x, spec)


def write(rows, timing, elements, load):
    out = os.path.join(HERE, "results")
    os.makedirs(out, exist_ok=True)
    meta = {"tip_ratio": TIP, "law": repr(LAW), "elements": list(elements), "timing": timing,
            "load_average": load, "machine": platform.platform()}
    with open(os.path.join(out, "plain_energy_reach.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    head = "| d/r0 | " + " | ".join(f"F ({n})" for n in elements) + \
        " | contact | KKT min reaction / max | lowest free node | 2nd order | balance |" \
        " F vs dU/dd | F relaxed | U plain / U relaxed | node-wise relaxed vs collocation |"
    lines = [f"Plain membrane, rho0/r0 = {TIP}, {LAW!r}; F = F / (C1 h r0).  Load average "
             f"{load}.  Time per curve: " + ", ".join(
                 f"{n} elements {t['cpu_s']:.1f} s CPU ({t['wall_s']:.1f} s wall)"
                 for n, t in timing.items()) + ".", "", head,
             "|" + "---|" * (head.count("|") - 1)]
    mid = 400 if 400 in elements else elements[-1]
    for r in rows:
        kkt = r.get("kkt") or {}
        ratio = (r["energy_plain"] / r["energy_relaxed"]
                 if r.get("energy_plain") and r.get("energy_relaxed") else None)
        lines.append(
            f"| {r['delta']:g} | " + " | ".join(_fmt(r[f'force_{n}'], '.7g') for n in elements)
            + f" | {str(r[f'contact_{mid}'])[:40]} | {_fmt(kkt.get('min_reaction_ratio'), '.2e')}"
            f" | {_fmt(kkt.get('min_free_eta'), '.2e')} | {r.get('second_order_minimum', '-')}"
            f" | {_fmt(r.get('force_balance_error'), '.1e')}"
            f" | {_fmt(r.get('envelope_error'), '.1e')}"
            f" | {_fmt(r['force_relaxed'], '.7g')} | {_fmt(ratio, '.4f')}"
            f" | {_fmt(r.get('relaxed_node_wise_vs_collocation'), '.1e')} |")
    with open(os.path.join(out, "plain_energy_reach.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--quick", action="store_true", help="200 and 400 elements, four states")
    a = p.parse_args()
    elements = ELEMENTS[:2] if a.quick else ELEMENTS
    deltas = (0.012, 0.1, 0.2, 0.3) if a.quick else DELTAS
    load = os.getloadavg()[0]
    rows, timing = run(elements, deltas)
    write(rows, timing, elements, round(load, 1))


if __name__ == "__main__":
    main()
