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
        The states of a master curve: those of :meth:`curve`, and where the needle contact
        switches between a disc of the face and the edge inside the range, the switch state
        (its ``diagnostics["face_contact_limit"]`` is True: the curve is split there) and
        knots just above it (:data:`SWITCH_KNOTS`).
        """
        sols = self.curve(deformations)
        ok = sorted((s for s in sols if s.converged and s.diagnostics.get("method")
                     == "collocation"), key=lambda s: s.deformation)
        below = [s for s in ok if s.diagnostics.get("needle_contact") == "partial"]
        above = [s for s in ok if s.diagnostics.get("needle_contact") == "edge"]
        if not below or not above:
            return sols
        from .tension_field_collocation import to_solution

        solver = self.collocation
        lim = solver.face_contact_limit(below[-1].diagnostics["warm_start"]["collocation"])
        if lim is None or not below[-1].deformation < lim.deformation < above[0].deformation:
            return sols
        switch = to_solution(solver.problem(lim.layout), lim)
        switch.diagnostics["face_contact_limit"] = True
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
        return sols + extra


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
