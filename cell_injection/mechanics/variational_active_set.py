"""
Node-wise substrate contact (an active set) for the energy solver.

The moving-edge mesh of :mod:`variational_mesh` makes the substrate contact edge B an unknown
material angle; for the plain membrane below d/r0 of about 0.285 (rho0/r0 = 0.08) Newton
with that edge stalls: the contact disc is in meridional compression up to B and the edge
position is poorly determined by the equations.  Here the lower part of the meridian is a
fixed material grid instead, every node of it may touch the substrate (eta >= 0), and the
contact disc is the set of nodes held at eta = 0 (the active set, a disc A..B by
construction).  Each active set is solved by the same Newton method on the KKT system
(:func:`variational_newton.newton`); then the discrete KKT conditions decide the next set:
a free node below the substrate joins the disc, a disc node that the substrate would have to
pull (negative reaction) leaves it.  The state is the one whose set satisfies both, checked
node by node (``diagnostics["kkt"]``).  The needle contact is unchanged (E pinned at the needle
edge, psi_E an unknown of the moving mesh).

Grid: nodes below the material angle :data:`SPLIT_PSI` (where B lies for d/r0 up to about 1)
are fixed and uniform in psi; above it the free membrane up to E and the needle disc move with
psi_E as in the moving-edge mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .variational_mesh import (REGION_FREE, REGION_NEEDLE, REGION_SUBSTRATE, Mesh,
                               graded_fractions, unconstrained)
from .variational_newton import newton
from .variational_results import contact_problems, edge_pull_ratio, node_contact_kkt

#: material angle below which the grid is fixed (candidates for the substrate contact)
SPLIT_PSI = 1.0
#: fractions of the elements below SPLIT_PSI, between it and E, and under the needle
ELEMENT_SPLIT = (0.45, 0.43, 0.12)
#: Newton iterations per active set (the energy search near T_m(B) = 0 is slow)
NEWTON_ITERATIONS = 200
#: at most this many changes of the active set per state
MAX_SET_CHANGES = 400
#: continuation in delta: first, largest and smallest step
FIRST_STEP, MAX_STEP, MIN_STEP = 5e-3, 2e-2, 1e-4


def active_set_mesh(n_elements, tip_ratio, i_b, strength=0.8):
    """
    The contact mesh with a fixed lower grid; nodes 0..``i_b`` lie on the substrate.

    s = (psi_E,).  Nodes 0..n_low are at psi = SPLIT_PSI k / n_low, the free membrane above
    them up to E is graded towards E, and the needle disc is that of the moving-edge mesh.
    """
    n_low = int(round(ELEMENT_SPLIT[0] * n_elements))
    n_ef = max(4, int(round(ELEMENT_SPLIT[2] * n_elements)))
    n_up = n_elements - n_low - n_ef
    if not 1 <= i_b < n_low:
        raise ValueError(f"contact edge node {i_b} outside the fixed grid (0, {n_low})")
    f_up = graded_fractions(n_up, "right", strength)
    f_ef = graded_fractions(n_ef, "left", strength)
    nn = n_elements + 1
    i_e = n_low + n_up
    psi0 = np.zeros(nn)
    coef = np.zeros((nn, 1))
    psi0[: n_low + 1] = np.linspace(0.0, SPLIT_PSI, n_low + 1)
    psi0[n_low: i_e + 1] = SPLIT_PSI * (1.0 - f_up)
    coef[n_low: i_e + 1, 0] = f_up
    psi0[i_e:] = np.pi * f_ef
    coef[i_e:, 0] = 1.0 - f_ef
    rho_fixed, eta_fixed, needle = unconstrained(nn)
    rho_fixed[[0, -1]] = 0.0
    rho_fixed[i_e] = tip_ratio
    eta_fixed[: i_b + 1] = 0.0
    needle[i_e:] = True
    ne = nn - 1
    region = np.array([REGION_SUBSTRATE] * i_b + [REGION_FREE] * (i_e - i_b)
                      + [REGION_NEEDLE] * (ne - i_e))
    node_region = np.array([REGION_SUBSTRATE] * (i_b + 1) + [REGION_FREE] * (i_e - i_b - 1)
                           + [REGION_NEEDLE] * (nn - i_e))
    mesh = Mesh(psi0, coef, rho_fixed, eta_fixed, needle, region, node_region)
    mesh.i_b, mesh.i_e, mesh.n_low = i_b, i_e, n_low
    mesh.free_edge = False
    mesh.substrate_contact = "active set"
    return mesh


@dataclass
class ActiveState:
    """A converged state of the active-set problem (node positions on its grid)."""

    rho: np.ndarray
    eta: np.ndarray
    s: np.ndarray
    pressure: float
    deformation: float
    i_b: int


def from_moving_mesh(mesh, y, s, pressure, deformation, n_elements, tip_ratio):
    """A state of the moving-edge mesh interpolated onto the active-set grid (same psi_E)."""
    eta_n = 2.0 - deformation
    rho_m, eta_m = mesh.positions(y, eta_n)
    psi_m = mesh.psi(s)
    psi_e = float(s[1])
    n_low = int(round(ELEMENT_SPLIT[0] * n_elements))
    grid = active_set_mesh(n_elements, tip_ratio, 1)
    psi = grid.psi([psi_e])
    rho = np.interp(psi, psi_m, rho_m)
    eta = np.interp(psi, psi_m, eta_m)
    i_b = int(np.clip(np.searchsorted(psi, psi_m[mesh.i_b], side="right") - 1, 1, n_low - 1))
    eta[: i_b + 1] = 0.0
    return ActiveState(rho, eta, np.array([psi_e]), float(pressure), float(deformation), i_b)


def warm_state(ws, tip_ratio):
    """The ActiveState of a solution's ``diagnostics["warm_start"]`` (an active-set state)."""
    n, i_b = int(ws["n_elements"]), int(ws["active_b"])
    d = float(ws["deformation"])
    mesh = active_set_mesh(n, tip_ratio, i_b)
    rho, eta = mesh.positions(np.asarray(ws["y"], float), 2.0 - d)
    return ActiveState(rho, eta, np.asarray(ws["s"], float).copy(), float(ws["pressure"]), d,
                       i_b)


