"""
The contact-edge question: the paper's formulation against the energy minima, same cell.

At each deformation where the paper's formulation has a state, compare it with the plain-membrane
energy minimum and the tension-field (wrinkling) energy minimum: strain energy, pressure, force,
contact angle psi_B, meridional tension at B, crest height.  Below the paper formulation's reach
only the energy methods answer.  Writes benchmarks/results/NAME.{json,md,png} (NAME
formulation_comparison unless --name says otherwise).  For a tip where the paper's start finds no
first state, the plain energy's column is the second method: a minimum with a moving edge B and
T_m(B) > 0 satisfies the paper's equations.

    python benchmarks/formulation_comparison.py [--tip-ratio 0.08] [--alpha 0.2] [--name NAME]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell_injection.mechanics import MooneyRivlin  # noqa: E402
from cell_injection.mechanics import variational  # noqa: E402
from cell_injection.mechanics.ode_solver import PaperSolver  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def tension_at_b(sol):
    d = sol.diagnostics
    return d.get("tension_m_at_B", d.get("tension_m_at_b", float("nan")))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tip-ratio", type=float, default=0.08)
    ap.add_argument("--alpha", type=float, default=0.2)
    ap.add_argument("--elements", type=int, default=400)
    ap.add_argument("--name", default="formulation_comparison",
                    help="result file stem in benchmarks/results")
    args = ap.parse_args(argv)
    law = MooneyRivlin(args.alpha)
    deltas = np.array([0.05, 0.1, 0.2, 0.3, 0.34, 0.4, 0.5, 0.6, 0.7])
    paper = PaperSolver(args.tip_ratio, law)
    rows = {"paper": [], "energy": [], "tension-field": []}
    for d in deltas[::-1]:                                     # from deep, where it exists
        rows["paper"].append(paper.solve(float(d)))
    rows["paper"] = rows["paper"][::-1]
    for name, tf in (("energy", False), ("tension-field", True)):
        rows[name] = variational.energy_curve(args.tip_ratio, law, deltas, tension_field=tf,
                                              n_elements=args.elements, fields=True)
    table = []
    for i, d in enumerate(deltas):
        row = {"delta": float(d)}
        for name in rows:
            s = rows[name][i]
            row[name] = (
                {
                    "converged": True,
                    "force": s.force,
                    "pressure": s.pressure,
                    "energy": s.energy,
                    "psi_b": s.psi_b,
                    "tension_m_at_B": tension_at_b(s),
                    "substrate_contact": s.diagnostics.get("substrate_contact", "moving edge B"),
                    "needle_contact": s.diagnostics.get("needle_contact", "edge"),
                    "crest_height_minus_needle": (
                        float(np.max(s.fields.eta) - (2 - d)) if s.fields is not None else None
                    ),
                    "wrinkles": [
                        (w.direction, w.psi_start_rad, w.psi_end_rad) for w in s.wrinkles
                    ],
                }
                if s.converged
                else {"converged": False, "message": s.message}
            )
        table.append(row)
    lines = ["| d/r0 | F paper | F energy | F tension-field | P paper | P energy | P t-f | "
             "U paper | U energy | U t-f | T_m(B) paper | T_m(B) energy | energy: contact at "
             "B, at the needle |", "|" + "---|" * 14]
    fmt = lambda r, k: f"{r[k]:.5g}" if r.get("converged") else "none"  # noqa: E731
    for row in table:
        p, e, t = row["paper"], row["energy"], row["tension-field"]
        lines.append(
            f"| {row['delta']:.2f} | {fmt(p, 'force')} | {fmt(e, 'force')} | {fmt(t, 'force')} | "
            f"{fmt(p, 'pressure')} | {fmt(e, 'pressure')} | {fmt(t, 'pressure')} | "
            f"{fmt(p, 'energy')} | {fmt(e, 'energy')} | {fmt(t, 'energy')} | "
            f"{fmt(p, 'tension_m_at_B')} | {fmt(e, 'tension_m_at_B')} | "
            + (f"{e['substrate_contact']}, {e['needle_contact']} |" if e["converged"] else "|")
        )
    failed = [r["paper"]["message"] for r in table if not r["paper"]["converged"]]
    if failed:
        lines += ["", f"paper, where it has no state: {failed[0]}"]
    md = "\n".join(lines)
    print(md)
    OUT.mkdir(exist_ok=True)
    (OUT / f"{args.name}.json").write_text(json.dumps(table, indent=2, default=float))
    (OUT / f"{args.name}.md").write_text(
        f"rho0/r0 = {args.tip_ratio}, {law!r}; dimensionless (F / (C1 h r0), P r0 / (C1 h), "
        f"U / (C1 h r0^2), T / (C1 h)); energy methods with {args.elements} elements\n\n"
        + md
        + "\n"
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(13, 5))
    styles = {"paper": "k-", "energy": "b--", "tension-field": "r-."}
    for name, sols in rows.items():
        ok = [s for s in sols if s.converged]
        ax[0].plot(
            [s.deformation for s in ok],
            [s.force for s in ok],
            styles[name],
            marker="o",
            label=name,
        )
    ax[0].set(xlabel="d / r0", ylabel="F / (C1 h r0)", title="force against deformation")
    ax[0].legend()
    i = int(np.flatnonzero(deltas == 0.5)[0])
    for name, sols in rows.items():
        s = sols[i]
        if s.converged:
            f = s.fields
            ax[1].plot(f.rho, f.eta, styles[name], label=f"{name} (psi_B = {s.psi_b:.3f})")
    ax[1].axhline(1.5, color="gray", lw=0.5)
    ax[1].axvline(args.tip_ratio, color="gray", lw=0.5)
    ax[1].set_aspect("equal")
    ax[1].set(xlabel="rho / r0", ylabel="eta / r0", title="meridian at d / r0 = 0.5")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(OUT / f"{args.name}.png", dpi=100)
    return 0


if __name__ == "__main__":
    sys.exit(main())
