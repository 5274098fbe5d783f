"""
``cell-injection plan``: the injection of least deformation at puncture, within the stage's
limits and a bound on the end-effector vibration (:mod:`cell_injection.motion.planning`).

    cell-injection plan [--rate-law zebrafish] [--standoff-um 100] [--max-velocity-mm-s 5]
        [--max-acceleration-mm-s2 50] [--max-jerk-m-s3 2] [--mode-frequency-hz 40]
        [--mode-damping 0.05] [--max-vibration-um 0.5] [--json] [--plot FILE] [--csv FILE]

Prints the planned profile, the predicted deformation and force at puncture, and the best
constant velocity and constant acceleration within the same limits.
"""

from __future__ import annotations

import json
import sys

from ..errors import ParameterError


def add_parser(subparsers):
    p = subparsers.add_parser("plan", help="plan the injection that deforms the cell least",
                              description=__doc__.strip().split("\n\n")[0])
    p.add_argument("--rate-law", default="zebrafish", choices=("zebrafish", "simulation"),
                   help="the cell (preset of the mechanics layer)")
    p.add_argument("--standoff-um", type=float, default=100.0,
                   help="travel from the standoff (needle at rest) to the expected cell top")
    p.add_argument("--contact-margin-um", type=float, default=15.0,
                   help="how much earlier the contact may come (3 x the cell top's spread)")
    p.add_argument("--max-velocity-mm-s", type=float, default=None,
                   help="stage velocity limit (default: the stage's)")
    p.add_argument("--max-acceleration-mm-s2", type=float, default=None,
                   help="stage acceleration limit (default: the stage's)")
    p.add_argument("--max-jerk-m-s3", type=float, default=None, help="stage jerk limit")
    p.add_argument("--mode-frequency-hz", dest="mode_frequency_Hz", type=float, default=None,
                   help="end-effector mode frequency")
    p.add_argument("--mode-damping", type=float, default=None, help="its damping ratio")
    p.add_argument("--max-vibration-um", type=float, default=None,
                   help="bound on the needle's vibration amplitude while in the cell")
    p.add_argument("--no-acceleration-in-rate-law", action="store_true",
                   help="the planned ramp's acceleration does not enter Eq. (27)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="FILE", help="figure of the three profiles")
    p.add_argument("--csv", metavar="FILE", help="the planned profile, sampled")
    p.set_defaults(run=run)
    return p


def planner_from_args(args):
    from ..analysis.live import PunctureCriterion
    from ..mechanics import CellModel
    from ..sensing.cell_contact import SimulatedCell
    from . import StageLimits
    from . import planning as pl

    model = CellModel.preset(args.rate_law)
    stage = StageLimits()
    lim = pl.PlanLimits(
        stage.max_velocity_m_s if args.max_velocity_mm_s is None
        else 1e-3 * args.max_velocity_mm_s,
        stage.max_acceleration_m_s2 if args.max_acceleration_mm_s2 is None
        else 1e-3 * args.max_acceleration_mm_s2,
        pl.DEFAULT_MAX_JERK_M_S3 if args.max_jerk_m_s3 is None else args.max_jerk_m_s3)
    mode = pl.VibrationMode(
        pl.DEFAULT_MODE_FREQUENCY_HZ if args.mode_frequency_Hz is None else args.mode_frequency_Hz,
        pl.DEFAULT_MODE_DAMPING_RATIO if args.mode_damping is None else args.mode_damping)
    vib = pl.DEFAULT_MAX_VIBRATION_M if args.max_vibration_um is None \
        else 1e-6 * args.max_vibration_um
    cell = SimulatedCell(model, cell_top_z_m=0.0)
    return pl.InjectionPlanner(model, PunctureCriterion.of_cell(cell), limits=lim, mode=mode,
                               max_vibration_m=vib, standoff_m=1e-6 * args.standoff_um,
                               contact_margin_m=1e-6 * args.contact_margin_um,
                               acceleration_in_rate_law=not args.no_acceleration_in_rate_law)


def run(args) -> int:
    from .planning import plot_plans, write_csv

    planner = planner_from_args(args)
    plans = [planner.plan(), planner.best_constant_velocity(),
             planner.best_constant_acceleration()]
    if args.plot:
        plot_plans(plans, planner, args.plot)
    if args.csv and plans[0].feasible:
        write_csv(plans[0], args.csv)
    doc = {"limits": {"max_velocity_mm_s": 1e3 * planner.limits.max_velocity_m_s,
                      "max_acceleration_mm_s2": 1e3 * planner.limits.max_acceleration_m_s2,
                      "max_jerk_m_s3": planner.limits.max_jerk_m_s3},
           "vibration": {"mode_frequency_Hz": planner.mode.frequency_Hz,
                         "damping_ratio": planner.mode.damping_ratio,
                         "max_vibration_um": 1e6 * planner.max_vibration_m},
           "standoff_um": 1e6 * planner.standoff_m, "rate_law": args.rate_law,
           "plans": [p.as_dict() for p in plans]}
    if args.json:
        json.dump(doc, sys.stdout, indent=2, default=float)
        print()
        return 0 if plans[0].feasible else 1
    print(f"cell: {args.rate_law} preset; stage limits {doc['limits']['max_velocity_mm_s']:g} "
          f"mm/s, {doc['limits']['max_acceleration_mm_s2']:g} mm/s^2, "
          f"{planner.limits.max_jerk_m_s3:g} m/s^3; end-effector mode "
          f"{planner.mode.frequency_Hz:g} Hz, damping {planner.mode.damping_ratio:g}, "
          f"vibration in the cell <= {1e6 * planner.max_vibration_m:g} um; standoff "
          f"{1e6 * planner.standoff_m:g} um")
    best = plans[0]
    if not best.feasible:
        raise ParameterError("plan", best.reason, "", "no feasible injection")
    p = best.profile
    t1, t2 = p.phases_s
    print(f"planned: from rest at the standoff, jerk {p.jerk_m_s3:g} m/s^3 for {1e3 * t1:.2f} ms, "
          f"{1e3 * p.peak_acceleration_m_s2:.4g} mm/s^2 for {1e3 * t2:.2f} ms, jerk "
          f"-{p.jerk_m_s3:g} m/s^3 for {1e3 * t1:.2f} ms, then "
          f"{1e3 * p.cruise_velocity_m_s:.4g} mm/s (ramp over at {1e3 * p.ramp_end_s:.1f} ms, "
          f"contact at {1e3 * best.contact_time_s:.1f} ms)")
    print(f"{'profile':>22} | {'v_c mm/s':>8} | {'a mm/s^2':>8} | {'d_p um':>7} | "
          f"{'F_p uN':>7} | {'C1 kPa':>7} | {'v_p mm/s':>8} | {'t_p ms':>7} | {'vib um':>6}")
    for r in plans:
        if not r.feasible:
            print(f"{r.kind:>22} | {r.reason}")
            continue
        q = r.profile
        print(f"{r.kind:>22} | {1e3 * q.cruise_velocity_m_s:8.4g} | "
              f"{1e3 * q.peak_acceleration_m_s2:8.4g} | {1e6 * r.puncture_deformation_m:7.2f} | "
              f"{1e6 * r.puncture_force_N:7.2f} | {1e-3 * r.puncture_c1_Pa:7.1f} | "
              f"{1e3 * r.puncture_velocity_m_s:8.4g} | {1e3 * r.puncture_time_s:7.1f} | "
              f"{1e6 * r.max_vibration_m:6.3f}")
    return 0
