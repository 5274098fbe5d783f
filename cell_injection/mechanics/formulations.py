"""
Registry of the solution methods, by the formulation they solve.

- ``paper``: the paper's multipoint ODE problem (tangential departure at B), solved by
  collocation (:mod:`ode_solver`).
- ``energy``: the energy minimum of the plain membrane (:mod:`variational`).
- ``tension-field``: the energy minimum with the wrinkling relaxation, by Chebyshev collocation
  of its multipoint problem (:mod:`tension_field_collocation`, region boundaries as unknowns,
  high order) where it reaches, by the element solver (:mod:`variational`) elsewhere; every
  result says which (``diagnostics["method"]``).  ``method="elements"`` forces the element
  solver (the independent check).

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


#: below this d/r0 the tension-field default uses the element solver: the collocation solver
#: reaches 0.012 but costs seconds a state there (the boundary layer at B thins as T_m(B) -> 0)
COLLOCATION_MIN_DEFORMATION = 0.05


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
        return self.method == "collocation" and deformation >= COLLOCATION_MIN_DEFORMATION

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
            why = ("" if self.method == "elements" else
                   "psi_B prescribed" if psi_b is not None else
                   f"d/r0 below {COLLOCATION_MIN_DEFORMATION:g}")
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
            why = ("" if self.method == "elements" else
                   f"d/r0 below {COLLOCATION_MIN_DEFORMATION:g} or no collocation state")
            for x, sol in zip(rest, self.elements.curve(rest)):
                out[x] = self._fallback(sol, why)
        return [out[x] for x in d]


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
