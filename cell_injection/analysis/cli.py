"""
``cell-injection analyze``: replay injection logs and identify the rate law (paper Section 5).

    cell-injection analyze BAG [BAG2 ...] [--csv FILE ...] [--json] [--plot-dir DIR]

Per run: contact B, puncture C, C1 with its standard error, puncture force and deformation;
for the campaign: k0..k2 and g0..g2 with 95 % intervals.  Progress goes to stderr; ``--json``
prints the full report on stdout.  Exit status 0 if at least one run was analysed, 1 if none.
"""

from __future__ import annotations

import math
import sys

from ..validation import in_range, non_negative, output_file, output_folder, positive
from .campaign import AnalysisOptions, analyze
from .curves import CurveCache


def add_parser(subparsers):
    p = subparsers.add_parser(
        "analyze",
        help="analyse injection logs: C1 per run, k and g of Eq. (27)",
        description=__doc__.strip().split("\n\n")[0],
    )
    p.add_argument("logs", nargs="*", metavar="BAG",
                   help="logs written by the supervisor: rosbag2 bag folders or bare .mcap files")
    p.add_argument(
        "--csv",
        action="append",
        default=[],
        metavar="FILE",
        help="a CSV run: time, needle position and force columns with units in the header "
        "(e.g. time_s,position_um,force_mN); repeatable",
    )
    p.add_argument("--json", action="store_true", help="print the JSON report on stdout")
    p.add_argument("--output", metavar="FILE", help="also write the JSON report to FILE")
    p.add_argument("--plot-dir", metavar="DIR", help="write figures (PNG) into DIR")
    g = p.add_argument_group("cell (override the log; needed for a CSV without metadata)")
    g.add_argument("--cell-radius-um", type=float, help="cell radius r0 [um]")
    g.add_argument("--membrane-thickness-um", type=float, help="membrane thickness h [um]")
    g.add_argument("--tip-radius-um", type=float, help="needle tip radius rho0 [um]")
    g.add_argument("--alpha", type=float, help="Mooney-Rivlin C2/C1 (default 0.2 for CSV runs)")
    g.add_argument("--formulation", choices=("paper", "energy", "tension-field"),
                   help="mechanics formulation of the master curve")
    f = p.add_argument_group("sensor chain (override the log)")
    f.add_argument(
        "--lowpass-cutoff-hz", dest="lowpass_cutoff_Hz", type=float,
        help="low-pass cut-off of the force signal [Hz]"
    )
    f.add_argument("--lowpass-order", type=int, help="Butterworth order of the low-pass")
    f.add_argument("--amplifier-time-constant-s", type=float,
                   help="charge-amplifier time constant [s] ('inf' for a DC-coupled amplifier)")
    i = p.add_argument_group("identification")
    i.add_argument("--acceleration-threshold-mm-s2", type=float, default=0.05,
                   help="runs with a larger |a| in contact are accelerated runs [mm/s^2]")
    i.add_argument(
        "--initial-law",
        choices=("zebrafish", "simulation", "none"),
        default="zebrafish",
        help="rate law that shapes C1 over each run in the first refit (the iteration then "
        "uses the identified law until k and g settle); 'none' starts from a constant C1",
    )
    i.add_argument(
        "--contact-prior-um",
        type=float,
        metavar="SIGMA",
        help="the cell top the supervisor expected (expected_cell_top_z_m in the log, e.g. "
        "measured in the microscope image) is the contact point to within SIGMA [um]: "
        "a prior on the contact point, which the force alone determines poorly when the "
        "noise hides the soft start of the contact",
    )
    i.add_argument("--contact-prior-file", metavar="FILE.csv",
                   help="per-run (per-embryo) cell tops: a CSV with columns file (the log's "
                        "path, name or stem), cell_top_um and sigma_um, e.g. from the microscope "
                        "images; wins over the log's own estimate")
    i.add_argument("--no-logged-prior", action="store_true",
                   help="ignore the uncertainty of the expected cell top a log states "
                        "(supervisor cell_top_std_m): the contact point from the force alone "
                        "unless a prior is given here")
    i.add_argument("--no-anchor", action="store_true",
                   help="fit g0, g1, g2 freely instead of holding epsilon(0) = 1")
    i.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(run=run)
    return p