def _admissible(mesh, eta_n):
    interior = np.ones(mesh.n_nodes, dtype=bool)
    interior[[0, -1]] = False

    def ok(y, s):
        if not SPLIT_PSI + 1e-3 < s[0] < np.pi:
            return False
        rho, eta = mesh.positions(y, eta_n)
        if np.any(rho[interior] <= 0.0):
            return False
        # the contact discs do not fold over themselves (the energy search may try)
        if np.any(np.diff(rho[: mesh.i_b + 1]) <= 0.0) or np.any(np.diff(rho[mesh.i_e:]) >= 0.0):
            return False
        return bool(np.all(np.hypot(np.diff(rho), np.diff(eta)) > 0.0))

    return ok


def solve_active_set(problem, state, deformation):
    """
    The state at ``deformation`` from ``state`` (an :class:`ActiveState` used as the guess and
    the first active set).  Returns (problem on the final mesh, Newton outcome, ActiveState or
    None); the outcome's message says why when the set did not settle.
    """
    n = problem.mesh.n_elements
    eta_n = 2.0 - deformation
    rho, eta, s = state.rho.copy(), state.eta.copy(), state.s.copy()
    p, i_b = state.pressure, state.i_b
    seen = {}
    out = None
    for _ in range(MAX_SET_CHANGES):
        mesh = active_set_mesh(n, problem.tip_ratio, i_b)
        prob = replace(problem, mesh=mesh)
        eta_guess = eta.copy()
        eta_guess[: i_b + 1] = 0.0
        out = newton(mesh, problem.law, mesh.pack(rho, eta_guess), s, p, eta_n,
                     admissible=_admissible(mesh, eta_n), tol=problem.tol,
                     max_iter=max(problem.max_iter, NEWTON_ITERATIONS),
                     tension_field=problem.tension_field,
                     slack_stiffness=problem.slack_stiffness, volume_ratio=problem.volume_ratio,
                     reference_volume_target=problem.reference_volume, merit="lagrangian")
        if not out.converged:
            # a released edge node with no meridional tension next to it can leave Newton
            # without a nearby stationary point: keep the held set if its pull is within the
            # edge's resolution (see below)
            best = min(seen.values(), key=lambda v: v[3], default=None)
            if best is not None and best[3] < 1.0:
                return best[0], best[1], best[2]
            out.message = f"active set with B at node {i_b}: {out.message}"
            return prob, out, None
        rho, eta = mesh.positions(out.y, eta_n)
        s, p = out.s.copy(), float(out.pressure)
        needle = [w for w in contact_problems(mesh, out.assembly, p, rho, eta,
                                              problem.tip_ratio, eta_n)
                  if "needle" in w or "folds" in w]
        if needle:
            out.converged = False
            out.message = f"active set with B at node {i_b}: {'; '.join(needle)}"
            return prob, out, None
        pulled, pen, _, _ = node_contact_kkt(mesh, out.assembly, p, eta)
        state = ActiveState(rho.copy(), eta.copy(), s.copy(), p, deformation, i_b)
        seen[i_b] = (prob, out, state, edge_pull_ratio(mesh, out.assembly, p, rho)
                     if pulled.size and list(pulled) == [i_b] and not pen.size else np.inf)
        new = i_b
        if pen.size:
            if pen[0] != i_b + 1:
                out.converged = False
                out.message = (f"free node {pen[0]} below the substrate away from the contact "
                               f"disc (B at node {i_b})")
                return prob, out, None
            run = np.flatnonzero(np.diff(pen) != 1)
            new = int(pen[run[0]] if run.size else pen[-1])
        elif pulled.size:
            if pulled[-1] != i_b:
                out.converged = False
                out.message = (f"the substrate pulls on disc node {pulled[-1]} inside the "
                               f"contact disc (B at node {i_b}): the contact is not a disc")
                return prob, out, None
            run = np.flatnonzero(np.diff(pulled) != 1)
            new = int(pulled[run[-1] + 1] if run.size else pulled[0]) - 1
        if new == i_b:
            return prob, out, state
        if new in seen:
            # the sets cycle where T_m(B) ~ 0: a node at B neither wants the substrate nor
            # stays above it.  Take the visited set whose only violation is a pull on the edge
            # node within the pressure load of the elements next to it (the mesh's resolution
            # of the edge, the tolerance the moving edge B has too)
            best = min(seen.values(), key=lambda v: v[3])
            if best[3] < 1.0:
                return best[0], best[1], best[2]
            out.converged = False
            out.message = (f"the active set does not settle: B at node {i_b} -> {new} "
                           f"(visited {sorted(seen)})")
            return prob, out, None
        if not 1 <= new < mesh.n_low:
            out.converged = False
            out.message = f"the contact edge leaves the fixed grid (node {new})"
            return prob, out, None
        i_b = new
    out.converged = False
    out.message = f"the active set did not settle in {MAX_SET_CHANGES} changes"
    return prob, out, None


