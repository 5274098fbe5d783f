"""
From a converged discrete state of the energy solver to a DimensionlessSolution: contact
reactions and their KKT signs, force balance, turning points, fields, wrinkles, diagnostics.
"""

from __future__ import annotations

import numpy as np

from .state import (DimensionlessSolution, MeridianFields, SolveStatus, WrinkleRegion, failure,
                    find_wrinkles, runs, wrinkle_strain)
from .variational_elements import (SLACK, STATE_NAMES, TAUT, WRINKLED_HOOP, WRINKLED_MERIDIONAL,
                                   energy_density)
from .variational_newton import newton_step, positive_definite_band


def _vertex(x, f, i):
    """Abscissa and value of the parabola through (x, f)[i-1 : i+2] at its extremum."""
    if i <= 0 or i >= len(x) - 1:
        return float(x[i]), float(f[i])
    x0, x1, x2 = x[i - 1: i + 2]
    f0, f1, f2 = f[i - 1: i + 2]
    d = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (f1 - f0) + x1 * (f0 - f2) + x0 * (f2 - f1)) / d
    b = (x2**2 * (f0 - f1) + x1**2 * (f2 - f0) + x0**2 * (f1 - f2)) / d
    if a == 0.0:
        return float(x1), float(f1)
    xv = -b / (2.0 * a)
    if not (x0 <= xv <= x2):
        return float(x1), float(f1)
    c = f0 - a * x0**2 - b * x0
    return float(xv), float(a * xv**2 + b * xv + c)


def _disc_pressure_ratio(f_eta, disc_area, ib, pressure):
    """
    Smallest substrate contact pressure of the interior disc nodes, over P (1 in the
    continuum: a flat disc transmits the pressure; it must be > 0 by KKT).
    """
    if ib <= 1 or pressure == 0.0:
        return float("nan")
    share = 0.5 * (disc_area[:-1] + disc_area[1:])
    return float(np.min(f_eta[1: ib] / share) / pressure)


def contact_reactions(mesh, asm, pressure):
    """Generalised forces the obstacles exert on the nodes: dL/dx at the constrained nodes."""
    g = asm.grad_u_nodes - pressure * asm.grad_v_nodes
    return g[:, 0], g[:, 1]


def fields_from(mesh, law, asm, psi, rho, eta, tension_field, slack_stiffness):
    """
    Element-midpoint distributions (stretches are element quantities of the discretisation;
    the node coordinates are in the diagnostics).  With the tension field the tensions and
    stresses are those of the relaxed energy (zero across a wrinkled direction).
    """
    lm, lc = asm.lm, asm.lc
    psi_mid = 0.5 * (psi[:-1] + psi[1:])
    rho_mid = 0.5 * (rho[:-1] + rho[1:])
    eta_mid = 0.5 * (eta[:-1] + eta[1:])
    if tension_field:
        d = energy_density(law, lm, lc, True, slack_stiffness)
        tm, tc = d.w1 / lc, d.w2 / lm
        sm, sc = lm * d.w1, lc * d.w2
    else:
        tm, tc = law.tensions(lm, lc)
        sm, sc = law.stresses(lm, lc)
    return MeridianFields(psi_rad=psi_mid, rho=rho_mid, eta=eta_mid, stretch_m=lm, stretch_c=lc,
                          tension_m=tm, tension_c=tc, stress_m=sm, stress_c=sc,
                          region=mesh.region.copy())


def tension_field_regions(law, fields, state):
    """
    Wrinkled (or slack) runs of elements.  ``min_stress`` is the relaxed stress the solution
    carries there (about 0: only the slack-stiffness fraction of the plain law), the wrinkling
    strain says how much compression the wrinkles take up.
    """
    out = []
    lm, lc = fields.stretch_m, fields.stretch_c
    for direction, kinds, s, strain in (
            ("hoop", (WRINKLED_HOOP, SLACK), fields.stress_c, wrinkle_strain(law, lc, lm)),
            ("meridional", (WRINKLED_MERIDIONAL, SLACK), fields.stress_m,
             wrinkle_strain(law, lm, lc))):
        for i0, i1 in runs(np.isin(state, kinds)):
            out.append(WrinkleRegion(direction, float(fields.psi_rad[i0]),
                                     float(fields.psi_rad[i1]),
                                     float(fields.rho[i0]), float(fields.rho[i1]),
                                     float(np.min(s[i0:i1 + 1])),
                                     float(np.max(strain[i0:i1 + 1]))))
    return tuple(out)


