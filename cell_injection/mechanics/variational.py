"""
Energy (variational) solver of the cell model: the independent method.

The equilibrium is the minimum of the strain energy of the membrane (paper Eq. (24) or any
:class:`~cell_injection.mechanics.constitutive.MembraneLaw`) over the deformed meridian, at fixed
enclosed volume (incompressible contents; the multiplier is the pressure), with frictionless
unilateral contact on the substrate and on the needle (face and edge).  No boundary condition of
the paper's ODE formulation is imposed: the contact edges B and E are unknown material angles of
a moving mesh and the energy decides whether the membrane leaves them tangentially or with a kink.

Dimensionless (r0 = 1, C1 h = 1): energy U / (C1 h r0^2), force F / (C1 h r0), pressure
P r0 / (C1 h).  The needle face is at eta_N = 2 - delta, delta = d / r0.

What the energy decides (benchmarks/results/variational_contact_edge.md): above a deformation
delta* (about 0.31 for rho0/r0 = 0.08 and alpha = 0.2) the plain membrane leaves B tangentially
with T_m(B) > 0, and its minimum is the paper's state (the ODE solver agrees to 1e-7); as delta
falls to delta*, T_m(B) -> 0 and the departure turns into a kink, sin(phi_B) = P rho_B / T_c(B);
somewhat below delta* (about 0.285) Newton with the moving edge B stalls for the plain membrane
(its contact disc is in meridional compression up to B); below that the solver continues with
node-wise substrate contact (:mod:`variational_active_set`), which has plain minima down to
delta = 0.012.  The tension-field
option (``tension_field=True``) has states down to delta = 0.012.
The membrane always wraps the needle edge, with a crest above the face and a kink at E, and the
model reaches delta of about 1.03 (rho0/r0 = 0.08) to 1.2 (wide tips) before the crest folds
onto the needle's side.

Public entry points: :func:`solve_energy`, :func:`energy_curve`, :func:`solve_energy_at_psi_b`,
:func:`solve_free_sphere` (the inflated-sphere check) and :func:`envelope_check`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ParameterError
from ..validation import in_range, positive
from .constitutive import MembraneLaw
from .state import Formulation, SolveStatus, failure
from . import variational_active_set as active_set
from .variational_mesh import assemble, contact_mesh, free_sphere_mesh, transfer
from .variational_newton import kkt_residual, newton, newton_step
from .variational_results import build_solution, contact_problems

DEFAULT_ELEMENTS = 200
DEFAULT_TOL = 1e-11
#: fractions of the elements in the substrate disc, free membrane and needle disc
ELEMENT_SPLIT = (0.2, 0.68, 0.12)
#: where a cold start solves first (clipped to the requested range), and continuation steps
COLD_START_DEFORMATION = 0.3
COLD_START_RANGE = (0.15, 0.55)
COLD_START_FALLBACKS = (0.3, 0.4, 0.2, 0.1, 0.5, 0.7, 0.6, 0.8)
PRESTRESS = 0.05
COARSE_ELEMENTS = 40
MAX_STEP = 0.05
MIN_STEP = 2e-3


@dataclass
class _Problem:
    mesh: object
    law: MembraneLaw
    tip_ratio: float
    tension_field: bool
    slack_stiffness: float
    volume_ratio: float
    reference_volume: bool
    tol: float
    max_iter: int

    @property
    def free_edge(self):
        """Partial contact on the needle face (E a free boundary on the face)."""
        return self.mesh.free_edge

    @property
    def formulation(self):
        return (Formulation.TENSION_FIELD if self.tension_field else Formulation.ENERGY).value


# --- input checks ------------------------------------------------------------------------------
def _check_law(law):
    if not isinstance(law, MembraneLaw):
        raise ParameterError("law", law, "", "must be a constitutive.MembraneLaw instance")
    return law


def _check_elements(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ParameterError("n_elements", n, "1", "must be an integer")
    if not 20 <= int(n) <= 20000:
        raise ParameterError("n_elements", n, "1", "must lie in [20, 20000]")
    return int(n)


VOLUME_TARGETS = ("reference", "sphere")


def _problem(tip_ratio, law, n_elements, tension_field, tol, slack_stiffness, max_iter,
             volume_ratio=1.0, volume_target="reference", grading=0.8, free_edge=False):
    tip = in_range("tip_ratio", tip_ratio, 0.0, 1.0, "r0", lo_open=True, hi_open=True)
    law = _check_law(law)
    n = _check_elements(n_elements)
    tol = positive("tol", tol, "C1 h r0")
    slack = in_range("slack_stiffness", slack_stiffness, 0.0, 0.1, "1", lo_open=True)
    vr = positive("volume_ratio", volume_ratio, "1")
    if volume_target not in VOLUME_TARGETS:
        raise ParameterError("volume_target", volume_target, "",
                             f"must be one of {VOLUME_TARGETS}")
    n_ab = max(4, int(round(ELEMENT_SPLIT[0] * n)))
    n_ef = max(4, int(round(ELEMENT_SPLIT[2] * n)))
    mesh = contact_mesh(n_ab, n - n_ab - n_ef, n_ef, tip, strength=grading, free_edge=free_edge)
    return _Problem(mesh, law, tip, bool(tension_field), slack, vr, volume_target == "reference",
                    tol, int(max_iter))


def _variant(problem, n_elements=None, free_edge=None):
    """The same cell on another mesh (element count) or with the other needle contact."""
    n = problem.mesh.n_elements if n_elements is None else n_elements
    free = problem.free_edge if free_edge is None else free_edge
    if n == problem.mesh.n_elements and free == problem.free_edge:
        return problem
    return _problem(problem.tip_ratio, problem.law, n, problem.tension_field, problem.tol,
                    problem.slack_stiffness, problem.max_iter, problem.volume_ratio,
                    "reference" if problem.reference_volume else "sphere", free_edge=free)


# --- discrete states ---------------------------------------------------------------------------
@dataclass
class _State:
    y: np.ndarray
    s: np.ndarray
    pressure: float
    deformation: float


def _admissible(problem, deformation):
    """
    Trial points must have positive stretches and ordered contact edges.  Penetration is not
    a barrier during the iteration (the Newton path may cross the obstacles); the converged
    state is checked for it and reported as CONTACT_VIOLATED.
    """
    mesh = problem.mesh
    interior = np.ones(mesh.n_nodes, dtype=bool)
    interior[[0, -1]] = False
    eta_n = 2.0 - deformation

    def ok(y, s):
        psi_b, psi_e = s
        if not (0.0 < psi_b < psi_e < np.pi) or psi_e - psi_b < 1e-3:
            return False
        rho, eta = mesh.positions(y, eta_n)
        if np.any(rho[interior] <= 0.0):
            return False
        return bool(np.all(np.hypot(np.diff(rho), np.diff(eta)) > 0.0))

    return ok


def _sphere_guess(problem, deformation):
    """The sphere squeezed between the two planes, with a small flat cap at each contact."""
    mesh, rho0 = problem.mesh, problem.tip_ratio
    eta_n = 2.0 - deformation
    psi_b = min(0.9 * math.sqrt(deformation), 1.2)
    # pinned: the face disc reaches the needle edge; partial contact: a cap like the one at B
    cap = rho0 if not problem.free_edge else min(0.9 * rho0, math.sin(psi_b))
    psi_e = np.pi - math.asin(cap)
    s = np.array([psi_b, psi_e])
    psi = mesh.psi(s)
    rho = np.sin(psi)
    # free part: eta from 0 at B to eta_N at E, following the sphere's cos psi
    eta = (math.cos(psi_b) - np.cos(psi)) * eta_n / (math.cos(psi_b) - math.cos(psi_e))
    eta[: mesh.i_b + 1] = 0.0
    rho[mesh.i_e:] = cap * np.sin(psi[mesh.i_e:]) / math.sin(psi_e)
    y = mesh.pack(rho, eta)
    asm = assemble(mesh, problem.law, y, s, 0.0, eta_n, hessian=False, **_kw(problem))
    gv = asm.grad_v_y
    pressure = float(asm.grad_u_y @ gv / (gv @ gv))
    return _State(y, s, max(pressure, 0.0), deformation)


def _kw(problem):
    return dict(tension_field=problem.tension_field, slack_stiffness=problem.slack_stiffness,
                volume_ratio=problem.volume_ratio,
                reference_volume_target=problem.reference_volume)


def _solve_state(problem, guess, deformation, volume_ratio=None, max_iter=None):
    kw = _kw(problem)
    if volume_ratio is not None:
        kw["volume_ratio"] = volume_ratio
    return newton(problem.mesh, problem.law, guess.y, guess.s, guess.pressure, 2.0 - deformation,
                  admissible=_admissible(problem, deformation), tol=problem.tol,
                  max_iter=max_iter or problem.max_iter, **kw)


def _admissible_outcome(problem, out, deformation):
    """
    A converged Newton outcome that satisfies the contact conditions (KKT signs, no
    penetration): a stationary point that violates them is another branch, not the state.
    """
    if not out.converged:
        return False
    rho, eta = problem.mesh.positions(out.y, 2.0 - deformation)
    return not contact_problems(problem.mesh, out.assembly, out.pressure, rho, eta,
                                problem.tip_ratio, 2.0 - deformation)


def _extrapolate(a, b, deformation):
    """Linear predictor through two converged states (or the last one alone)."""
    if a is None or a.deformation == b.deformation:
        return replace(b, deformation=deformation)
    t = (deformation - b.deformation) / (b.deformation - a.deformation)
    return _State(b.y + t * (b.y - a.y), b.s + t * (b.s - a.s),
                  b.pressure + t * (b.pressure - a.pressure), deformation)


def _deflate(problem, deformation, out, vr):
    """Continuation in the volume ratio from a converged state at ``vr`` down to the problem's."""
    target = problem.volume_ratio
    prev, last, last_vr = None, _State(out.y, out.s, out.pressure, deformation), vr
    step = (vr - target) / 8.0
    while last_vr > target:
        v = max(target, last_vr - step)
        guess = last
        if prev is not None:
            t = (v - last_vr) / (last_vr - prev[0])
            p = prev[1]
            guess = _State(last.y + t * (last.y - p.y), last.s + t * (last.s - p.s),
                           last.pressure + t * (last.pressure - p.pressure), deformation)
        out = _solve_state(problem, guess, deformation, v, max_iter=2 * problem.max_iter)
        if out.converged:
            prev = (last_vr, last)
            last, last_vr = _State(out.y, out.s, out.pressure, deformation), v
            step = min(1.5 * step, PRESTRESS / 4.0)
        else:
            step *= 0.5
            if step < PRESTRESS / 200.0:
                return out, None
    return out, last


