"""
``cell-injection campaign``: simulate a whole identification campaign, one log per run.

    cell-injection campaign --out DIR [--velocities-mm-s 0.2,0.5,1,1.5,2]
        [--accelerations-mm-s2 1,2,5,8,10] [--runs-per-setting 5] [--rate-law zebrafish]
        [--k K0,K1,K2 --g G0,G1,G2] [--cell-radius-std-um 10] [--c1-factor-std 0.05]
        [--noise-std-mv 1] [--cell-top-std-um 5] [--seed 0] [--workers N]

Runs in simulated time (no ROS graph); each log has the supervisor's format, so
``cell-injection analyze DIR/run*`` reads each bag as it reads a log of the ROS graph.  Progress
goes
to stderr; the summary with the simulated truth of every run is written to DIR/campaign.json.
``--design PERCENT`` simulates nothing and recommends the velocities and accelerations that
determine k and g to that precision (:mod:`cell_injection.analysis.design`).
"""

from __future__ import annotations

from ..errors import ParameterError
from .campaign import (PAPER_ACCELERATIONS_MM_S2, PAPER_VELOCITIES_MM_S, CampaignSpec,
                       run_campaign, stderr_progress)


def _floats(name: str, unit: str):
    def parse(text: str) -> tuple:
        if text.strip().lower() in ("", "none"):
            return ()
        try:
            return tuple(float(x) for x in text.split(","))
        except ValueError:
            raise ParameterError(name, text, unit,
                                 "must be comma-separated numbers (or 'none')") from None
    return parse


def _csv(values) -> str:
    return ",".join(f"{x:g}" for x in values)


