"""``cell-injection predict`` and ``cell-injection curve``."""

from __future__ import annotations

import csv
import json
import math
import sys

import numpy as np

from ..errors import ParameterError
from ..validation import finite, output_file, positive
from .constitutive import MooneyRivlin
from .formulations import DEFAULT_FORMULATION, FORMULATIONS
from .geometry import CellGeometry
from .model import CellModel
from .rate_law import RATE_LAW_PRESETS, ConstantRateLaw

TIP_DEFAULT_UM = {"simulation": 40.0, "zebrafish": 50.0, "constant": 40.0}

#: most rows of a ``curve`` table (the master curve is a cubic spline of about 50 states: more
#: rows add nothing but size)
MAX_CURVE_POINTS = 100_000


def _cell_options(p):
    g = p.add_argument_group("cell and needle")
    g.add_argument("--cell-radius-um", type=float, default=500.0, help="cell radius r0 [um] (500)")
    g.add_argument("--membrane-thickness-um", type=float, default=3.0,
                   help="membrane thickness h [um] (3)")
    g.add_argument("--tip-radius-um", type=float, default=None,
                   help="needle tip radius rho0 [um] (40 for the simulation preset, 50 for "
                        "zebrafish)")
    g.add_argument("--alpha", type=float, default=0.2, help="Mooney-Rivlin C2/C1 (0.2)")
    g.add_argument("--rate-law", choices=["simulation", "zebrafish", "constant"],
                   default="simulation",
                   help="C1(v, a) of the paper's Section 4 or 5.2, or a constant C1 (Tan et al.)")
    g.add_argument("--c1-mpa", type=float, default=None, help="C1 [MPa] for --rate-law constant")
    g.add_argument("--formulation", choices=FORMULATIONS, default=DEFAULT_FORMULATION,
                   help=f"which problem to solve (default {DEFAULT_FORMULATION}; 'paper' is the "
                        "paper's tangential departure at B)")
    g.add_argument("--velocity-mm-s", type=float, default=1.0,
                   help="injection velocity [mm/s] (1.0)")
    g.add_argument("--acceleration-mm-s2", type=float, default=0.0,
                   help="injection acceleration [mm/s^2] (0)")


def model_from_args(args) -> CellModel:
    tip = args.tip_radius_um if args.tip_radius_um is not None else TIP_DEFAULT_UM[args.rate_law]
    geometry = CellGeometry(positive("cell_radius_um", args.cell_radius_um, "um") * 1e-6,
                            positive("membrane_thickness_um", args.membrane_thickness_um,
                                     "um") * 1e-6,
                            positive("tip_radius_um", tip, "um") * 1e-6)
    if args.rate_law == "constant":
        if args.c1_mpa is None:
            raise ParameterError("c1_mpa", None, "MPa", "--rate-law constant needs --c1-mpa")
        rate = ConstantRateLaw(positive("c1_mpa", args.c1_mpa, "MPa") * 1e6)
    else:
        if args.c1_mpa is not None:
            raise ParameterError("c1_mpa", args.c1_mpa, "MPa",
                                 "only valid with --rate-law constant")
        rate = RATE_LAW_PRESETS[args.rate_law]
    return CellModel(geometry, MooneyRivlin(args.alpha), rate, args.formulation)


def _speed(args):
    v = finite("velocity_mm_s", args.velocity_mm_s, "mm/s")
    a = finite("acceleration_mm_s2", args.acceleration_mm_s2, "mm/s^2")
    return v * 1e-3, a * 1e-3


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


