"""
``cell-injection design``: the velocities and accelerations that determine k and g.

    cell-injection design --precision 20 [--rate-law zebrafish | --k K0,K1,K2 --g G0,G1,G2]
                          [--pilot REPORT.json] [--cell-top-std-um 5] [--json]

From the Fisher information of the paper's protocol (:mod:`cell_injection.analysis.design`):
each run's Cramer-Rao bound on C1 from the master curve, the noise and the prior on the cell
top, then the two identification steps.  Prints the recommended design (velocities, accelerations,
runs at each) and the predicted 95 % half-width of every parameter, or says which parameter
cannot reach the precision within the run budget.  A pilot campaign's report (``analyze
--output``) supplies the rate law to plan around and the puncture deformations it measured.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from ..errors import ParameterError
from ..validation import non_negative, positive


def add_parser(subparsers):
    p = subparsers.add_parser("design", help="recommend velocities and accelerations that "
                                             "determine k0..k2 and g0..g2 to a given precision",
                              description=__doc__.strip().split("\n\n")[0])
    p.add_argument("--precision", type=float, required=True, metavar="PERCENT",
                   help="relative 95 %% half-width wanted for each of k0, k1, k2, g0, g1, g2 [%%]")
    p.add_argument("--rate-law", choices=("zebrafish", "simulation"), default="zebrafish",
                   help="the rate law expected (planning value)")
    p.add_argument("--k", metavar="K0,K1,K2", help="expected k0, k1, k2 [MPa, mm/s]")
    p.add_argument("--g", metavar="G0,G1,G2", help="expected g0, g1, g2 [1, mm/s^2]")
    p.add_argument("--pilot", metavar="REPORT.json",
                   help="report of a pilot campaign (analyze --output): its identified law and "
                        "its measured puncture deformations")
    # (flag, default, help) of the cell, the protocol and the population (planning values)
    for flag, default, text in (
            ("--cell-radius-um", 500.0, "cell radius r0 [um]"),
            ("--membrane-thickness-um", 3.0, "membrane thickness h [um]"),
            ("--tip-radius-um", 50.0, "needle tip radius [um]"),
            ("--alpha", 0.2, "Mooney-Rivlin C2/C1"),
            ("--deformation-um", 200.0, "deformation at the puncture [um] (without a pilot)"),
            ("--standoff-um", 100.0,
             "height above the cell top where an accelerated pierce starts from rest"),
            ("--noise-white-un", 10.2,
             "white force noise before the low-pass [uN rms] (1 mV x 0.0102 mN/mV)"),
            ("--cell-top-std-um", 5.0, "uncertainty of the expected cell top, the contact "
                                       "point's prior [um] (0: the contact point from the force "
                                       "alone)"),
            ("--c1-factor-std", 0.0, "relative spread of C1 between embryos (e.g. 0.05)")):
        p.add_argument(flag, type=float, default=default, help=text)
    p.add_argument("--velocities-mm-s", default="0.2,2.0", metavar="V1,V2,...",
                   help="candidate pierce velocities [mm/s] (two: a range, 19 between them)")
    p.add_argument("--accelerations-mm-s2", default="1,2,3,5,7,10", metavar="A1,A2,...",
                   help="candidate accelerations [mm/s^2]")
    p.add_argument("--max-runs", type=int, default=400, help="run budget")
    p.add_argument("--json", action="store_true", help="print the recommendation as JSON")
    p.set_defaults(run=run)
    return p


def _floats(name, text, n=None):
    try:
        vals = [float(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ParameterError(name, text, "", "must be comma-separated numbers") from None
    if n is not None and len(vals) != n:
        raise ParameterError(name, text, "", f"needs {n} comma-separated numbers")
    return vals


def _pilot(path):
    try:
        with open(path) as fh:
            rep = json.load(fh)
    except (OSError, ValueError) as exc:
        raise ParameterError("pilot", str(path), "",
                             f"cannot be read as a report: {exc}") from None
    camp = rep.get("campaign") or {}
    k, g = camp.get("k") or {}, camp.get("g") or {}
    law = None
    if k.get("status") == "ok" and g.get("status") == "ok":
        law = {**k["values"], **g["values"]}
    pts = {"v": [], "a": []}
    for r in rep.get("runs", []):
        if r.get("status") != "ok" or not r.get("puncture_deformation_m"):
            continue
        kind = "a" if r.get("kind") == "accelerated" else "v"
        x = r.get("acceleration_mm_s2") if kind == "a" else r.get("velocity_mm_s")
        if x and x > 0:
            pts[kind].append((float(x), float(r["puncture_deformation_m"])))
    return law, pts


def _deformation_fn(pts, default_m):
    """d_C(kind, value): log-log interpolation of the pilot's deformations (clamped)."""
    tables = {}
    for kind, rows in pts.items():
        if len(rows) >= 2:
            rows = sorted(rows)
            tables[kind] = (np.log([x for x, _ in rows]), np.log([d for _, d in rows]))
        elif rows:
            tables[kind] = None, rows[0][1]

    def fn(kind, value):
        t = tables.get(kind)
        if t is None:
            return default_m
        if t[0] is None:
            return t[1]
        return float(np.exp(np.interp(math.log(value), t[0], t[1])))
    return fn, {k: len(v) for k, v in pts.items()}


