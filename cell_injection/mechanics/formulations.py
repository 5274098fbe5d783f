"""
Registry of the solution methods, by the formulation they solve.

- ``paper``: the paper's multipoint ODE problem (tangential departure at B), solved by
  collocation (:mod:`ode_solver`).
- ``energy``: the energy minimum of the plain membrane (:mod:`variational`).
- ``tension-field``: the energy minimum with the wrinkling relaxation, by Chebyshev collocation
  of its multipoint problem (:mod:`tension_field_collocation`, region boundaries as unknowns,
  high order; the needle contact on the edge or, for a wide tip at small deformation, on a
  disc of the face), by the element solver (:mod:`variational`) where collocation fails;
  every result says which (``diagnostics["method"]``).  ``method="elements"`` forces the
  element solver (the independent check).

Each backend offers ``solve(deformation=... | psi_b=..., fields, samples)`` and
``curve(deformations) -> list[DimensionlessSolution]``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import ParameterError
from .state import Formulation

FORMULATIONS = tuple(f.value for f in Formulation)
DEFAULT_FORMULATION = Formulation.TENSION_FIELD.value


class PaperBackend:
    def __init__(self, tip_ratio, law, **options):
        from .ode_solver import PaperSolver

        self.solver = PaperSolver(tip_ratio, law, **options)

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        return self.solver.solve(deformation, psi_b=psi_b, fields=fields, samples=samples)

    def curve(self, deformations):
        return [self.solver.solve(float(d), fields=True, samples=201) for d in deformations]


class EnergyBackend:
    def __init__(self, tip_ratio, law, *, tension_field, **options):
        from . import variational

        self.v = variational
        self.tip_ratio, self.law, self.tension_field, self.options = (
            tip_ratio,
            law,
            tension_field,
            options,
        )

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        kw = dict(self.options, tension_field=self.tension_field, fields=fields)
        if psi_b is not None:
            return self.v.solve_energy_at_psi_b(self.tip_ratio, self.law, psi_b, **kw)
        return self.v.solve_energy(self.tip_ratio, self.law, deformation, **kw)

    def curve(self, deformations):
        return self.v.energy_curve(self.tip_ratio, self.law, np.asarray(deformations, float),
                                   tension_field=self.tension_field, fields=True, **self.options)


#: knots of a master curve added above a switch of the needle contact, at these fractions of
#: its d/r0 (where no table state is near): just above it the kink at E opens over about
#: 1e-3 r0 (F is C1 there, F'' is not small), which the default table does not resolve
SWITCH_KNOTS = tuple(3e-4 * 2.0 ** k for k in range(11))


#: knots of a master curve on the far side of a core's or band's appearance: BREAK_KNOTS of
#: them at (distance to the next table state) / BREAK_KNOT_RATIO^k from the break
BREAK_KNOTS = 3
BREAK_KNOT_RATIO = 3.0

#: a master curve's table is refined (a state at the log-midpoint of an interval) where its
#: cubic and quintic interpolants differ by more than this (relative force), at most
#: REFINE_PASSES times (:func:`master_curve.refinement_points`)
REFINE_TOL = 1e-6
REFINE_PASSES = 3


class TensionFieldBackend:
    """Collocation where it converges and is admissible, the element solver elsewhere."""

    def __init__(self, tip_ratio, law, *, method="collocation", **options):
        from .tension_field_collocation import CollocationSolver

        if method not in ("collocation", "elements"):
            raise ParameterError("method", method, "", "must be 'collocation' or 'elements'")
        self.method = method
        self.elements = EnergyBackend(tip_ratio, law, tension_field=True, **options)
        self.collocation = CollocationSolver(tip_ratio, law)

    def _use_collocation(self, deformation):
        return self.method == "collocation"

    @staticmethod
    def _fallback(sol, why):
        sol.diagnostics["method"] = "elements"
        if why:
            sol.diagnostics["collocation_failure"] = why
            note = f"element solver (collocation: {why})"
            return replace(sol, message=f"{sol.message}; {note}")
        return sol

    def solve(self, deformation=None, *, psi_b=None, fields=True, samples=201):
        if psi_b is None and self._use_collocation(deformation):
            sol = self.collocation.solve(deformation, fields=fields, samples=samples)
            if sol.converged:
                return sol
            why = sol.message
        else:
            why = "" if self.method == "elements" else "psi_B prescribed"
        el = self.elements.solve(deformation, psi_b=psi_b, fields=fields, samples=samples)
        return self._fallback(el, why)

    def curve(self, deformations):
        d = [float(x) for x in np.asarray(deformations, float).ravel()]
        out = {}
        todo = sorted(x for x in set(d) if self._use_collocation(x))
        if todo:
            # monotone sweeps out of the seed (the predictor extrapolates along the path)
            x0 = min(todo, key=lambda v: abs(v - 0.3))
            todo = [x for x in todo if x >= x0] + [x for x in reversed(todo) if x < x0]
        for x in todo:
            sol = self.collocation.solve(x, fields=True)
            if sol.converged:
                out[x] = sol
        rest = sorted(set(d) - set(out))
        if rest:
            why = "" if self.method == "elements" else "no collocation state"
            for x, sol in zip(rest, self.elements.curve(rest)):
                out[x] = self._fallback(sol, why)
        return [out[x] for x in d]

    def master_states(self, deformations):
        """
        The states of a master curve: those of :meth:`curve`, and at every change of the
        solution's topology between two neighbouring states, the state at the change
        (``diagnostics["curve_break"]`` is True: the curve is split there): where the needle
        contact switches between a disc of the face and the edge
        (``diagnostics["face_contact_limit"]``, with knots just above it,
        :data:`SWITCH_KNOTS`), where a slack core appears at a pole and where a wrinkled band
        appears in a taut region (:meth:`CollocationSolver.topology_limit`).
        """
        sols = self.curve(deformations)
        ok = sorted((s for s in sols if s.converged and s.diagnostics.get("method")
                     == "collocation"), key=lambda s: s.deformation)
        sols = sols + self._switch_states(ok) + self._topology_breaks(ok)
        return sols + self._refinement(sols)

    def _refinement(self, sols):
        """
        States added where the table does not resolve the force curve to REFINE_TOL (the
        pieces between breaks interpolated on their own), each continued from its nearest
        table state and kept if it has that state's region structure (a piece is one
        structure).
        """
        from .master_curve import refinement_points

        added = []
        for _ in range(REFINE_PASSES):
            ok = sorted((s for s in sols + added if s.converged and s.diagnostics.get(
                "method") == "collocation"), key=lambda s: s.deformation)
            if len(ok) < 6:
                break
            todo = refinement_points([s.deformation for s in ok], [s.force for s in ok],
                                     [s.deformation for s in ok
                                      if s.diagnostics.get("curve_break")], REFINE_TOL)
            new = []
            for x in todo:
                # from the nearer end of its interval that is not a break (a break state
                # has the structure of the piece on its other side)
                i = int(np.searchsorted([s.deformation for s in ok], x))
                ends = [s for s in ok[max(i - 1, 0): i + 1] if not s.diagnostics.get(
                    "curve_break")]
                if not ends:
                    continue
                start = min(ends, key=lambda s: abs(s.deformation - x))
                sol = self.collocation.solve(x, initial=start)
                if (sol.converged and sol.diagnostics.get("method") == "collocation"
                        and sol.diagnostics.get("topology") == start.diagnostics["topology"]):
                    new.append(sol)
            if not new:
                break
            added += new
        return added

    def _topology_breaks(self, ok):
        from .tension_field_collocation import to_solution

        solver = self.collocation
        out = []
        for a, b in zip(ok, ok[1:]):
            ra, rb = (s.diagnostics["warm_start"]["collocation"] for s in (a, b))
            ta, tb = ra.layout.topology, rb.layout.topology
            if ta == tb or ta.face_contact != tb.face_contact:
                continue
            # from the side without the core or the band (its equations hold across)
            simple, other, toward = (ra, rb, tb) if _fewer_regions(ta, tb) else (rb, ra, ta)
            lim = solver.topology_limit(simple, toward, other.deformation)
            if lim is None or not a.deformation < lim.deformation < b.deformation:
                continue
            sol = to_solution(solver.problem(lim.layout), lim)
            sol.diagnostics["curve_break"] = True
            out.append(sol)
            # knots on the side of the new region, graded towards the break (the region
            # grows like sqrt(delta - delta*) there)
            far = other.deformation
            start = other
            for k in range(1, BREAK_KNOTS + 1):
                x = lim.deformation + (far - lim.deformation) * BREAK_KNOT_RATIO ** -k
                knot = solver.solve(x, initial=start)
                if knot.converged and knot.diagnostics.get("topology") == toward.describe():
                    out.append(knot)
                    start = knot
        return out

    def _switch_states(self, ok):
        below = [s for s in ok if s.diagnostics.get("needle_contact") == "partial"]
        above = [s for s in ok if s.diagnostics.get("needle_contact") == "edge"]
        if not below or not above:
            return []
        from .tension_field_collocation import to_solution

        solver = self.collocation
        lim = solver.face_contact_limit(below[-1].diagnostics["warm_start"]["collocation"])
        if lim is None or not below[-1].deformation < lim.deformation < above[0].deformation:
            return []
        switch = to_solution(solver.problem(lim.layout), lim)
        switch.diagnostics["face_contact_limit"] = True
        switch.diagnostics["curve_break"] = True
        extra = [switch]
        table = np.array([s.deformation for s in above])
        for f in sorted(SWITCH_KNOTS, reverse=True):
            x = lim.deformation * (1.0 + f)
            if np.min(np.abs(table - x)) < 0.3 * f * lim.deformation:
                continue
            start = min(above + extra[1:], key=lambda s: abs(s.deformation - x))
            sol = solver.solve(x, initial=start)
            if sol.converged and sol.diagnostics.get("needle_contact") == "edge":
                extra.append(sol)
        return extra


def _fewer_regions(a, b):
    """Whether topology ``a`` has fewer regions than ``b`` (a core or a band less)."""
    def count(t):
        return len(t.free) + t.substrate_core + t.needle_core
    return count(a) < count(b)


def backend(formulation: str, tip_ratio: float, law, **options):
    name = str(getattr(formulation, "value", formulation))
    if name == Formulation.PAPER.value:
        return PaperBackend(tip_ratio, law, **options)
    if name == Formulation.ENERGY.value:
        return EnergyBackend(tip_ratio, law, tension_field=False, **options)
    if name == Formulation.TENSION_FIELD.value:
        return TensionFieldBackend(tip_ratio, law, **options)
    raise ParameterError(
        "formulation", formulation, "", f"must be one of {', '.join(FORMULATIONS)}"
    )
