"""
Work-precision of the membrane solvers: time against force error, one machine, one run.

Rows:
- baseline: the paper's Algorithm 1 (single shooting, fixed-step RK4) at several step counts,
  started from the converged state (it does not converge from anything much worse);
- paper: the collocation solver of the paper's formulation at several tolerances, as a warm
  continuation step (what a force-deformation sweep costs per state) and cold (from nothing);
- energy / tension-field: the variational (element) solver at several element counts;
- tension-field collocation: the high-order solver of the default formulation
  (:mod:`tension_field_collocation`) at several resolutions, as a warm step from a neighbour
  (0.02 r0 away, its factorised Jacobian kept) and cold (from the nearest stored state of
  another cell, :mod:`tension_field_seeds`, and from an element seed, then Newton); its errors
  against its own finest resolution and against the element solver's Richardson extrapolation;
- master curve: the cached dimensionless curve at several table sizes (build time, query time,
  error against direct solves of the same formulation).
Errors are relative force errors against a tightly converged solution of the same formulation;
for the variational solver, against the Richardson extrapolation of its two finest meshes, and
for the tension-field elements also against the collocation solver's finest resolution.
BLAS runs single-threaded (OPENBLAS_NUM_THREADS=1 unless set): on a shared 2-core machine a
threaded LU of the collocation Jacobian is 10-30 times slower than a single-threaded one.

    python benchmarks/work_precision.py [--quick] [--formulations paper,tension-field]
Writes benchmarks/results/work_precision.json and .md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell_injection.mechanics import MooneyRivlin  # noqa: E402
from cell_injection.mechanics.baseline import guess_from, solve_baseline  # noqa: E402
from cell_injection.mechanics.model import DEFAULT_TABLE  # noqa: E402
from cell_injection.mechanics.ode_solver import PaperSolver  # noqa: E402

TIP = 0.08
LAW = MooneyRivlin(0.2)
OUT = Path(__file__).resolve().parent / "results"


CPU = {}


def timed(fn, repeat=1):
    """Best wall time of ``repeat`` runs; the CPU time of that run goes to CPU[fn]."""
    best, cpu = np.inf, np.inf
    out = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if dt < best:
            best, cpu = dt, dc
    CPU["last"] = cpu
    return out, best


def paper_rows(delta, quick):
    rows = []
    ref_solver = PaperSolver(TIP, LAW, tol=1e-9, max_nodes=200000)
    ref_raw, why = ref_solver.continue_to(delta)
    if ref_raw is None:
        return rows, {"error": why}
    ref = ref_solver.to_solution(ref_raw, fields=False)
    # the reference's own error: against an even tighter solve
    tighter = PaperSolver(TIP, LAW, tol=1e-10, max_nodes=400000)
    tighter._states = [ref_raw]
    t_raw, _ = tighter._refine(ref_raw, needle_height=2.0 - delta)
    ref_err = (
        abs(tighter.to_solution(t_raw, fields=False).force / ref.force - 1)
        if t_raw
        else float("nan")
    )
    print(
        f"reference (paper, collocation tol 1e-9): F = {ref.force:.12g}, own error ~ {ref_err:.1e}"
    )
    for tol in ([1e-4, 1e-6] if quick else [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]):
        s = PaperSolver(TIP, LAW, tol=tol)
        near, _ = s.continue_to(delta - 0.02)             # a neighbour, as in a sweep

        def warm_step():
            s._states = [near]                    # every repeat starts from the neighbour only
            return s.solve(delta, fields=False)

        sol, dt = timed(warm_step, repeat=1 if quick else 3)
        if sol.converged:
            rows.append({"method": "paper collocation (warm step)", "setting": f"tol={tol:g}",
                         "time_s": dt, "cpu_s": CPU["last"],
                         "force_rel_error": abs(sol.force / ref.force - 1)})
        cold = PaperSolver(TIP, LAW, tol=tol)
        sol, dt = timed(lambda: cold.solve(delta, fields=False))
        if sol.converged:
            rows.append({"method": "paper collocation (cold)", "setting": f"tol={tol:g}",
                         "time_s": dt, "cpu_s": CPU["last"],
                         "force_rel_error": abs(sol.force / ref.force - 1)})
    g = guess_from(ref_raw)
    for n in ([1000, 2000] if quick else [500, 1000, 2000, 4000, 8000]):
        sol, dt = timed(lambda: solve_baseline(LAW, TIP, ref.psi_b, g, n_steps=n))
        rows.append({"method": "baseline Algorithm 1 (RK4)", "setting": f"steps={n}",
                     "time_s": dt, "cpu_s": CPU["last"],
                     "force_rel_error": abs(sol.force / ref.force - 1) if sol.converged else None,
                     "note": "" if sol.converged else sol.message})
    return rows, {"reference_force": ref.force, "reference_error": ref_err}


def collocation_rows(delta, quick, element_ref=None):
    """The tension-field collocation solver: warm step and cold solve at several resolutions."""
    from cell_injection.mechanics import tension_field_collocation as tc

    rows = []
    base = tc.CollocationSolver(TIP, LAW)
    ref_sol = base.solve(delta)
    if not ref_sol.converged:
        return rows, {"error": ref_sol.message}
    raw = ref_sol.diagnostics["warm_start"]["collocation"]
    fine = tc.resample(raw, 2.5)
    prob = base.problem(fine.layout)
    z, why, *_ = prob.newton(fine.z, delta)
    ref = tc.to_solution(prob, tc.RawState(fine.layout, z, delta), fields=False)
    print(f"reference (tension-field, collocation resolution 2.5, {fine.layout.size} unknowns): "
          f"F = {ref.force:.12g}, force balance {ref.force_balance_error:.1e}")
    for res in ([0.8, 1.0, 1.25] if quick else [0.6, 0.8, 1.0, 1.25, 1.5, 2.0]):
        solver = tc.CollocationSolver(TIP, LAW, resolution=res)
        near = solver.solve(delta - 0.02, fields=False)

        def warm_step():
            return solver.solve(delta, initial=near, fields=False)

        sol, dt = timed(warm_step, repeat=1 if quick else 3)
        if sol.converged:
            err = abs(sol.force / ref.force - 1)
            rows.append({"method": "tension-field collocation (warm step)",
                         "setting": f"resolution={res:g}, unknowns={sol.diagnostics['unknowns']}",
                         "time_s": dt, "cpu_s": CPU["last"], "force_rel_error": err,
                         "note": f"force balance {sol.force_balance_error:.1e}; vs elements "
                                 f"(Richardson) {abs(sol.force / element_ref - 1):.1e}"
                         if element_ref else f"force balance {sol.force_balance_error:.1e}"})

        for stored in (True, False):
            def cold():
                return tc.CollocationSolver(TIP, LAW, resolution=res,
                                            stored_seeds=stored).solve(delta, fields=False)

            sol, dt = timed(cold, repeat=1 if quick else 2)
            if sol.converged:
                rows.append({"method": "tension-field collocation (cold)" if stored else
                             "tension-field collocation (cold, element seed)",
                             "setting": f"resolution={res:g}",
                             "time_s": dt, "cpu_s": CPU["last"],
                             "force_rel_error": abs(sol.force / ref.force - 1),
                             "note": f"seed: {sol.diagnostics['seed']}, then Newton"})
    return rows, {"reference_force": ref.force, "reference": "collocation at resolution 2.5",
                  "reference_force_balance": ref.force_balance_error}


def energy_rows(delta, formulation, quick):
    try:
        from cell_injection.mechanics import variational
    except ImportError as exc:                      # pragma: no cover
        return [], {"error": str(exc)}
    tf = formulation == "tension-field"
    ns = [50, 100, 200, 400] if quick else [50, 100, 200, 400, 800, 1600]
    sols = {}
    for n in ns:
        curve = variational.energy_curve(TIP, LAW, np.linspace(0.05, delta, 8), n_elements=n,
                                         tension_field=tf)
        last = curve[-1]
        if not last.converged:
            print(f"  {formulation} n={n}: {last.message}")
            continue
        # time of one warm state: re-solve the last point from the previous one
        _, dt = timed(
            lambda: variational.solve_energy(
                TIP, LAW, delta, n_elements=n, tension_field=tf, initial=curve[-2]
            ),
            repeat=1 if quick else 3,
        )
        sols[n] = (last.force, dt, CPU["last"])
    if len(sols) < 2:
        return [], {"error": "too few converged meshes"}
    (n1, (f1, *_)), (n2, (f2, *_)) = sorted(sols.items())[-2:]
    order = 2.0
    ref = f2 + (f2 - f1) / ((n2 / n1) ** order - 1)
    rows = [{"method": f"{formulation} energy (warm)", "setting": f"elements={n}", "time_s": dt,
             "cpu_s": cpu, "force_rel_error": abs(f / ref - 1), "force": f}
            for n, (f, dt, cpu) in sorted(sols.items())]
    return rows, {
        "reference_force": ref,
        "reference": f"Richardson (order {order}) of n={n1},{n2}",
    }


def master_rows(formulation, quick):
    from cell_injection.mechanics import CellModel
    from cell_injection.mechanics.geometry import CellGeometry

    rows = []
    base = CellModel(CellGeometry(500e-6, 3e-6, TIP * 500e-6), LAW, formulation=formulation)
    # the tension-field table starts where the default table does (the element solver's reach
    # for this cell; a state below it only costs failing cold starts)
    lo = {"paper": 0.34, "tension-field": float(DEFAULT_TABLE[0])}.get(formulation, 0.005)
    # direct solves at random deformations (the reference of the cached curve)
    backend = base.backend
    rng = np.random.default_rng(0)
    probe = np.sort(rng.uniform(max(lo, 0.02), 0.6, 8 if quick else 20))
    direct = np.array([s.force for s in backend.curve(probe)])
    sizes = [13, 26] if quick else [13, 26, 52, 104]
    for n in sizes + (["default"] if formulation == "tension-field" else []):
        if n == "default":
            table = None                      # CellModel's own table (what a new cell costs)
        elif lo < 0.1:
            table = np.unique(np.concatenate([np.geomspace(lo, 0.1, max(n // 4, 2)),
                                              np.linspace(0.1, 0.8, n - n // 4)]))
        else:
            table = np.linspace(lo, 0.8, n)
        model = CellModel(base.geometry, LAW, formulation=formulation, table=table)
        curve, dt = timed(model.build_master_curve)
        build_cpu = CPU["last"]
        rel = np.abs(curve.force(probe) / direct - 1)
        err = float(np.nanmax(rel))
        high = probe >= 0.05
        err_high = float(np.nanmax(rel[high])) if high.any() else float("nan")
        q = float(probe[3])
        t_scalar = min(timeit.repeat(lambda: curve.force(q), number=2000, repeat=5)) / 2000
        xs = rng.uniform(lo, curve.delta_max, 1_000_000)
        t_vec = min(timeit.repeat(lambda: curve.force(xs), number=1, repeat=3))
        rows.append(
            {
                "method": f"master curve ({formulation})",
                "setting": f"table={curve.delta.size}" + (" (default)" if n == "default" else ""),
                "states_below_0.05": int(np.sum(curve.delta < 0.05)),
                "build_time_s": dt,
                "build_cpu_s": build_cpu,
                "force_rel_error": err,
                "estimated_error": curve.error_bound,
                "query_time_s": t_scalar,
                "force_rel_error_above_0.05": err_high,
                "vector_queries_per_s": 1e6 / t_vec,
            }
        )
    return rows


def speedups(rows, levels=(1e-4, 1e-6, 1e-8)):
    """
    Fastest time of each method at a force error <= each level, and the baseline's over
    the tension-field collocation's (warm step) at equal error.
    """
    out = {}
    for level in levels:
        best = {}
        for r in rows:
            e = r.get("force_rel_error")
            if "time_s" in r and e is not None and e <= level:
                best[r["method"]] = min(best.get(r["method"], np.inf), r["time_s"])
        entry = {"fastest_s": best}
        base = best.get("baseline Algorithm 1 (RK4)")
        coll = best.get("tension-field collocation (warm step)")
        if base and coll:
            entry["baseline_over_collocation_warm"] = base / coll
        out[f"{level:g}"] = entry
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--delta", type=float, default=0.7)
    ap.add_argument("--formulations", default="paper,energy,tension-field")
    ap.add_argument("--name", default="work_precision",
                    help="results file name in benchmarks/results (without extension)")
    args = ap.parse_args(argv)
    forms = args.formulations.split(",")
    result = {"machine": platform.platform(), "python": platform.python_version(),
              "delta": args.delta, "tip_ratio": TIP, "law": repr(LAW), "rows": [], "refs": {}}
    if "paper" in forms:
        rows, ref = paper_rows(args.delta, args.quick)
        result["rows"] += rows
        result["refs"]["paper"] = ref
    for f in ("energy", "tension-field"):
        if f in forms:
            rows, ref = energy_rows(args.delta, f, args.quick)
            result["rows"] += rows
            result["refs"][f] = ref
    if "tension-field" in forms:
        el_ref = result["refs"].get("tension-field", {}).get("reference_force")
        rows, ref = collocation_rows(args.delta, args.quick, el_ref)
        result["rows"] += rows
        result["refs"]["tension-field collocation"] = ref
        if "reference_force" in ref:
            # the element rows against the collocation reference too
            for r in result["rows"]:
                if r["method"].startswith("tension-field energy"):
                    f_el = r.get("force")
                    if f_el is not None:
                        r["note"] = f"vs collocation {abs(f_el / ref['reference_force'] - 1):.1e}"
    result["blas_threads"] = os.environ.get("OPENBLAS_NUM_THREADS")
    for f in forms:
        print(f"master curve: {f} ...", file=sys.stderr)
        try:
            result["rows"] += master_rows(f, args.quick)
        except Exception as exc:                                   # report, do not hide
            result["refs"][f"master-{f}"] = {"error": repr(exc)}
    result["summary"] = speedups(result["rows"])
    lines = ["| method | setting | time | force rel. error | notes |", "|---|---|---|---|---|"]
    for r in result["rows"]:
        if "build_time_s" in r:
            t = (f"build {r['build_time_s']:.3g} s (CPU {r['build_cpu_s']:.3g} s); "
                 f"query {r['query_time_s'] * 1e6:.2f} us")
            note = (f"{r['states_below_0.05']} states below d/r0 0.05; "
                    f"{r['vector_queries_per_s']:.3g} vectorised queries/s; est. error "
                    f"{r['estimated_error']:.1e}; error for d/r0 >= 0.05: "
                    f"{r['force_rel_error_above_0.05']:.1e}")
        else:
            t = f"{r['time_s'] * 1e3:.3g} ms"
            if "cpu_s" in r:
                t += f" (CPU {r['cpu_s'] * 1e3:.3g} ms)"
            note = r.get("note", "")
        e = r["force_rel_error"]
        lines.append(
            f"| {r['method']} | {r['setting']} | {t} | {'-' if e is None else f'{e:.1e}'} | "
            f"{note} |"
        )
    for level, entry in result["summary"].items():
        ratio = entry.get("baseline_over_collocation_warm")
        if ratio:
            lines.append(f"\nAt force error <= {level}: baseline / collocation (warm) = "
                         f"{ratio:.3g}x")
    table = "\n".join(lines)
    print(table)
    OUT.mkdir(exist_ok=True)
    (OUT / f"{args.name}.json").write_text(json.dumps(result, indent=2, default=float))
    (OUT / f"{args.name}.md").write_text(
        f"delta = d/r0 = {args.delta}, rho0/r0 = {TIP}, {LAW!r}\n\n" + table + "\n"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