def options_from_args(args) -> AnalysisOptions:
    cell = {}
    if args.cell_radius_um is not None:
        cell["cell_radius_m"] = 1e-6 * positive("cell_radius_um", args.cell_radius_um, "um")
    if args.membrane_thickness_um is not None:
        cell["membrane_thickness_m"] = 1e-6 * positive("membrane_thickness_um",
                                                       args.membrane_thickness_um, "um")
    if args.tip_radius_um is not None:
        cell["tip_radius_m"] = 1e-6 * positive("tip_radius_um", args.tip_radius_um, "um")
    if args.alpha is not None:
        cell["alpha"] = non_negative("alpha", args.alpha, "1")
    if args.formulation is not None:
        cell["formulation"] = args.formulation
    chain = {}
    if args.lowpass_cutoff_Hz is not None:
        chain["lowpass_cutoff_Hz"] = positive("lowpass_cutoff_Hz", args.lowpass_cutoff_Hz, "Hz")
    if args.lowpass_order is not None:
        chain["lowpass_order"] = int(in_range("lowpass_order", args.lowpass_order, 1, 8, "1"))
    if args.amplifier_time_constant_s is not None:
        tau = args.amplifier_time_constant_s
        chain["amplifier_time_constant_s"] = (
            math.inf if tau == math.inf else positive("amplifier_time_constant_s", tau, "s")
        )
    from ..mechanics.rate_law import RATE_LAW_PRESETS

    initial = None if args.initial_law == "none" else RATE_LAW_PRESETS[args.initial_law]
    prior = None
    if args.contact_prior_um is not None:
        prior = 1e-6 * positive("contact_prior_um", args.contact_prior_um, "um")
    priors = {}
    if args.contact_prior_file:
        priors = read_contact_priors(args.contact_prior_file)
    return AnalysisOptions(
        cell=cell,
        chain=chain,
        initial_law=initial,
        contact_prior_sigma_m=prior,
        contact_priors=priors,
        use_logged_prior=not args.no_logged_prior,
        acceleration_threshold_mm_s2=non_negative(
            "acceleration_threshold_mm_s2", args.acceleration_threshold_mm_s2, "mm/s^2"
        ),
        anchor_zero=not args.no_anchor,
    )


def read_contact_priors(path) -> dict:
    """``{file: (z_m, sigma_m)}`` from a CSV with columns file, cell_top_um, sigma_um."""
    import csv

    from ..errors import ParameterError

    out = {}
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ParameterError("contact_prior_file", str(path), "",
                             f"cannot be read: {exc}") from None
    for n, row in enumerate(rows, 2):
        try:
            key = row["file"].strip()
            z = 1e-6 * float(row["cell_top_um"])
            s = 1e-6 * positive("sigma_um", float(row["sigma_um"]), "um")
        except (KeyError, TypeError, ValueError, AttributeError):
            raise ParameterError("contact_prior_file", f"{path} line {n}", "",
                                 "needs the columns file, cell_top_um [um] and sigma_um [um], "
                                 "with numbers") from None
        out[key] = (z, s)
    return out


def _summary(c, stream):
    w = max([4] + [len(e.source) for e in c.runs])      # whole file names, never cut
    print(f"{'file':{w}s} {'kind':18s} {'C1 [kPa]':>8s} {'95 % interval':>17s} {'bound':>6s} "
          f"{'F_C [mN]':>8s} {'d_C [um]':>8s} {'v [mm/s]':>8s} {'a [mm/s2]':>9s}", file=stream)
    for e in c.runs:
        if e.status != "ok":
            print(f"{e.source:{w}s} ERROR {e.error}", file=stream)
            continue
        f = e.fit
        lo, hi = f.c1_ci95_Pa
        bound = f"{100 * f.bound.rel:5.1f}%" if f.bound is not None else "     -"
        print(f"{e.source:{w}s} {e.kind:18s} {1e-3 * f.c1_Pa:8.2f} "
              f"[{1e-3 * lo:7.2f}, {1e-3 * hi:7.2f}] {bound} "
              f"{1e3 * f.puncture_force_N:8.4f} {1e6 * f.puncture_deformation_m:8.2f} "
              f"{f.velocity_mm_s:8.3f} {f.acceleration_mm_s2:9.3f}", file=stream)
        if f.bound is not None:
            prior = ("no prior on the cell top" if f.contact_prior is None else
                     f"cell top prior +-{1e6 * f.contact_prior[1]:.3g} um")
            print(f"{'':{w}s}   bound {100 * f.bound.rel:.2g} % ({prior}); would shrink with: "
                  f"{f.bound.shrink()}", file=stream)
    for fit in (c.k, c.g):
        if fit.ok:
            txt = ", ".join(
                (
                    f"{n} = {fit.values[n]:.4g} [{fit.ci95[n][0]:.4g}, {fit.ci95[n][1]:.4g}]"
                    if n not in fit.undetermined
                    else f"{n} not determined"
                )
                for n in fit.parameters
            )
            print(f"{fit.name}: {txt}", file=stream)
            for n, why in fit.undetermined.items():
                print(f"  {n}: {why}", file=stream)
        else:
            print(f"{fit.name}: {fit.status}: {fit.reason}", file=stream)


def run(args) -> int:
    from .loaders import load_csv, load_mcap
    from .report import dumps

    if not args.logs and not args.csv:
        print(
            "cell-injection analyze: error: give at least one BAG or --csv FILE", file=sys.stderr
        )
        return 2
    options = options_from_args(args)
    if args.output:
        output_file("output", args.output)
    if args.plot_dir:
        output_folder("plot_dir", args.plot_dir)
    loaders = [(p, (lambda p=p: load_mcap(p))) for p in args.logs]
    loaders += [(p, (lambda p=p: load_csv(p))) for p in args.csv]
    campaign = analyze(
        loaders, options, curves=CurveCache(), progress=None if args.quiet else sys.stderr
    )
    text = dumps(campaign)
    if args.output:
        with open(args.output, "w") as fh:
            fh.write(text + "\n")
    if args.plot_dir:
        from .figures import write_figures

        paths = write_figures(campaign, args.plot_dir)
        if not args.quiet:
            print(f"{len(paths)} figures in {args.plot_dir}", file=sys.stderr)
    if args.json:
        print(text)
    else:
        _summary(campaign, sys.stdout)
    return 0 if campaign.ok_runs else 1
