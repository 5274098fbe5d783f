"""
Benchmark: a planned injection run in simulated time, against its plan and its live prediction.

    python benchmarks/planned_injection.py [--runs 200]

The default plan of ``cell-injection plan`` (zebrafish preset) is run by a pure simulated-time
loop at 1 kHz: the needle starts at rest at the standoff above the microscope's estimate of the
cell top (drawn 5 um around the truth), the stage follows the planned S-curve exactly, the tip
adds the end-effector's deflection (the planner's vibration mode), the simulated cell
(:class:`~cell_injection.sensing.cell_contact.SimulatedCell`: the stage's velocity, and its
acceleration counted as the planner counts it) and the PVDF chain (default noise) give the
measured force.  Per run: the simulated deformation and force at puncture against the plan's
prediction, and the live estimate (:class:`~cell_injection.analysis.live.LiveEstimator`, the plan
as its forecast of the motion, updates every 20 samples) at the first update at or after 90 %
of the true deformation.  This loop adds the end-effector's deflection, which the stage does
not model; the same plan is also run by the supervisor and the stage simulator
(:func:`~cell_injection.supervision.simulate.simulate_injection`, ``pierce_mode`` "planned": the
plan sent as a sampled trajectory, the cell top where the supervisor expects it, the live
estimate at 50 Hz), same seeds, compared with the plan the same way; on the graph:
``benchmarks/ros_planned_injection.py``.

Writes benchmarks/results/planned_injection.{json,md} and planned_injection.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

PRIOR_SIGMA_M = 5e-6
BLOCK = 20
REST_S = 0.1


def simulate(plan, planner, model, criterion, curve, chain_spec, seed, block=BLOCK):
    from cell_injection.analysis.chain import ForwardChain
    from cell_injection.analysis.live import LiveEstimator, rate_law_shape
    from cell_injection.motion import Motion
    from cell_injection.sensing import SensorChain, SensorParameters
    from cell_injection.sensing.cell_contact import SimulatedCell

    rng = np.random.default_rng([seed, 4243])
    top_est = PRIOR_SIGMA_M * rng.standard_normal()
    z0 = top_est + planner.standoff_m
    prof = plan.profile
    dt = 1e-3
    t = np.arange(-REST_S, 2.0, dt)
    tt = np.clip(t, 0.0, None)
    s, v, a, _ = prof.state(tt)
    a_mid = prof.state(np.clip(t + 0.5 * dt, 0.0, None))[2]
    x = planner.mode.response_m(a_mid, dt)
    tip = z0 - (s + x)
    counts = planner.acceleration_in_rate_law
    motion = np.where(t < 0, int(Motion.IDLE),
                      np.where(a > 0, int(Motion.CONSTANT_ACCELERATION),
                               int(Motion.CONSTANT_VELOCITY)))
    if not counts:
        motion = np.where(motion == int(Motion.CONSTANT_ACCELERATION), int(Motion.RAMP), motion)
    cell = SimulatedCell(model, cell_top_z_m=0.0)
    sensor = SensorChain(replace(SensorParameters(), seed=seed))
    force = np.zeros(t.size)
    k_p = None
    for k in range(t.size):
        acc = max(a[k], 0.0) if motion[k] == int(Motion.CONSTANT_ACCELERATION) else 0.0
        r = cell.step(float(tip[k]), float(v[k]), acc, time_s=float(t[k]))
        force[k] = sensor.step(r.true_force_N).force_N
        if r.punctured:
            k_p = k
            break
    if k_p is None:
        return None
    d_true = float(cell.puncture_deformation_m)
    f_true = float(cell.puncture_force_N)

    def planned_rate(z):
        return prof.rate_along_path(z0 - np.asarray(z, float), counts)

    est = LiveEstimator(curve, ForwardChain(chain_spec), criterion, z_top_m=z0,
                        z_bottom_m=top_est - 300e-6, c1_shape=rate_law_shape(model.rate_law),
                        contact_prior=(top_est, PRIOR_SIGMA_M), planned_rate=planned_rate)
    trace, at90 = [], None
    vz, az = -v, -a
    for i0 in range(0, k_p, block):
        sl = slice(i0, min(i0 + block, k_p))
        est.add(t[sl] + REST_S, tip[sl], vz[sl], az[sl], force[sl], motion[sl])
        e = est.estimate()
        d_now = max(-float(tip[sl.stop - 1]), 0.0)
        if d_now > 0:
            trace.append((d_now, e.puncture_deformation_m, e.puncture_deformation_ci95_m))
        if at90 is None and d_now >= 0.9 * d_true:
            at90 = e
    rec = {"seed": seed, "d_true_m": d_true, "f_true_N": f_true,
           "d_rel_plan": d_true / plan.puncture_deformation_m - 1.0,
           "f_rel_plan": f_true / plan.puncture_force_N - 1.0,
           "live_ok": bool(at90 is not None and at90.ok), "trace": trace}
    if rec["live_ok"]:
        lo, hi = at90.puncture_deformation_ci95_m
        rec.update(live_d_rel=at90.puncture_deformation_m / d_true - 1.0,
                   live_covered=bool(lo <= d_true <= hi), live_half_rel=0.5 * (hi - lo) / d_true)
    return rec


def supervised(plan, model, seed):
    """The plan run by the supervisor and the stage simulator (simulated time, 1 kHz)."""
    from cell_injection.sensing.cell_contact import SimulatedCell
    from cell_injection.supervision.simulate import simulate_injection

    p = plan.profile
    r = simulate_injection(cell=SimulatedCell(model, cell_top_z_m=0.0), seed=seed,
                           supervisor={"pierce_mode": "planned",
                                       "planned_velocity_m_s": p.cruise_velocity_m_s,
                                       "planned_acceleration_m_s2": p.acceleration_m_s2,
                                       "planned_jerk_m_s3": p.jerk_m_s3})
    d = r.true_puncture_deformation_m
    if not d == d:                       # no puncture (NaN)
        return None
    return {"seed": seed, "phase": r.final_phase.label,
            "d_rel_plan": d / plan.puncture_deformation_m - 1.0,
            "f_rel_plan": r.true_puncture_force_N / plan.puncture_force_N - 1.0}


def figure(plan, rec, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(6.4, 6.4))
    s = plan.samples
    ax0.plot(1e6 * s["position_m"], 1e3 * s["velocity_m_s"], label="planned velocity")
    ax0.axvline(1e6 * (s["position_m"][-1]), ls=":", color="C0", label="planned puncture")
    ax0.set_xlabel("travel from the standoff [um]")
    ax0.set_ylabel("velocity [mm/s]")
    ax0.legend(fontsize=8)
    from live_estimate import draw_trace

    draw_trace(ax1, rec["trace"], rec["d_true_m"], "simulated deformation at puncture")
    ax1.axhline(1e6 * plan.puncture_deformation_m, color="C1", ls="-.", label="plan's prediction")
    ax1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--block", type=int, default=BLOCK, help="samples per live update")
    args = ap.parse_args(argv)
    from cell_injection.analysis.chain import ChainSpec
    from cell_injection.analysis.curves import CurveCache
    from cell_injection.analysis.live import PunctureCriterion
    from cell_injection.analysis.specs import CellSpec
    from cell_injection.mechanics import CellModel
    from cell_injection.motion.planning import InjectionPlanner
    from cell_injection.sensing import SensorParameters
    from cell_injection.sensing.cell_contact import SimulatedCell

    t0 = time.perf_counter()
    model = CellModel.preset("zebrafish")
    criterion = PunctureCriterion.of_cell(SimulatedCell(model, cell_top_z_m=0.0))
    planner = InjectionPlanner(model, criterion)
    plan = planner.plan()
    g = model.geometry
    curve = CurveCache()(CellSpec(g.cell_radius_m, g.membrane_thickness_m, g.tip_radius_m))
    sp = SensorParameters()
    chain = ChainSpec(sp.sample_rate_Hz, sp.lowpass_cutoff_Hz, sp.lowpass_order,
                      sp.amplifier_time_constant_s)
    recs = [r for r in (simulate(plan, planner, model, criterion, curve, chain, 2000 + i,
                                 args.block)
                        for i in range(args.runs)) if r is not None]
    sup = [r for r in (supervised(plan, model, 2000 + i) for i in range(args.runs))
           if r is not None]
    d_sup = np.array([r["d_rel_plan"] for r in sup])
    f_sup = np.array([r["f_rel_plan"] for r in sup])
    d_plan = np.array([r["d_rel_plan"] for r in recs])
    f_plan = np.array([r["f_rel_plan"] for r in recs])
    live = [r for r in recs if r["live_ok"]]
    doc = {"runs": args.runs, "punctured": len(recs), "block_samples": args.block,
           "plan": plan.as_dict(),
           "simulated_vs_plan": {"median_d_rel": float(np.median(d_plan)),
                                 "max_abs_d_rel": float(np.max(np.abs(d_plan))),
                                 "median_f_rel": float(np.median(f_plan)),
                                 "max_abs_f_rel": float(np.max(np.abs(f_plan)))},
           "supervised_vs_plan": {"punctured": len(sup),
                                  "done": sum(r["phase"] == "done" for r in sup),
                                  "median_d_rel": float(np.median(d_sup)),
                                  "max_abs_d_rel": float(np.max(np.abs(d_sup))),
                                  "median_f_rel": float(np.median(f_sup)),
                                  "max_abs_f_rel": float(np.max(np.abs(f_sup)))},
           "live_at_90": {"with_estimate": len(live) / max(len(recs), 1)},
           "wall_s": None}
    if live:
        dl = np.array([r["live_d_rel"] for r in live])
        doc["live_at_90"].update(
            median_d_rel=float(np.median(dl)),
            scatter_d_rel=float(1.4826 * np.median(np.abs(dl - np.median(dl)))),
            coverage95=float(np.sum([r["live_covered"] for r in live]) / len(recs)),
            median_half_width_rel=float(np.median([r["live_half_rel"] for r in live])))
    doc["wall_s"] = time.perf_counter() - t0
    out = ROOT / "benchmarks" / "results"
    (out / "planned_injection.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    sv, lv = doc["simulated_vs_plan"], doc["live_at_90"]
    lines = [f"# Planned injection in simulated time ({len(recs)} of {args.runs} runs punctured)",
             "", f"plan: {plan.as_dict()}", "",
             f"- simulated deformation at puncture against the plan: median "
             f"{100 * sv['median_d_rel']:+.2f} %, worst {100 * sv['max_abs_d_rel']:.2f} %; "
             f"force: median {100 * sv['median_f_rel']:+.2f} %, worst "
             f"{100 * sv['max_abs_f_rel']:.2f} %",
             f"- run by the supervisor and the stage simulator (a sampled trajectory, "
             f"{doc['supervised_vs_plan']['punctured']} of {args.runs} punctured, "
             f"{doc['supervised_vs_plan']['done']} done): deformation at puncture against the "
             f"plan: median {100 * doc['supervised_vs_plan']['median_d_rel']:+.2f} %, worst "
             f"{100 * doc['supervised_vs_plan']['max_abs_d_rel']:.2f} %; force: median "
             f"{100 * doc['supervised_vs_plan']['median_f_rel']:+.2f} %, worst "
             f"{100 * doc['supervised_vs_plan']['max_abs_f_rel']:.2f} %",
             f"- live estimate (an update every {args.block} samples) at 90 % of the way: in "
             f"{100 * lv['with_estimate']:.0f} % of runs"]
    if live:
        lines[-1] += (f", median error {100 * lv['median_d_rel']:+.2f} %, robust scatter "
                      f"{100 * lv['scatter_d_rel']:.2f} %, 95 % interval covers the truth in "
                      f"{100 * lv['coverage95']:.1f} % of runs, median half-width "
                      f"{100 * lv['median_half_width_rel']:.1f} %")
    (out / "planned_injection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    shown = next((r for r in recs if r["live_ok"]), recs[0])
    figure(plan, shown, out / "planned_injection.png")
    print(f"wall {doc['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