def _predict(prev, last, deformation):
    """
    Linear predictor in delta through two states on the same grid (or the last one alone,
    when the new step is more than twice the last).
    """
    if prev is None or prev.deformation == last.deformation:
        return replace(last, deformation=deformation)
    t = (deformation - last.deformation) / (last.deformation - prev.deformation)
    if abs(t) > 2.0:
        # the last step was short (it landed on a target): a line through two close states
        # extrapolated far is no guess
        return replace(last, deformation=deformation)
    return ActiveState(last.rho + t * (last.rho - prev.rho), last.eta + t * (last.eta - prev.eta),
                       last.s + t * (last.s - prev.s),
                       last.pressure + t * (last.pressure - prev.pressure), deformation,
                       last.i_b)


def march(problem, start, targets):
    """
    Continuation in delta from the converged ``start`` (an ActiveState) through ``targets``
    (monotone, all on one side of it).  Yields (target, problem, outcome, ActiveState or None)
    until the first failure.
    """
    prev, last = None, start
    step = FIRST_STEP
    for target in targets:
        while True:
            gap = target - last.deformation
            d = target if abs(gap) <= step else last.deformation + math.copysign(step, gap)
            prob, out, state = solve_active_set(problem, _predict(prev, last, d), d)
            if state is not None:
                prev, last = last, state
                step = min(MAX_STEP, 1.5 * step)
                if d == target:
                    break
                continue
            step *= 0.5
            if step < MIN_STEP:
                out.stopped_at = last.deformation
                out.message = (f"active-set continuation stopped at delta = "
                               f"{last.deformation:g} ({out.message})")
                break
        yield target, prob, out, state
        if state is None:
            return