#: node-wise substrate contact: a disc node is pulled when its reaction is below
#: -REACTION_TOL times the largest disc reaction; a free node penetrates when eta < -GEOMETRY_TOL
REACTION_TOL = 1e-9
GEOMETRY_TOL = 1e-12


def node_contact_kkt(mesh, asm, pressure, eta):
    """
    The discrete contact conditions of node-wise substrate contact (nodes 0..i_b held on it):
    the substrate pushes on every disc node (reaction >= 0) and no free node lies below it.
    Returns (pulled disc nodes, penetrating free nodes, the smallest disc reaction over the
    largest, the lowest free node's eta).
    """
    _, f_eta = contact_reactions(mesh, asm, pressure)
    disc = f_eta[: mesh.i_b + 1]
    scale = max(float(np.max(np.abs(disc))), 1e-300)
    pulled = np.flatnonzero(disc < -REACTION_TOL * scale)
    free = np.arange(mesh.i_b + 1, mesh.i_e)
    penetrating = free[eta[free] < -GEOMETRY_TOL]
    return pulled, penetrating, float(np.min(disc) / scale), float(np.min(eta[free]))


def edge_load(mesh, pressure, rho):
    """
    The pressure load of the two elements next to B: the resolution of the edge's reaction
    (it mixes the pull of the first free element with the pressure on the half elements).
    """
    ib = mesh.i_b
    return pressure * np.pi * (rho[ib + 1] ** 2 - rho[ib - 1] ** 2)


def edge_pull_ratio(mesh, asm, pressure, rho):
    """The substrate's pull on the edge node B over :func:`edge_load` (0 if it pushes)."""
    _, f_eta = contact_reactions(mesh, asm, pressure)
    return max(0.0, -float(f_eta[mesh.i_b])) / max(edge_load(mesh, pressure, rho), 1e-300)


def contact_problems(mesh, asm, pressure, rho, eta, rho0, eta_n):
    """
    KKT at the contacts of a converged discrete state: obstacles push, never pull, and
    nothing penetrates them.  Returns the list of violations (empty when admissible).
    """
    ib, ie = mesh.i_b, mesh.i_e
    f_rho, f_eta = contact_reactions(mesh, asm, pressure)
    react_tol = 1e-7 * max(np.max(np.abs(f_eta)), 1e-300)
    geo_tol = 1e-9
    problems = []
    sub = f_eta[: ib + 1]
    if np.min(sub[:-1]) < -react_tol:
        k = int(np.argmin(sub[:-1]))
        problems.append(f"substrate pulls on node {k} (reaction {sub[k]:.3e})")
    # The reaction at the edge node B mixes the pull of the first free element with the
    # pressure on the adjacent half elements; where the membrane leaves tangentially its sign
    # is a first-order discretisation effect.  It is a violation only beyond the pressure load
    # of the two elements next to B (the resolution of the mesh there).
    load = edge_load(mesh, pressure, rho)
    if sub[-1] < -max(load, react_tol):
        problems.append(f"the contact edge B is pulled off the substrate (reaction {sub[-1]:.3e}, "
                        f"mesh resolution {load:.3e})")
    face = -f_eta[ie:]
    # with partial face contact E is a contact edge like B, with the same resolution limit
    first = 1 if mesh.free_edge else 0
    if np.min(face[first:]) < -react_tol:
        k = int(np.argmin(face[first:])) + first
        problems.append(f"needle face pulls on node {ie + k} (reaction {face[k]:.3e})")
    if mesh.free_edge:
        edge_load_e = pressure * np.pi * abs(rho[ie - 1] ** 2 - rho[ie + 1] ** 2)
        if face[0] < -max(edge_load_e, react_tol):
            problems.append(f"the contact edge E is pulled off the needle face (reaction "
                            f"{face[0]:.3e}, mesh resolution {edge_load_e:.3e})")
    if f_rho[ie] < -react_tol:
        problems.append(f"needle edge pulls the membrane inward (radial reaction {f_rho[ie]:.3e})")
    free = slice(ib + 1, ie)
    if np.min(eta[free], initial=np.inf) < -geo_tol:
        problems.append(f"free membrane penetrates the substrate (eta = {np.min(eta[free]):.3e})")
    inside = (rho[free] < rho0 - geo_tol) & (eta[free] > eta_n + geo_tol)
    if inside.any():
        problems.append("free membrane penetrates the needle")
    if np.max(rho[ie:]) > rho0 + geo_tol:
        problems.append("membrane under the needle face extends beyond its edge")
    if np.any(np.diff(rho[: ib + 1]) <= 0.0) or np.any(np.diff(rho[ie:]) >= 0.0):
        problems.append("a contact disc folds over itself")
    return problems