def run_predict(args) -> int:
    model = model_from_args(args)
    v, a = _speed(args)
    if (args.deformation_um is None) == (args.psi_b is None):
        raise ParameterError("deformation_um", args.deformation_um, "um",
                             "give exactly one of --deformation-um or --psi-b")
    d = (None if args.deformation_um is None
         else finite("deformation_um", args.deformation_um, "um") * 1e-6)
    state = model.solve(deformation_m=d, psi_b_rad=args.psi_b, velocity_m_s=v, acceleration_m_s2=a,
                        fields=True, samples=201)
    out = state.summary()
    out["velocity_mm_s"], out["acceleration_mm_s2"] = args.velocity_mm_s, args.acceleration_mm_s2
    if args.fields and state.fields is not None:
        f = state.fields
        out["fields"] = {"psi_rad": f.psi_rad.tolist(), "rho_m": f.rho.tolist(),
                         "eta_m": f.eta.tolist(), "stretch_m": f.stretch_m.tolist(),
                         "stretch_c": f.stretch_c.tolist(),
                         "tension_m_N_per_m": f.tension_m.tolist(),
                         "tension_c_N_per_m": f.tension_c.tolist(),
                         "stress_m_Pa": f.stress_m.tolist(),
                         "stress_c_Pa": f.stress_c.tolist(), "region": f.region.tolist()}
    if args.json:
        json.dump(_clean(out), sys.stdout, indent=2)
        print()
    else:
        if not state.converged:
            print(f"no equilibrium: {state.status}: {state.message}")
        else:
            print(f"formulation      {state.formulation}")
            print(f"C1               {state.c1_Pa / 1e6:.5g} MPa")
            print(f"deformation      {state.deformation_m * 1e6:.4f} um")
            print(f"force            {state.force_N * 1e6:.5g} uN")
            print(f"pressure         {state.pressure_Pa:.5g} Pa")
            print(f"psi_B .. psi_E   {state.psi_b_rad:.4f} {state.psi_c_rad:.4f} "
                  f"{state.psi_d_rad:.4f} {state.psi_e_rad:.4f} rad")
            print(f"contact radius   {state.contact_radius_m * 1e6:.3f} um")
            print(f"residual         {state.residual:.2e}   "
                  f"solve time {state.solve_time_s * 1e3:.1f} ms")
            for w in state.wrinkles:
                print(f"wrinkling        {w.direction} on psi {w.psi_start_rad:.3f}.."
                      f"{w.psi_end_rad:.3f} rad: stress down to {w.min_stress / 1e3:.4g} kPa, "
                      f"wrinkling strain up to {w.max_wrinkle_strain:.3g}")
    return 0 if state.converged else 1


def run_curve(args) -> int:
    model = model_from_args(args)
    v, a = _speed(args)
    lo = positive("min_deformation_um", args.min_deformation_um, "um") * 1e-6
    hi = positive("max_deformation_um", args.max_deformation_um, "um") * 1e-6
    if hi <= lo:
        raise ParameterError("max_deformation_um", args.max_deformation_um, "um",
                             "must exceed --min-deformation-um")
    n = int(args.points)
    if not 2 <= n <= MAX_CURVE_POINTS:
        raise ParameterError("points", n, "1", f"must lie in [2, {MAX_CURVE_POINTS}]")
    output = output_file("output", args.output) if args.output else None
    plot = output_file("plot", args.plot) if args.plot else None
    print(f"building the master curve ({model.formulation}) ...", file=sys.stderr)
    curve = model.master_curve
    print(f"  {curve.delta.size} states, reach d/r0 <= {curve.delta_max:.4f}", file=sys.stderr)
    r0 = model.geometry.cell_radius_m
    if not curve.extends_to_zero and lo < curve.delta_min * r0:
        print(f"  formulation {model.formulation!r} has no state below d = "
              f"{curve.delta_min * r0 * 1e6:.4g} um: the table starts there", file=sys.stderr)
        lo = curve.delta_min * r0
    d = np.linspace(lo, min(hi, model.max_deformation_m), n)
    force = model.force_N(d, v, a)
    pressure = model.pressure_Pa(d, v, a)
    stress = model.max_stress_Pa(d, v, a)
    out = open(output, "w", newline="") if output else sys.stdout
    w = csv.writer(out)
    w.writerow(["deformation_m", "force_N", "pressure_Pa", "max_stress_Pa", "c1_Pa"])
    c1 = model.c1_Pa(v, a)
    for row in zip(d, force, pressure, stress):
        w.writerow([f"{x:.9g}" for x in row] + [f"{c1:.9g}"])
    if output:
        out.close()
    if plot:
        from .figures import paper_figures

        paper_figures(model, plot)
        print(f"figure written to {plot}", file=sys.stderr)
    return 0


def add_parser(sub):
    p = sub.add_parser("predict", help="one equilibrium state as JSON or text")
    _cell_options(p)
    p.add_argument("--deformation-um", type=float, default=None, help="cell deformation d [um]")
    p.add_argument("--psi-b", type=float, default=None, help="prescribe psi_B [rad] instead of d")
    p.add_argument("--fields", action="store_true", help="include the meridian distributions")
    p.add_argument("--json", action="store_true", help="print JSON (keys carry units)")
    p.set_defaults(run=run_predict)
    c = sub.add_parser("curve",
                       help="force-deformation table (CSV) and the paper's Fig. 5/6 panels")
    _cell_options(c)
    c.add_argument("--min-deformation-um", type=float, default=5.0,
                   help="first deformation of the table [um] (5)")
    c.add_argument("--max-deformation-um", type=float, default=300.0,
                   help="last deformation of the table [um] (300; the model's reach if smaller)")
    c.add_argument("--points", type=int, default=100,
                   help=f"rows of the table, evenly spaced in d (100; at most {MAX_CURVE_POINTS})")
    c.add_argument("--output", "-o", default=None, help="CSV file (default: stdout)")
    c.add_argument("--plot", default=None, metavar="FILE.png", help="write the Fig. 5/6 panels")
    c.set_defaults(run=run_curve)