def _cold_start(problem, deformation):
    """
    A first state without any previous solution.

    Newton from the squeezed sphere does not reach the unprestressed membrane: the sphere is a
    singular point (all tensions vanish) and the edge B carries almost no meridional tension.
    An inflated cell (volume ratio + PRESTRESS) has tension everywhere and converges; it is
    deflated to its own volume by continuation in the volume ratio, on a coarse mesh, and the
    state is then carried to the requested mesh by interpolation (mesh sequencing).
    """
    n = problem.mesh.n_elements
    levels = [n]
    while levels[-1] > 2 * COARSE_ELEMENTS:
        levels.append(levels[-1] // 2)
    levels.reverse()
    prob = _variant(problem, levels[0])
    vr = problem.volume_ratio + PRESTRESS
    # the inflated cell is taut: solve it with the plain energy (identical there, smoother)
    plain = replace(prob, tension_field=False)
    out = _solve_state(plain, _sphere_guess(plain, deformation), deformation, vr,
                       max_iter=4 * problem.max_iter)
    if out.converged and prob.tension_field:
        out = _solve_state(prob, _State(out.y, out.s, out.pressure, deformation), deformation,
                           vr, max_iter=4 * problem.max_iter)
    if not out.converged:
        return out, None
    out, state = _deflate(prob, deformation, out, vr)
    for m in levels[1:]:
        if state is None:
            return out, None
        nxt = _variant(problem, m)
        rho, eta = prob.mesh.positions(state.y, 2.0 - deformation)
        rf, ef = transfer(prob.mesh, rho, eta, nxt.mesh)
        guess = _State(nxt.mesh.pack(rf, ef), state.s.copy(), state.pressure, deformation)
        out = _solve_state(nxt, guess, deformation, max_iter=4 * problem.max_iter)
        state = _State(out.y, out.s, out.pressure, deformation) if out.converged else None
        prob = nxt
    return out, state


def _march(problem, start, targets):
    """
    Continuation in delta from the converged ``start`` through ``targets`` (monotone, all on
    one side of the start); yields (target, outcome) until the first failure.
    """
    prev, last = None, start
    step = MAX_STEP / 2.0
    for target in targets:
        out = None
        while True:
            gap = target - last.deformation
            if abs(gap) <= 1e-14 and out is not None and out.converged:
                break
            d = target if abs(gap) <= step else last.deformation + np.sign(gap) * step
            out = _solve_state(problem, _extrapolate(prev, last, d), d)
            if out.converged and not _admissible_outcome(problem, out, d):
                rho, eta = problem.mesh.positions(out.y, 2.0 - d)
                why = contact_problems(problem.mesh, out.assembly, out.pressure, rho, eta,
                                       problem.tip_ratio, 2.0 - d)
                out.converged = False
                out.message = f"the state at delta = {d:g} violates contact: {'; '.join(why)}"
            if out.converged:
                prev, last = last, _State(out.y, out.s, out.pressure, d)
                step = min(MAX_STEP, 1.5 * step)
                if d == target:
                    break
            else:
                step *= 0.5
                if step < MIN_STEP:
                    out.stopped_at = last.deformation
                    out.last_state = last
                    out.message = (f"continuation stopped at delta = {last.deformation:g} "
                                   f"({out.message})")
                    break
        yield target, out
        if not out.converged:
            return


def _one_curve(problem, targets, starts):
    """
    Outcomes at the sorted unique ``targets`` for one problem: a cold start at the first of
    ``starts`` that gives an admissible state, then continuation up and down from it.
    Returns {target: outcome or None}.
    """
    results = {t: None for t in targets}
    out0, start, d0 = None, None, starts[0]
    for d0 in dict.fromkeys(starts):
        out0, start = _cold_start(problem, d0)
        if start is not None and _admissible_outcome(problem, out0, d0):
            break
        start = None
    if start is None:
        for t in targets:
            results[t] = out0
        return results
    up = [t for t in targets if t >= d0]
    down = [t for t in reversed(targets) if t < d0]
    for seq in (up, down):
        for t, out in _march(problem, start, seq):
            results[t] = out
    return results


def _curve(problem, targets):
    """
    Outcomes at the sorted unique ``targets``: {target: (problem, outcome or None)}.

    First with the membrane pinned at the needle edge (it wraps the edge), by continuation
    from a cold start inside the range.  Below the smallest deformation that has such a state
    (a wide tip: the membrane does not reach the edge, pinning it would need the edge to pull),
    with partial contact on the needle face: E is then a free boundary on the face, like B on
    the substrate, and its states run up to where E reaches the edge, which is where the pinned
    states begin (the same state there: rho_E = rho0 and no radial edge force).
    """
    targets = sorted(targets)
    pinned = _variant(problem, free_edge=False)
    first = float(np.clip(np.clip(COLD_START_DEFORMATION, targets[0], targets[-1]),
                          *COLD_START_RANGE))
    res = _one_curve(pinned, targets, [first] + list(COLD_START_FALLBACKS))
    out = {t: (pinned, o) for t, o in res.items()}
    reached = [t for t in targets if res[t] is not None and res[t].converged]
    need = [t for t in targets if not reached or t < min(reached)]
    if need and not problem.tension_field:
        # the plain membrane below the moving edge's reach: node-wise substrate contact
        for t, got in _active_set_curve(pinned, res, reached, need).items():
            if got[1].converged or res[t] is None:
                out[t] = got
            else:
                res[t].message = f"{res[t].message}; with node-wise substrate contact: " \
                                 f"{got[1].message}"
        need = [t for t in need if not out[t][1] or not out[t][1].converged]
    if not need:
        return out
    free = _variant(problem, free_edge=True)
    for t in need:
        # each state by its own cold start: continuation in delta stalls in this problem
        # (both contact discs are mostly slack, the relaxed energy only C1 at the switches)
        o, start = _cold_start(free, t)
        if start is not None and not _admissible_outcome(free, o, t):
            rho, eta = free.mesh.positions(o.y, 2.0 - t)
            why = contact_problems(free.mesh, o.assembly, o.pressure, rho, eta,
                                   free.tip_ratio, 2.0 - t)
            o.converged = False
            o.message = f"the state violates contact: {'; '.join(why)}"
        if o is not None and o.converged:
            out[t] = (free, o)
            continue
        # between the partial-contact states and the pinned continuation: a pinned cold start
        p, pstart = _cold_start(pinned, t)
        if pstart is not None and _admissible_outcome(pinned, p, t):
            out[t] = (pinned, p)
        elif res[t] is not None:
            why = o.message if o is not None else "continuation did not start"
            res[t].message = f"{res[t].message}; with partial contact on the needle face: {why}"
    return out


def _active_set_curve(pinned, res, reached, need):
    """
    States below the moving edge's reach by continuation with node-wise substrate contact
    (:mod:`variational_active_set`), from the lowest state the moving edge reached (or the last
    one its continuation converged before it stopped).  Returns {target: (problem, outcome)}.
    """
    if reached:
        o, d0 = res[min(reached)], min(reached)
        y, s, pressure = o.y, o.s, o.pressure
    else:
        last = next((o.last_state for o in res.values()
                     if o is not None and o.last_state is not None), None)
        if last is None:
            return {}
        y, s, pressure, d0 = last.y, last.s, last.pressure, last.deformation
    start = active_set.from_moving_mesh(pinned.mesh, y, s, pressure, d0,
                                        pinned.mesh.n_elements, pinned.tip_ratio)
    prob, first, state = active_set.solve_active_set(pinned, start, d0)
    if state is None:
        return {t: (prob, first) for t in need}
    got = {}
    for t, prob, o, _ in active_set.march(pinned, state, sorted(need, reverse=True)):
        got[t] = (prob, o)
    for t in need:
        got.setdefault(t, got[min(got)] if got else (prob, first))
    return got


def _tangent_guess(problem, start, deformation):
    """
    Euler predictor from one converged state: z + (delta - delta0) dz/d(delta), the tangent
    from the KKT matrix at the state, K dz/d(delta) = -dr/d(delta) (the needle height enters r
    linearly through the needle nodes; differenced).
    """
    kw = _kw(problem)
    mesh, law = problem.mesh, problem.law
    eta0 = 2.0 - start.deformation
    a0 = assemble(mesh, law, start.y, start.s, start.pressure, eta0, **kw)
    eps = 1e-6
    a1 = assemble(mesh, law, start.y, start.s, start.pressure, eta0 - eps, hessian=False, **kw)
    r0, r1 = kkt_residual(a0, start.pressure), kkt_residual(a1, start.pressure)
    rhs = tuple((b - a) / eps for a, b in zip(r0, r1))
    try:
        dy, ds, dp, _ = newton_step(mesh, a0, start.pressure, rhs=rhs)
    except Exception:                         # a singular matrix: fall back to the state itself
        return replace(start, deformation=deformation)
    h = deformation - start.deformation
    if not np.all(np.isfinite(dy)) or np.max(np.abs(dy), initial=0.0) > 5.0:
        # a near-singular direction (slack membrane): the tangent would throw nodes far
        # away; the state itself is the safer guess
        return replace(start, deformation=deformation)
    return _State(start.y + h * dy, start.s + h * ds, start.pressure + h * dp, deformation)


def _warm_state(problem, initial):
    """A starting state from a previous solution (its diagnostics['warm_start'])."""
    if initial is None:
        return None
    ws = initial.diagnostics.get("warm_start") if hasattr(initial, "diagnostics") else initial
    if (not ws or ws.get("n_elements") != problem.mesh.n_elements
            or bool(ws.get("free_edge", False)) != problem.free_edge):
        return None
    return _State(np.asarray(ws["y"], float).copy(), np.asarray(ws["s"], float).copy(),
                  float(ws["pressure"]), float(ws["deformation"]))


def _finish(problem, deformation, out, t0, fields):
    elapsed = time.perf_counter() - t0
    if out is None or not out.converged:
        why = out.message if out is not None else "continuation did not start"
        status = SolveStatus.MAX_ITERATIONS
        if out is not None and out.singular:
            status = SolveStatus.SINGULAR
        elif out is not None and np.isfinite(out.stopped_at):
            status = SolveStatus.OUT_OF_REACH
        return failure(problem.formulation, status,
                       f"energy solver at delta = {deformation:g}: {why}",
                       problem.tip_ratio, problem.law, deformation=deformation,
                       solve_time_s=elapsed)
    sol = build_solution(problem, out, deformation, formulation=problem.formulation, fields=fields)
    return sol.with_timing(elapsed)


def _check_deformation(deformation):
    return in_range("deformation", deformation, 0.0, 2.0, "r0", lo_open=True, hi_open=True)


# --- public API -------------------------------------------------------------------------------
SUBSTRATE_CONTACTS = ("edge", "nodes")


def _node_wise(problem, delta):
    """
    (problem, outcome) at ``delta`` with node-wise substrate contact: the moving edge's state
    at the cold-start deformation, carried onto the active-set grid and continued in delta.
    """
    pinned = _variant(problem, free_edge=False)
    d0 = COLD_START_DEFORMATION
    res = _one_curve(pinned, [d0], [d0] + list(COLD_START_FALLBACKS))
    if res[d0] is None or not res[d0].converged:
        return pinned, res[d0]
    return _active_set_curve(pinned, res, [d0], [delta])[delta]


def solve_energy(tip_ratio, law, deformation, *, n_elements=DEFAULT_ELEMENTS, tension_field=False,
                 initial=None, tol=DEFAULT_TOL, slack_stiffness=1e-6, max_iter=60, fields=True,
                 volume_target="reference", substrate_contact="edge"):
    """
    Energy minimum at the dimensionless deformation ``delta = d / r0``.

    ``initial`` is a previous :class:`DimensionlessSolution` of the same cell and mesh (a warm
    start); without it the state is reached by a prestressed cold start and continuation.
    ``volume_target`` "reference" holds the volume of the undeformed discrete sphere (no
    discretisation prestress; the default), "sphere" holds exactly 4 pi / 3.
    ``substrate_contact`` "edge": B a moving edge of the mesh, and for the plain membrane
    below that method's reach node-wise contact (:mod:`variational_active_set`); "nodes":
    node-wise contact whatever the deformation (the independent check of the moving edge).
    Returns a :class:`DimensionlessSolution` (``formulation`` "energy" or "tension-field").
    """
    t0 = time.perf_counter()
    delta = _check_deformation(deformation)
    if substrate_contact not in SUBSTRATE_CONTACTS:
        raise ParameterError("substrate_contact", substrate_contact, "",
                             f"must be one of {SUBSTRATE_CONTACTS}")
    problem = _problem(tip_ratio, law, n_elements, tension_field, tol, slack_stiffness, max_iter,
                       volume_target=volume_target)
    ws = getattr(initial, "diagnostics", {}).get("warm_start") if initial is not None else None
    if ws and ws.get("free_edge"):
        problem = _variant(problem, free_edge=True)
    if (ws and ws.get("active_b") is not None
            and bool(ws.get("tension_field")) == problem.tension_field
            and ws.get("n_elements") == problem.mesh.n_elements):
        out = None
        start = active_set.warm_state(ws, problem.tip_ratio)
        for _, prob, out, _ in active_set.march(problem, start, [delta]):
            pass
        if out is not None and out.converged:
            return _finish(prob, delta, out, t0, fields)
    if substrate_contact == "nodes":
        prob, out = _node_wise(problem, delta)
        return _finish(prob, delta, out, t0, fields)
    start = _warm_state(problem, initial)
    out = None
    if start is not None:
        out = _solve_state(problem, _tangent_guess(problem, start, delta), delta)
        if not out.converged:
            out = _solve_state(problem, replace(start, deformation=delta), delta)
        if not out.converged:
            for _, out in _march(problem, start, [delta]):
                pass
    if out is None or not out.converged:
        problem, out = _curve(problem, [delta])[delta]
    return _finish(problem, delta, out, t0, fields)


def energy_curve(tip_ratio, law, deformations, *, n_elements=DEFAULT_ELEMENTS, tension_field=False,
                 tol=DEFAULT_TOL, slack_stiffness=1e-6, max_iter=60, fields=False,
                 volume_target="reference"):
    """
    Energy minima along the deformations by continuation (one list entry per input, in the
    input order).  Each interior solution's diagnostics carry ``dU_ddelta_fd``, the derivative
    of the energy along the curve (3-point finite differences), to check F = dU/d(delta).
    """
    d = np.asarray(deformations, dtype=float).ravel()
    if d.size == 0:
        raise ParameterError("deformations", deformations, "r0", "must not be empty")
    for v in d:
        _check_deformation(v)
    problem = _problem(tip_ratio, law, n_elements, tension_field, tol, slack_stiffness, max_iter,
                       volume_target=volume_target)
    t0 = time.perf_counter()
    uniq = sorted(set(float(v) for v in d))
    outcomes = _curve(problem, uniq)
    per_state = (time.perf_counter() - t0) / len(uniq)
    sols = []
    for t in uniq:
        prob, out = outcomes[t]
        if out is None:
            sols.append(failure(problem.formulation, SolveStatus.OUT_OF_REACH,
                                f"continuation stopped before delta = {t:g}", problem.tip_ratio,
                                law, deformation=t))
        else:
            sol = _finish(prob, t, out, time.perf_counter(), fields)
            sols.append(sol.with_timing(per_state))
    _attach_envelope(sols)
    by_value = dict(zip(uniq, sols))
    return [by_value[float(v)] for v in d]


def _attach_envelope(sols):
    ok = [s for s in sols if s.converged]
    for i in range(1, len(ok) - 1):
        a, b, c = ok[i - 1], ok[i], ok[i + 1]
        h1, h2 = b.deformation - a.deformation, c.deformation - b.deformation
        du = (-h2 / (h1 * (h1 + h2)) * a.energy + (h2 - h1) / (h1 * h2) * b.energy
              + h1 / (h2 * (h1 + h2)) * c.energy)
        b.diagnostics["dU_ddelta_fd"] = float(du)
        b.diagnostics["envelope_error"] = float(abs(du - b.force) / abs(b.force))


def envelope_check(solution, law, *, step=1e-4):
    """
    F against dU*/d(delta) by central differences of two warm-started solves at delta +/- step.

    Returns (dU/ddelta, relative difference to the needle force).
    """
    if not solution.converged:
        raise ParameterError("solution", solution.status, "", "must be a converged solution")
    ws = solution.diagnostics["warm_start"]
    kw = dict(n_elements=ws["n_elements"], tension_field=ws["tension_field"], fields=False)
    up = solve_energy(solution.tip_ratio, law, solution.deformation + step, initial=solution, **kw)
    dn = solve_energy(solution.tip_ratio, law, solution.deformation - step, initial=solution, **kw)
    if not (up.converged and dn.converged):
        return float("nan"), float("nan")
    du = (up.energy - dn.energy) / (2.0 * step)
    return du, abs(du - solution.force) / abs(solution.force)


def solve_energy_at_psi_b(tip_ratio, law, psi_b, *, n_elements=DEFAULT_ELEMENTS,
                          tension_field=False, tol=DEFAULT_TOL, psi_tol=1e-9, fields=True,
                          max_deformation=1.2, slack_stiffness=1e-6, max_iter=60,
                          volume_target="reference"):
    """
    Energy minimum whose substrate contact edge is at the material angle ``psi_b`` (the
    paper's way of prescribing a state): continuation in delta on a grid to bracket it, then
    secant steps on delta, each a warm-started solve.
    """
    target = in_range("psi_b", psi_b, 0.0, np.pi / 2, "rad", lo_open=True, hi_open=True)
    top = in_range("max_deformation", max_deformation, 0.0, 2.0, "r0", lo_open=True, hi_open=True)
    t0 = time.perf_counter()
    problem = _problem(tip_ratio, law, n_elements, tension_field, tol, slack_stiffness, max_iter,
                       volume_target=volume_target)
    grid = list(np.arange(0.025, top + 1e-12, 0.025))
    outcomes = _curve(problem, grid)
    states = [(t, outcomes[t]) for t in grid
              if outcomes[t][1] is not None and outcomes[t][1].converged]
    psis = [float(p.mesh.psi(o.s)[p.mesh.i_b]) for _, (p, o) in states]
    bracket = None
    for k in range(len(states) - 1):
        if (psis[k] - target) * (psis[k + 1] - target) <= 0.0:
            bracket = k
            break
    if bracket is None:
        lo = min(psis) if psis else float("nan")
        hi = max(psis) if psis else float("nan")
        return failure(problem.formulation, SolveStatus.OUT_OF_REACH,
                       f"psi_B = {target:g} rad outside the reached range "
                       f"[{lo:.4g}, {hi:.4g}] rad "
                       f"(delta up to {top:g})", problem.tip_ratio, law, psi_b=target)
    kw = dict(n_elements=n_elements, tension_field=tension_field, tol=tol,
              slack_stiffness=slack_stiffness, max_iter=max_iter, volume_target=volume_target)
    a = _finish(*states[bracket][1][:1], states[bracket][0], states[bracket][1][1], t0, False)
    b = _finish(*states[bracket + 1][1][:1], states[bracket + 1][0], states[bracket + 1][1][1],
                t0, False)
    for _ in range(40):
        fa, fb = a.psi_b - target, b.psi_b - target
        if fb == fa:
            break
        d_new = b.deformation - fb * (b.deformation - a.deformation) / (fb - fa)
        near = a if abs(a.deformation - d_new) < abs(b.deformation - d_new) else b
        c = solve_energy(tip_ratio, law, d_new, initial=near, fields=fields, **kw)
        if not c.converged:
            return c
        if abs(c.psi_b - target) <= psi_tol:
            return c.with_timing(time.perf_counter() - t0)
        a, b = b, c
    return failure(problem.formulation, SolveStatus.MAX_ITERATIONS,
                   f"secant on delta did not reach psi_B = {target:g} rad", problem.tip_ratio, law,
                   psi_b=target)


def solve_free_sphere(law, volume_ratio, *, n_elements=DEFAULT_ELEMENTS, tol=1e-12,
                      volume_target="reference"):
    """
    The inflated sphere without any contact: the closed-form check of the energy method.

    Returns (pressure, mean meridional stretch, relative volume error, Newton outcome); the
    exact pressure is ``law.equibiaxial_pressure(volume_ratio ** (1/3))``.  When Newton does not
    converge the first three are None (the outcome says why).
    """
    law = _check_law(law)
    vr = positive("volume_ratio", volume_ratio, "1")
    n = _check_elements(n_elements)
    if volume_target not in VOLUME_TARGETS:
        raise ParameterError("volume_target", volume_target, "",
                             f"must be one of {VOLUME_TARGETS}")
    mesh = free_sphere_mesh(n)
    psi = mesh.psi(np.zeros(0))
    y = mesh.pack(np.sin(psi), 1.0 - np.cos(psi))        # start from the unstretched sphere

    def ok(yy, s):
        rho, _ = mesh.positions(yy, 0.0)
        return bool(np.all(rho[1:-1] > 0.0))

    out = newton(mesh, law, y, np.zeros(0), 0.0, 0.0, admissible=ok, tol=tol, max_iter=80,
                 volume_ratio=vr, reference_volume_target=volume_target == "reference")
    if not out.converged:
        return None, None, None, out
    asm = out.assembly
    return out.pressure, float(np.mean(asm.lm)), (asm.volume - asm.v_target) / asm.v_target, out