def build_solution(problem, outcome, deformation, *, formulation, fields=True):
    mesh, law = problem.mesh, problem.law
    asm, pressure = outcome.assembly, outcome.pressure
    eta_n = 2.0 - deformation
    rho, eta = mesh.positions(outcome.y, eta_n)
    psi = mesh.psi(outcome.s)
    ib, ie = mesh.i_b, mesh.i_e
    rho0 = problem.tip_ratio
    f_rho, f_eta = contact_reactions(mesh, asm, pressure)

    needle_force = float(-np.sum(f_eta[ie:]))
    substrate_force = float(np.sum(f_eta[: ib + 1]))
    force = needle_force
    scale = max(abs(needle_force), 1e-300)
    balance = abs(needle_force - substrate_force) / scale

    problems = contact_problems(mesh, asm, pressure, rho, eta, rho0, eta_n)
    node_wise = getattr(mesh, "substrate_contact", "") == "active set"
    if node_wise:
        pulled, pen, min_reaction, min_eta = node_contact_kkt(mesh, asm, pressure, eta)
        inner = pulled[pulled != ib]
        if inner.size:           # a pull on B itself is judged by contact_problems' resolution
            problems.append(f"substrate pulls on disc node {inner[-1]}")
        if pen.size:
            problems.append(f"free node {pen[0]} below the substrate")

    fl = fields_from(mesh, law, asm, psi, rho, eta, problem.tension_field, problem.slack_stiffness)
    if problem.tension_field:
        wrinkles = tension_field_regions(law, fl, asm.state)
    else:
        wrinkles = find_wrinkles(law, fl)

    i_c = int(np.argmax(rho))
    psi_c, rho_c = _vertex(psi, rho, i_c)
    seg = np.arange(ib, ie + 1)
    j = int(np.argmax(eta[seg]))
    if 0 < j < len(seg) - 1:
        psi_d, eta_d = _vertex(psi[seg], eta[seg], j)
    else:                            # no crest: the free membrane is highest at the edge E
        psi_d, eta_d = float(psi[ie]), eta_n

    # the edges: kink angles from the first free element at B and the last one at E
    ang_b = float(np.arctan2(eta[ib + 1] - eta[ib], rho[ib + 1] - rho[ib]))
    ang_b2 = float(np.arctan2(eta[ib + 2] - eta[ib + 1], rho[ib + 2] - rho[ib + 1]))
    ang_e = float(np.arctan2(eta[ie - 1] - eta[ie], rho[ie - 1] - rho[ie]))
    tm_el, tc_el = fl.tension_m, fl.tension_c
    rho_b = float(rho[ib])
    # the free membrane between the needle edge and half-way to the equator, upper half
    outside = ((mesh.region == "BE") & (fl.rho < rho0 + 0.5 * (rho_c - rho0))
               & (fl.eta > 0.5 * eta_n))
    hoop_out = float(np.min(fl.stress_c[outside])) if outside.any() else float("nan")
    disc_area = np.pi * np.diff(rho[: ib + 1] ** 2)
    diag = {
        "needle_force": needle_force,
        "substrate_reaction": substrate_force,
        "pressure_times_contact_area": float(pressure * np.pi * rho_b**2),
        "tension_m_at_b": float(tm_el[ib]),               # first free element
        "tension_c_at_b": float(tc_el[ib]),
        "tension_m_disc_edge": float(tm_el[ib - 1]),      # last substrate element
        "kink_angle_b_rad": ang_b,
        "second_element_angle_b_rad": ang_b2,
        "line_force_b": float(f_eta[ib] / (2.0 * np.pi * rho_b)),
        "reaction_b": float(f_eta[ib]),
        "kink_angle_b_predicted_rad":
            float(np.arcsin(np.clip(pressure * rho_b / tc_el[ib], -1, 1)))
        if tc_el[ib] > 0 else float("nan"),
        "kink_angle_e_rad": ang_e,
        "edge_reaction_e": (float(f_rho[ie]), float(f_eta[ie])),
        "line_force_e": float(np.hypot(f_rho[ie], f_eta[ie]) / (2.0 * np.pi * rho[ie])),
        # partial contact: the membrane touches a central disc of the needle face only
        "needle_contact": "partial" if mesh.free_edge else "edge",
        "needle_contact_radius": float(rho[ie]),
        "tension_m_at_e": float(tm_el[ie - 1]),
        "crest_height": float(eta_d - eta_n),
        "rho_c": rho_c,
        "hoop_stress_min_outside_edge": hoop_out,
        "min_substrate_reaction": float(np.min(f_eta[: ib + 1])),
        "min_needle_face_reaction": float(np.min(-f_eta[ie:])),
        "disc_pressure_ratio_min": _disc_pressure_ratio(f_eta, disc_area, ib, pressure),
        "volume_target": asm.v_target,
        "volume_target_vs_sphere": asm.v_target / (4.0 * np.pi / 3.0 * problem.volume_ratio) - 1.0,
        "newton_iterations": outcome.iterations,
        # sufficient second-order condition: banded Hessian > 0 and KKT inertia of a minimum
        "second_order_minimum": bool(positive_definite_band(mesh, asm.band)
                                     and newton_step(mesh, asm, pressure)[3]),
        "n_elements": mesh.n_elements,
        "tension_field_states": {STATE_NAMES[k]: int(np.sum(asm.state == k))
                                 for k in (TAUT, WRINKLED_HOOP, WRINKLED_MERIDIONAL, SLACK)},
        "nodes_psi": psi, "nodes_rho": rho, "nodes_eta": eta,
        "warm_start": {"y": outcome.y.copy(), "s": outcome.s.copy(), "pressure": pressure,
                       "deformation": deformation, "n_elements": mesh.n_elements,
                       "tension_field": problem.tension_field, "tip_ratio": rho0,
                       "free_edge": mesh.free_edge,
                       "law": repr(law)},
    }
    diag["substrate_contact"] = "node-wise (active set)" if node_wise else "moving edge B"
    if node_wise:
        diag["kkt"] = {"contact_nodes": ib + 1, "min_reaction_ratio": min_reaction,
                       "min_free_eta": min_eta,
                       "edge_pull_over_load": edge_pull_ratio(mesh, asm, pressure, rho)}
        diag["warm_start"]["active_b"] = ib
    common = dict(deformation=deformation, force=force, pressure=float(pressure),
                  psi_b=float(psi[ib]), psi_c=psi_c, psi_d=psi_d, psi_e=float(psi[ie]),
                  contact_radius=rho_b, energy=asm.energy, residual=outcome.residual,
                  volume_error=(asm.volume - asm.v_target) / asm.v_target,
                  force_balance_error=balance, iterations=outcome.iterations,
                  fields=fl if fields else None, wrinkles=wrinkles, diagnostics=diag)
    if problems:
        return failure(formulation, SolveStatus.CONTACT_VIOLATED, "; ".join(problems),
                       problem.tip_ratio, law, deformation=deformation,
                       iterations=outcome.iterations)
    return DimensionlessSolution(formulation=formulation, converged=True,
                                 status=SolveStatus.CONVERGED, message="converged",
                                 tip_ratio=problem.tip_ratio, law=repr(law), **common)