def add_parser(subparsers):
    p = subparsers.add_parser(
        "campaign", help="simulate an identification campaign (one log per run)",
        description=__doc__.strip().split("\n\n")[0])
    p.add_argument("--out", metavar="DIR", help="directory of the logs (created; required "
                                                "unless --design)")
    p.add_argument("--design", type=float, metavar="PERCENT",
                   help="simulate nothing: recommend the velocities and accelerations (from the "
                        "Fisher information, cell-injection design) that determine k0..k2 and "
                        "g0..g2 to this relative 95 %% half-width, for this rate law, noise, "
                        "cell-top uncertainty and population; the given velocities and "
                        "accelerations are the candidates")
    p.add_argument("--velocities-mm-s", default=_csv(PAPER_VELOCITIES_MM_S), metavar="V,V,...",
                   help="constant pierce velocities [mm/s] ('none': no constant-velocity runs; "
                        "default: %(default)s)")
    p.add_argument("--accelerations-mm-s2", default=_csv(PAPER_ACCELERATIONS_MM_S2),
                   metavar="A,A,...", help="constant pierce accelerations [mm/s^2] ('none': no "
                                           "accelerated runs; default: %(default)s)")
    p.add_argument("--runs-per-setting", type=int, default=5, metavar="N",
                   help="embryos injected per speed and per acceleration (default: %(default)s)")
    law = p.add_argument_group("the embryos' rate law, Eq. (27)")
    law.add_argument("--rate-law", choices=("zebrafish", "simulation", "constant"),
                     default="zebrafish", help="a preset of the paper, or a constant C1 "
                                               "(default: %(default)s)")
    law.add_argument("--c1-kpa", type=float, default=150.0,
                     help="C1 [kPa] of --rate-law constant (default: %(default)s)")
    law.add_argument("--k", metavar="K0,K1,K2",
                     help="a custom law: k0 [MPa], k1 [MPa s/mm], k2 [MPa s^2/mm^2] (with --g)")
    law.add_argument("--g", metavar="G0,G1,G2",
                     help="a custom law: g0, g1, g2 [s^2/mm] (with --k)")
    pop = p.add_argument_group("population and set-up")
    pop.add_argument("--cell-radius-um", type=float, default=500.0, help="mean radius r0 [um]")
    pop.add_argument("--cell-radius-std-um", type=float, default=10.0,
                     help="spread of r0 between embryos [um] (default: %(default)s)")
    pop.add_argument("--cell-radius-step-um", type=float, default=5.0,
                     help="r0 is rounded to this step (one master curve per radius; default: "
                          "%(default)s)")
    pop.add_argument("--c1-factor-std", type=float, default=0.05,
                     help="log-normal spread of a per-embryo factor on C1 (default: %(default)s)")
    pop.add_argument("--noise-std-mv", type=float, default=1.0,
                     help="white noise of the amplifier output [mV] (default: %(default)s)")
    pop.add_argument("--cell-top-std-um", type=float, default=5.0,
                     help="uncertainty of the microscope's estimate of the cell top [um]; the "
                          "estimate given to the supervisor is drawn from it "
                          "(default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the whole campaign")
    p.add_argument("--workers", type=int, help="processes (default: the CPUs, at most 2)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(run=run)
    return p


def spec_from_args(args) -> CampaignSpec:
    if (args.k is None) != (args.g is None):
        raise ParameterError("k" if args.k is None else "g", None, "",
                             "a custom rate law needs both --k and --g")
    rate_law, k, g = args.rate_law, (), ()
    if args.k is not None:
        rate_law = "custom"
        k = _floats("k", "MPa, mm/s")(args.k)
        g = _floats("g", "1, mm/s^2")(args.g)
    return CampaignSpec(
        velocities_mm_s=_floats("velocities_mm_s", "mm/s")(args.velocities_mm_s),
        accelerations_mm_s2=_floats("accelerations_mm_s2", "mm/s^2")(args.accelerations_mm_s2),
        runs_per_setting=args.runs_per_setting, rate_law=rate_law, c1_Pa=args.c1_kpa * 1e3,
        k=k, g=g, cell_radius_um=args.cell_radius_um, cell_radius_std_um=args.cell_radius_std_um,
        cell_radius_step_um=args.cell_radius_step_um, c1_factor_std=args.c1_factor_std,
        noise_std_V=args.noise_std_mv * 1e-3, cell_top_std_m=args.cell_top_std_um * 1e-6,
        seed=args.seed)


def design(args, spec) -> int:
    """``--design``: the recommendation of :mod:`cell_injection.analysis.design` for this spec."""
    from ..analysis.design import Protocol
    from ..analysis.design_cli import candidates, plan, print_plan
    from ..analysis.specs import CellSpec
    from ..mechanics.rate_law import RATE_LAW_PRESETS, RateLaw
    from ..sensing.pvdf import SensorParameters
    from ..validation import positive

    target = 0.01 * positive("design", args.design, "%")
    if spec.rate_law == "constant":
        raise ParameterError("rate_law", "constant", "",
                             "--design plans the identification of k and g: give a rate law")
    law = (RateLaw(*spec.k, *spec.g, name="custom") if spec.rate_law == "custom"
           else RATE_LAW_PRESETS[spec.rate_law])
    noise = SensorParameters().sensitivity_N_per_V * spec.noise_std_V
    protocol = Protocol(noise_white_N=noise,
                        prior_sigma_m=spec.cell_top_std_m if spec.cell_top_std_m > 0 else None)
    v = spec.velocities_mm_s if len(spec.velocities_mm_s) >= 3 else (0.2, 2.0)
    a = spec.accelerations_mm_s2 if len(spec.accelerations_mm_s2) >= 2 else (1, 2, 3, 5, 7, 10)
    velocities, accels = candidates(v, a)
    cell = CellSpec(1e-6 * spec.cell_radius_um, 1e-6 * spec.membrane_thickness_um,
                    1e-6 * spec.tip_radius_um,
                    0.2)
    rec, out = plan(law, protocol, cell, target, velocities=velocities, accels=accels,
                    max_runs=1000, c1_factor_std=spec.c1_factor_std)
    print_plan(rec, out, target)
    return 0 if rec.met else 1


def run(args) -> int:
    spec = spec_from_args(args)
    if args.design is not None:
        return design(args, spec)
    if args.out is None:
        raise ParameterError("out", None, "", "give --out DIR (or --design PERCENT)")
    if args.workers is not None and args.workers < 1:
        raise ParameterError("workers", args.workers, "", "must be a positive integer")
    summary = run_campaign(spec, args.out, workers=args.workers,
                           progress=None if args.quiet else stderr_progress)
    done = sum(r["final_phase"] == "done" for r in summary["runs"])
    print(f"{done} of {len(summary['runs'])} runs done; logs in {args.out}")
    return 0 if done else 1
