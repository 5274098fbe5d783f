"""Benchmark: how well one injection determines C1 and the deformation, on the real zebrafish model.

    python benchmarks/analysis_identifiability.py [--seeds 10]

Monte Carlo over sensor-noise seeds: each run is simulated by the supervisor
(cell_injection.supervision.simulate, the real ``CellModel.preset("zebrafish")``), logged to MCAP,
read back and fitted with the true shape of C1 over the run (the per-run question, without the
campaign's identification), once from the force alone and once with a prior on the contact point
(the cell top known to 5 um).  For each speed and noise level: bias and scatter of C1 and of the
deformation against the fit's own standard error (a ratio near 1 means the reported errors are
honest) and the share of runs within 2 standard errors.  Also the profile likelihood in the
contact position of one run at the default noise (delta chi-square and C1 against z_B), the
evidence for the trade-off.  Writes benchmarks/results/analysis_identifiability.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cell_injection.analysis.campaign import _law_shape, _contact_prior        # noqa: E402
from cell_injection.analysis.chain import ForwardChain                        # noqa: E402
from cell_injection.analysis.curves import CurveCache                         # noqa: E402
from cell_injection.analysis.fit import fit_run                               # noqa: E402
from cell_injection.analysis.loaders import load_mcap                         # noqa: E402
from cell_injection.analysis.specs import cell_spec, chain_spec               # noqa: E402
from cell_injection.mechanics.rate_law import ZEBRAFISH as LAW                # noqa: E402
from cell_injection.sensing.pvdf import DEFAULT_NOISE_STD_V, SensorParameters  # noqa: E402
from cell_injection.supervision.simulate import simulate_injection             # noqa: E402

PRIOR_SIGMA_M = 5e-6


def one(folder, velocity_mm_s, noise_std_V, seed, curves, shape):
    path = folder / f"v{velocity_mm_s:g}_n{noise_std_V:g}_s{seed}.mcap"
    sim = simulate_injection(velocity_mm_s=velocity_mm_s, seed=seed, log_path=path,
                             sensor=SensorParameters(noise_std_V=noise_std_V))
    k = sim.true_puncture_index
    if k is None:
        return None
    # the breaking sample still carries the intact force at its deformation: the paper's point C
    truth = {"c1_Pa": float(sim.c1_Pa[k]), "d_m": float(sim.deformation_m[k])}
    run = load_mcap(path)
    curve = curves(cell_spec(run.metadata, str(path)))
    chain = ForwardChain(chain_spec(run.metadata, run.sample_rate_Hz))
    out = {}
    for name, sigma in (("force_only", None), ("prior_5um", PRIOR_SIGMA_M)):
        prior = _contact_prior(run.metadata, sigma, str(path))
        f = fit_run(run, curve, chain, shape, post_taus_s=(0.005,), contact_prior=prior)
        out[name] = {"c1_err": f.c1_Pa / truth["c1_Pa"] - 1.0, "c1_se": f.c1_stderr_Pa / truth["c1_Pa"],
                     "d_err_um": 1e6 * (f.puncture_deformation_m - truth["d_m"]),
                     "d_se_um": 1e6 * f.puncture_deformation_stderr_m, "fit": f}
    out["truth"] = truth
    out["sim"] = sim
    return out


def summarise(rows):
    a = np.array([[r["c1_err"], r["c1_se"], r["d_err_um"], r["d_se_um"]] for r in rows])
    z_c, z_d = a[:, 0] / a[:, 1], a[:, 2] / a[:, 3]
    return {"n": len(rows), "c1_bias": float(a[:, 0].mean()), "c1_scatter": float(a[:, 0].std(ddof=1)),
            "c1_se_mean": float(a[:, 1].mean()), "c1_scatter_over_se": float(a[:, 0].std(ddof=1) / a[:, 1].mean()),
            "c1_within_2se": float(np.mean(np.abs(z_c) < 2)),
            "d_bias_um": float(a[:, 2].mean()), "d_scatter_um": float(a[:, 2].std(ddof=1)),
            "d_se_mean_um": float(a[:, 3].mean()), "d_within_2se": float(np.mean(np.abs(z_d) < 2))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "analysis_identifiability"))
    args = ap.parse_args(argv)
    shape = _law_shape(LAW.k0, LAW.k1, LAW.k2, (LAW.g0, LAW.g1, LAW.g2))
    curves = CurveCache()
    noises = (DEFAULT_NOISE_STD_V, 0.5 * DEFAULT_NOISE_STD_V, 0.2 * DEFAULT_NOISE_STD_V)
    speeds = (0.2, 1.0, 2.0)
    table = []
    profile = None
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for noise in noises:
            noise_N = SensorParameters(noise_std_V=noise).force_noise_std_N()
            for v in speeds:
                rows = {"force_only": [], "prior_5um": []}
                for seed in range(args.seeds):
                    r = one(folder, v, noise, seed, curves, shape)
                    if r is None:
                        continue
                    for key in rows:
                        rows[key].append(r[key])
                    if profile is None and noise == DEFAULT_NOISE_STD_V and v == 1.0:
                        f = r["force_only"]["fit"]
                        profile = {"velocity_mm_s": v, "seed": seed, "true_contact_z_um": 0.0,
                                   "true_c1_Pa": r["truth"]["c1_Pa"],
                                   "z_um": (1e6 * f.profile["z_m"]).tolist(),
                                   "delta_chi2": f.profile["delta_chi2"].tolist(),
                                   "c1_Pa": f.profile["c1_Pa"].tolist(),
                                   "fit_z_um": 1e6 * f.contact_position_m,
                                   "fit_z_stderr_um": 1e6 * f.contact_position_stderr_m,
                                   "fit_c1_Pa": f.c1_Pa, "fit_c1_stderr_Pa": f.c1_stderr_Pa}
                for key, rr in rows.items():
                    if len(rr) >= 3:
                        table.append({"noise_std_V": noise, "force_noise_rms_uN": 1e6 * noise_N,
                                      "velocity_mm_s": v, "contact": key, **summarise(rr)})
                        s = table[-1]
                        print(f"noise {1e6 * noise_N:4.2f} uN  v {v:3.1f} mm/s  {key:10s}  n {s['n']:2d}  "
                              f"C1 bias {100 * s['c1_bias']:+6.1f}%  scatter {100 * s['c1_scatter']:5.1f}%  "
                              f"se {100 * s['c1_se_mean']:5.1f}%  ratio {s['c1_scatter_over_se']:4.2f}  "
                              f"d bias {s['d_bias_um']:+6.1f} um  scatter {s['d_scatter_um']:5.1f}  "
                              f"se {s['d_se_mean_um']:5.1f}", flush=True)
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"benchmark": "analysis_identifiability", "model": "CellModel.preset('zebrafish') (tension-field)",
              "seeds": args.seeds, "prior_sigma_um": 1e6 * PRIOR_SIGMA_M, "elapsed_s": elapsed,
              "table": table, "profile_example": profile}
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["# Identifiability of C1 and the deformation of one injection (real zebrafish model)", "",
             f"{args.seeds} noise seeds per row; C1 shape over the run from the true rate law; "
             f"prior: the cell top known to {1e6 * PRIOR_SIGMA_M:g} um.  Errors relative to the truth of the "
             "simulated cell; `ratio` = scatter / mean reported standard error (1 = honest errors).", "",
             "| noise rms [uN] | v [mm/s] | contact | C1 bias | C1 scatter | C1 se | ratio | within 2 se "
             "| d bias [um] | d scatter [um] | d se [um] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in table:
        lines.append(f"| {s['force_noise_rms_uN']:.2f} | {s['velocity_mm_s']:g} | {s['contact']} | "
                     f"{100 * s['c1_bias']:+.1f}% | {100 * s['c1_scatter']:.1f}% | {100 * s['c1_se_mean']:.1f}% | "
                     f"{s['c1_scatter_over_se']:.2f} | {100 * s['c1_within_2se']:.0f}% | {s['d_bias_um']:+.1f} | "
                     f"{s['d_scatter_um']:.1f} | {s['d_se_mean_um']:.1f} |")
    if profile:
        lines += ["", f"Profile likelihood in the contact position, {profile['velocity_mm_s']:g} mm/s, seed "
                  f"{profile['seed']}, default noise (true contact at 0 um, true C1 "
                  f"{1e-3 * profile['true_c1_Pa']:.0f} kPa):", "", "| z_B [um] | delta chi2 | C1 [kPa] |",
                  "|---|---|---|"]
        for z, d, c in zip(profile["z_um"], profile["delta_chi2"], profile["c1_Pa"]):
            lines.append(f"| {z:+.1f} | {d:.2f} | {1e-3 * c:.0f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    if profile:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
        ax[0].plot(profile["z_um"], profile["delta_chi2"], "o-")
        ax[0].axhline(1.0, color="k", lw=0.8, ls="--")
        ax[0].axvline(0.0, color="r", lw=0.8, label="true contact")
        ax[0].set_xlabel("contact position z_B [um]")
        ax[0].set_ylabel("profile delta chi-square")
        ax[0].legend()
        ax[1].plot(profile["z_um"], 1e-3 * np.array(profile["c1_Pa"]), "o-")
        ax[1].axhline(1e-3 * profile["true_c1_Pa"], color="r", lw=0.8, label="true C1")
        ax[1].set_xlabel("contact position z_B [um]")
        ax[1].set_ylabel("C1 at breakage [kPa]")
        ax[1].legend()
        fig.suptitle("1 mm/s, default noise: C1 trades off against the contact point")
        fig.tight_layout()
        fig.savefig(out.with_suffix(".png"), dpi=110)
    print(f"results in {out}.json/.md ({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