def plan(law, protocol, spec, target, *, velocities, accels, max_runs=400, c1_factor_std=0.0,
         pilot_points=None):
    """(recommendation, its JSON dict, rel_bound) for a cell ``spec`` and a ``protocol``."""
    from .curves import CurveCache
    from .design import recommend, run_c1_bound_rel

    cell = CurveCache()(spec)
    d_fn, n_pilot = _deformation_fn(pilot_points or {"v": [], "a": []}, protocol.deformation_m)

    def rel_bound(kind, value):
        kw = {"velocity_mm_s": value} if kind == "v" else {"acceleration_mm_s2": value}
        return run_c1_bound_rel(cell, law, protocol=protocol, deformation_m=d_fn(kind, value),
                                **kw)

    rec = recommend(law, target, rel_bound, velocities_mm_s=velocities, accelerations_mm_s2=accels,
                    max_runs=max_runs, c1_factor_std=c1_factor_std, protocol=protocol)
    out = rec.as_dict()
    out["rate_law"] = law.as_dict()
    out["per_run_c1_bound_rel"] = [{"kind": k, "value": x, "bound": rel_bound(k, x),
                                    "deformation_m": d_fn(k, x)}
                                   for k, x, _ in rec.precision.design]
    out["pilot_points"] = n_pilot
    return rec, out


def print_plan(rec, out, target, stream=None):
    stream = sys.stdout if stream is None else stream
    print(f"rate law planned around: {out['rate_law']}", file=stream)
    print(f"{'setting':>18s} {'runs':>5s} {'d_C [um]':>9s} {'C1 bound/run':>13s}", file=stream)
    for row, (k, x, n) in zip(out["per_run_c1_bound_rel"], rec.precision.design):
        unit = "mm/s" if k == "v" else "mm/s^2"
        label = f"{'v' if k == 'v' else 'a'} = {x:.3g} {unit}"
        print(f"{label:>18s} {n:5d} {1e6 * row['deformation_m']:9.0f} "
              f"{100 * row['bound']:12.1f}%", file=stream)
    print(f"total {rec.runs} runs; predicted 95 % half-widths (target {100 * target:g} %):",
          file=stream)
    for name in ("k0", "k1", "k2", "g0", "g1", "g2"):
        print(f"  {name} = {rec.precision.values[name]:.4g} "
              f"+- {100 * rec.precision.rel_halfwidth[name]:.3g} %", file=stream)
    for note in rec.notes:
        print(note, file=sys.stderr)


def candidates(velocities, accels):
    """Candidate velocities (two values: a range of 19) and accelerations, checked."""
    velocities = list(velocities)
    if len(velocities) == 2:
        velocities = list(np.linspace(min(velocities), max(velocities), 19))
    for x in list(velocities) + list(accels):
        positive("velocities_mm_s/accelerations_mm_s2", x, "mm/s or mm/s^2")
    return velocities, list(accels)


def run(args) -> int:
    from ..mechanics.rate_law import RATE_LAW_PRESETS, RateLaw
    from .design import Protocol
    from .specs import CellSpec

    target = 0.01 * positive("precision", args.precision, "%")
    law = RATE_LAW_PRESETS[args.rate_law]
    pts = {"v": [], "a": []}
    if args.pilot:
        pilot_law, pts = _pilot(args.pilot)
        if pilot_law is not None:
            law = RateLaw(**{n: float(pilot_law[n]) for n in
                             ("k0", "k1", "k2", "g0", "g1", "g2")}, name="pilot")
    if args.k or args.g:
        k = _floats("k", args.k, 3) if args.k else [law.k0, law.k1, law.k2]
        g = _floats("g", args.g, 3) if args.g else [law.g0, law.g1, law.g2]
        law = RateLaw(*k, *g, name="given")
    prior = non_negative("cell_top_std_um", args.cell_top_std_um, "um")
    protocol = Protocol(deformation_m=1e-6 * positive("deformation_um", args.deformation_um, "um"),
                        standoff_m=1e-6 * positive("standoff_um", args.standoff_um, "um"),
                        noise_white_N=1e-6 * positive("noise_white_un", args.noise_white_un, "uN"),
                        prior_sigma_m=1e-6 * prior if prior > 0 else None)
    velocities, accels = candidates(_floats("velocities_mm_s", args.velocities_mm_s),
                                    _floats("accelerations_mm_s2", args.accelerations_mm_s2))
    spec = CellSpec(1e-6 * positive("cell_radius_um", args.cell_radius_um, "um"),
                    1e-6 * positive("membrane_thickness_um", args.membrane_thickness_um, "um"),
                    1e-6 * positive("tip_radius_um", args.tip_radius_um, "um"),
                    non_negative("alpha", args.alpha, "1"))
    rec, out = plan(law, protocol, spec, target, velocities=velocities, accels=accels,
                    max_runs=int(positive("max_runs", args.max_runs, "")),
                    c1_factor_std=non_negative("c1_factor_std", args.c1_factor_std, "1"),
                    pilot_points=pts)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print_plan(rec, out, target)
    return 0 if rec.met else 1
