"""
What the model node does with one ``predict_state`` request, without ROS.

Pure Python: :class:`PredictionService` takes a plain :class:`StateRequest` and returns a dict
whose keys are the fields of ``cell_injection_msgs/srv/PredictState`` Response, so the node only
copies messages in and out and the logic is testable without a ROS graph.

Two paths, chosen by what the request asks for (what a request does not need is not computed):

- force only (no ``want_*`` flag), by deformation: the model's cached dimensionless master curve,
  rescaled by C1(v, a) (``from_cache`` true, ``error_bound`` the curve's relative bound);
- anything else (fields, or a state by psi_B): one solve of the dimensionless problem, kept in
  an LRU keyed by the dimensionless request (mode, d / r0 or psi_B, samples).  The dimensionless
  solution depends on neither v nor a, so the same deformation at another speed is served from
  the LRU by a rescaling to the new C1 (``DimensionlessSolution.to_si``), with no new solve.

Never raises for a bad request: the answer has ``success = False`` and a message naming the
field and its unit.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..validation import in_range, non_negative

BY_DEFORMATION = 0
BY_PSI_B = 1
_MODES = {BY_DEFORMATION: "BY_DEFORMATION", BY_PSI_B: "BY_PSI_B"}

#: Response fields that are arrays, and which ``want_*`` flag fills them.
ARRAY_FIELDS = {
    "want_shape": ("psi_rad", "rho_m", "eta_m"),
    "want_stretches": ("psi_rad", "stretch_m", "stretch_c"),
    "want_tensions": ("psi_rad", "tension_m_n_per_m", "tension_c_n_per_m"),
    "want_stresses": ("psi_rad", "stress_m_pa", "stress_c_pa"),
}
ALL_ARRAYS = ("psi_rad", "rho_m", "eta_m", "stretch_m", "stretch_c", "tension_m_n_per_m",
              "tension_c_n_per_m", "stress_m_pa", "stress_c_pa")
_NAN = float("nan")


@dataclass(frozen=True)
class StateRequest:
    """The request fields of PredictState (SI units, as in the .srv)."""

    mode: int = BY_DEFORMATION
    deformation_m: float = 0.0
    psi_b_rad: float = 0.0
    velocity_m_s: float = 0.0
    acceleration_m_s2: float = 0.0
    want_shape: bool = False
    want_stretches: bool = False
    want_tensions: bool = False
    want_stresses: bool = False
    samples: int = 0

    @classmethod
    def from_msg(cls, msg) -> "StateRequest":
        return cls(**{k: getattr(msg, k) for k in cls.__dataclass_fields__})

    @property
    def wants_fields(self) -> bool:
        return self.want_shape or self.want_stretches or self.want_tensions or self.want_stresses


def empty_response() -> dict:
    out = {"success": False, "message": "", "formulation": "", "from_cache": False,
           "force_n": _NAN, "deformation_m": _NAN, "pressure_pa": _NAN, "c1_pa": _NAN,
           "contact_radius_m": _NAN, "psi_b_rad": _NAN, "psi_c_rad": _NAN, "psi_d_rad": _NAN,
           "psi_e_rad": _NAN, "max_stress_pa": _NAN, "error_bound": _NAN, "residual": _NAN,
           "solve_time_s": 0.0}
    out.update({k: [] for k in ALL_ARRAYS})
    return out


class PredictionService:
    """
    Answers state requests from one :class:`~cell_injection.mechanics.CellModel`.

    Thread-safe: solves are serialised (the solvers keep warm-start state); master-curve answers
    are plain reads of the curve and run concurrently.
    """

    #: fewest meridian samples a solve accepts (CellModel.solve has the same floor)
    MIN_SAMPLES = 16

    def __init__(self, model, *, default_samples: int = 101, max_samples: int = 10001,
                 cache_size: int = 256):
        self.model = model
        self.default_samples = int(default_samples)
        self.max_samples = int(max_samples)
        self.cache_size = int(cache_size)
        self._cache: OrderedDict = OrderedDict()
        self._lock = threading.Lock()
        self.solves = 0                  # dimensionless solves run (for tests and benchmarks)
        self.cache_hits = 0
        self.curve_answers = 0

    # --- public -----------------------------------------------------------------------------
    def predict(self, req: StateRequest) -> dict:
        out = empty_response()
        try:
            self._answer(req, out)
        except ParameterError as exc:
            out.update(empty_response())
            out["message"] = str(exc)
        except Exception as exc:                # the node keeps serving whatever happens
            out.update(empty_response())
            out["message"] = f"internal error: {type(exc).__name__}: {exc}"
        return out

    def warm_up(self):
        """Build the master curve now, not on the first request."""
        self._reach_m = float(self.model.max_deformation_m)
        self._error_bound = float(self.model.master_curve.error_bound)
        self.model.force_N(0.5 * self._reach_m, 0.0, 0.0)

    # the model of a service never changes (a parameter change builds a new service), so its
    # reach and the curve's error bound are read once
    _reach_m = None
    _error_bound = None

    @property
    def cache_entries(self) -> int:
        """Solved states kept in the LRU."""
        return len(self._cache)

    @property
    def reach_m(self) -> float:
        if self._reach_m is None:
            self._reach_m = float(self.model.max_deformation_m)
        return self._reach_m

    @property
    def error_bound(self) -> float:
        if self._error_bound is None:
            self._error_bound = float(self.model.master_curve.error_bound)
        return self._error_bound

    # --- steps ------------------------------------------------------------------------------
    def _answer(self, req: StateRequest, out: dict):
        mode = req.mode
        if mode not in _MODES:
            raise ParameterError("mode", mode, "", "unknown mode: expected BY_DEFORMATION (0) "
                                 "or BY_PSI_B (1)")
        v = non_negative("velocity_m_s", req.velocity_m_s, "m/s")
        a = non_negative("acceleration_m_s2", req.acceleration_m_s2, "m/s^2")
        samples = self._samples(req)
        if mode == BY_DEFORMATION:
            d = non_negative("deformation_m", req.deformation_m, "m")
            reach = self.reach_m
            if d > reach:
                raise ParameterError(
                    "deformation_m",
                    d,
                    "m",
                    f"beyond the model's reach (max_deformation_m = {reach:.6g} m)",
                )
            if d == 0.0 and req.wants_fields:
                raise ParameterError("deformation_m", d, "m", "must be > 0 for a state with "
                                     "fields (at 0 the needle does not press the cell)")
            key_value = self._dimensionless(d)
        else:
            key_value = in_range("psi_b_rad", req.psi_b_rad, 0.0, math.pi / 2, "rad",
                                 lo_open=True, hi_open=True)
        c1 = float(self.model.c1_Pa(v, a))

        if mode == BY_DEFORMATION and not req.wants_fields:
            self._from_master_curve(d, v, a, c1, out)
            return
        sol, cached = self._solved(mode, key_value, samples)
        if not sol.converged:
            out["message"] = (f"no equilibrium state ({sol.status.value}): {sol.message}"
                              if sol.message else f"no equilibrium state ({sol.status.value})")
            out["formulation"] = sol.formulation
            out["solve_time_s"] = float(sol.solve_time_s)
            return
        state = sol.to_si(self.model.geometry, c1)
        self._fill_state(state, req, out)
        out["from_cache"] = cached
        out["error_bound"] = 0.0
        out["success"] = True
        out["message"] = "cached solve, rescaled to C1" if cached else "solved"
        got = 0 if state.fields is None else len(state.fields.psi_rad)
        if req.wants_fields and got != samples:
            # say so rather than interpolate: the arrays are the solver's own nodes
            out["message"] += f" ({got} samples: the {state.formulation} solver's own mesh)"

    def _samples(self, req) -> int:
        n = int(req.samples)
        if n == 0:
            return self.default_samples
        if n < self.MIN_SAMPLES or n > self.max_samples:
            raise ParameterError("samples", n, "1", f"must be 0 (server default) or lie in "
                                 f"[{self.MIN_SAMPLES}, {self.max_samples}]")
        return n

    def _dimensionless(self, d_m: float) -> float:
        # the LRU key: d / r0 rounded to 12 significant digits, so that the same depth asked
        # for in a slightly different float still hits
        delta = d_m / self.model.geometry.cell_radius_m
        return float(f"{delta:.12g}")

    def _from_master_curve(self, d, v, a, c1, out):
        model = self.model
        force = float(model.force_N(d, v, a))
        pressure = float(model.pressure_Pa(d, v, a))
        max_stress = float(model.max_stress_Pa(d, v, a))
        bound = self.error_bound
        self.curve_answers += 1
        out.update(success=True, message="master curve", formulation=str(model.formulation),
                   from_cache=True, force_n=force, deformation_m=float(d), pressure_pa=pressure,
                   c1_pa=c1, max_stress_pa=max_stress, error_bound=bound)

    def _solved(self, mode, key_value, samples):
        key = (mode, key_value, samples)
        with self._lock:
            sol = self._cache.get(key)
            if sol is not None:
                self._cache.move_to_end(key)
                self.cache_hits += 1
                return sol, True
            # the dimensionless solve (no C1 in it): CellModel.solve would convert to SI at one
            # speed, and the cache has to serve every speed
            backend = self.model.backend
            if mode == BY_DEFORMATION:
                sol = backend.solve(key_value, fields=True, samples=samples)
            else:
                sol = backend.solve(psi_b=key_value, fields=True, samples=samples)
            self.solves += 1
            if sol.converged:            # failures are cheap to recompute and may depend on order
                self._cache[key] = sol
                while len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
            return sol, False

    @staticmethod
    def _fill_state(state, req, out):
        out.update(formulation=state.formulation, force_n=state.force_N,
                   deformation_m=state.deformation_m, pressure_pa=state.pressure_Pa,
                   c1_pa=state.c1_Pa, contact_radius_m=state.contact_radius_m,
                   psi_b_rad=state.psi_b_rad, psi_c_rad=state.psi_c_rad,
                   psi_d_rad=state.psi_d_rad, psi_e_rad=state.psi_e_rad,
                   residual=state.residual, solve_time_s=state.solve_time_s)
        f = state.fields
        if f is None:
            return
        out["max_stress_pa"] = float(max(np.max(f.stress_m), np.max(f.stress_c)))
        source = {"psi_rad": f.psi_rad, "rho_m": f.rho, "eta_m": f.eta, "stretch_m": f.stretch_m,
                  "stretch_c": f.stretch_c, "tension_m_n_per_m": f.tension_m,
                  "tension_c_n_per_m": f.tension_c, "stress_m_pa": f.stress_m,
                  "stress_c_pa": f.stress_c}
        for flag, names in ARRAY_FIELDS.items():
            if getattr(req, flag):
                for name in names:
                    out[name] = np.asarray(source[name], dtype=float)
