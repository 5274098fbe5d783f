"""
CellModel: one cell, needle and rate law, with the fast paths the rest of the package uses.

Forces, pressures and peak stresses at any (d, v, a) come from the dimensionless master curve
(built once per geometry, constitutive law and formulation, then cached in memory and on disk);
a full state (shape, stretches, tensions, stresses) is a direct solve, done only when asked for.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ..validation import finite, non_negative
from .constitutive import MembraneLaw, MooneyRivlin
from .formulations import DEFAULT_FORMULATION, FORMULATIONS, backend
from .geometry import SIMULATION_CELL, ZEBRAFISH_CELL, CellGeometry
from .rate_law import RATE_LAW_PRESETS, ConstantRateLaw, RateLaw

# master_curve (scipy.interpolate, about 0.5 s to import) is imported where a curve is built or
# loaded: a single solve, and every command that only solves, goes without it
if TYPE_CHECKING:
    from .master_curve import MasterCurve

_CURVES: dict = {}
_ORIGINS: dict = {}                 # curve key -> "built" | "loaded from the disk cache" | ...
_LOCK = threading.Lock()

#: deformations tabulated by default (d / r0): dense where the curve bends most.
DEFAULT_TABLE = np.unique(
    np.concatenate([np.geomspace(0.012, 0.1, 14), np.linspace(0.1, 0.8, 36)])
)


def cache_dir() -> Path | None:
    """Where master curves are kept between runs ($CELL_INJECTION_CACHE, '' disables)."""
    env = os.environ.get("CELL_INJECTION_CACHE")
    if env == "":
        return None
    return Path(env) if env else Path.home() / ".cache" / "cell_injection"


class CellModel:
    """The rate-dependent membrane model of one cell (Kang et al., Eq. (27) for C1)."""

    def __init__(self, geometry: CellGeometry = SIMULATION_CELL, law: MembraneLaw | None = None,
                 rate_law: RateLaw | ConstantRateLaw = RATE_LAW_PRESETS["simulation"],
                 formulation: str = DEFAULT_FORMULATION, *, table=None, solver_options=None):
        if not isinstance(geometry, CellGeometry):
            raise ParameterError("geometry", geometry, "", "must be a CellGeometry")
        law = MooneyRivlin(0.2) if law is None else law
        if not isinstance(law, MembraneLaw):
            raise ParameterError("law", law, "", "must be a MembraneLaw")
        if not isinstance(rate_law, (RateLaw, ConstantRateLaw)):
            raise ParameterError("rate_law", rate_law, "", "must be a RateLaw or ConstantRateLaw")
        formulation = str(getattr(formulation, "value", formulation))
        if formulation not in FORMULATIONS:
            raise ParameterError(
                "formulation", formulation, "", f"must be one of {', '.join(FORMULATIONS)}"
            )
        self.geometry, self.law, self.rate_law, self.formulation = (
            geometry,
            law,
            rate_law,
            formulation,
        )
        self.table = DEFAULT_TABLE if table is None else np.asarray(table, float)
        self.solver_options = dict(solver_options or {})
        self._backend = None
        self._curve = None              # the master curve, once fetched (queries are hot paths)
        self._key_cached = None

    @classmethod
    def preset(cls, name: str, formulation: str = DEFAULT_FORMULATION, **kw) -> "CellModel":
        """'simulation' (paper Section 4) or 'zebrafish' (Section 5.2)."""
        cells = {"simulation": SIMULATION_CELL, "zebrafish": ZEBRAFISH_CELL}
        if name not in cells:
            raise ParameterError("preset", name, "", f"must be one of {', '.join(cells)}")
        return cls(cells[name], MooneyRivlin(0.2), RATE_LAW_PRESETS[name], formulation, **kw)

    # --- rate law ------------------------------------------------------------------------
    def c1_Pa(self, velocity_m_s: float = 0.0, acceleration_m_s2: float = 0.0) -> float:
        v = non_negative("velocity_m_s", velocity_m_s, "m/s")
        a = non_negative("acceleration_m_s2", acceleration_m_s2, "m/s^2")
        return self.rate_law.c1_Pa(v * 1e3, a * 1e3)

    # --- master curve --------------------------------------------------------------------
    def _key(self) -> str:
        spec = {"tip_ratio": self.geometry.tip_ratio, "law": repr(self.law),
                "formulation": self.formulation, "table": [float(x) for x in self.table],
                "options": sorted((k, repr(v)) for k, v in self.solver_options.items()),
                "version": 5}   # 5: refined table; 4: split at every topology change
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]

    @property
    def backend(self):
        if self._backend is None:
            self._backend = backend(self.formulation, self.geometry.tip_ratio, self.law,
                                    **self.solver_options)
        return self._backend

    @property
    def master_curve(self) -> MasterCurve:
        if self._curve is not None:
            return self._curve
        key = self.master_curve_key
        curve = _CURVES.get(key)
        if curve is None:
            with _LOCK:
                curve = _CURVES.get(key) or self._load_or_build(key)
                _CURVES[key] = curve
        self._curve = curve
        return curve

    @property
    def master_curve_state(self) -> str:
        """
        Where this model's master curve is: 'not built yet', 'built' (solved in this
        process), 'loaded from the disk cache', or what :meth:`use_master_curve` was told (for
        the nodes' diagnostics).
        """
        if self._curve is None:
            return "not built yet"
        return _ORIGINS.get(self._key_cached, "built")

    @property
    def master_curve_key(self) -> str:
        """
        What identifies this model's master curve (its disk-cache name): the dimensionless
        problem (tip ratio, law, formulation, table, solver options).
        """
        if self._key_cached is None:
            self._key_cached = self._key()
        return self._key_cached

    @property
    def master_curve_in_memory(self) -> bool:
        """True when :attr:`master_curve` needs neither a solve nor the disk."""
        return self._curve is not None or self.master_curve_key in _CURVES

    def use_master_curve(self, curve: MasterCurve, key: str, origin: str) -> None:
        """
        Serve ``curve``, fetched elsewhere (another process: :func:`fetch_master_curve`) for
        the model whose :attr:`master_curve_key` is ``key``; ``origin`` is what
        :attr:`master_curve_state` then says. A curve already in memory for the key is kept.
        """
        from .master_curve import MasterCurve

        if key != self.master_curve_key:
            raise ParameterError("master_curve", key, "",
                                 f"belongs to another model (this model's key is "
                                 f"{self.master_curve_key})")
        if not isinstance(curve, MasterCurve):
            raise ParameterError("master_curve", type(curve).__name__, "",
                                 "must be a MasterCurve")
        with _LOCK:
            if key not in _CURVES:
                _CURVES[key] = curve
                _ORIGINS[key] = origin
            self._curve = _CURVES[key]

    def build_master_curve(self) -> MasterCurve:
        """Solve the table of deformations now (no cache), by continuation."""
        from .master_curve import MasterCurve

        t0 = time.perf_counter()
        states = getattr(self.backend, "master_states", self.backend.curve)
        sols = states(self.table)
        return MasterCurve.from_solutions(sols, build_time_s=time.perf_counter() - t0)

    def _load_or_build(self, key) -> MasterCurve:
        from .master_curve import MasterCurve

        folder = cache_dir()
        path = folder / f"master-{key}.npz" if folder else None
        if path is not None and path.is_file():
            try:
                z = np.load(path, allow_pickle=False)
                meta = json.loads(str(z["meta"]))
                curve = MasterCurve(z["delta"], z["force"], z["pressure"], z["max_stress"],
                                    psi_b=z["psi_b"], breaks=z["breaks"], **meta)
                _ORIGINS[key] = "loaded from the disk cache"
                return curve
            except (OSError, ValueError, KeyError):
                pass                        # a damaged cache file is rebuilt
        curve = self.build_master_curve()
        _ORIGINS[key] = "built"
        if path is not None:
            try:
                folder.mkdir(parents=True, exist_ok=True)
                meta = {"formulation": curve.formulation, "tip_ratio": curve.tip_ratio,
                        "law": curve.law, "build_time_s": curve.build_time_s}
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, delta=curve.delta, force=curve.force_table,
                         pressure=curve.pressure_table, max_stress=curve.max_stress_table,
                         psi_b=curve.psi_b_table, breaks=np.array(curve.breaks, float),
                         meta=json.dumps(meta))
                os.replace(tmp, path)
            except OSError:
                pass                        # a read-only home only costs a rebuild next time
        return curve

    @property
    def max_deformation_m(self) -> float:
        return self.master_curve.delta_max * self.geometry.cell_radius_m

    # --- fast queries (master curve) ----------------------------------------------------
    def _delta(self, deformation_m):
        if np.ndim(deformation_m) == 0:
            return finite("deformation_m", deformation_m, "m") / self.geometry.cell_radius_m
        arr = np.asarray(deformation_m, float)
        if not np.all(np.isfinite(arr)):
            raise ParameterError("deformation_m", "array with NaN/inf", "m", "must be finite")
        return arr / self.geometry.cell_radius_m

    def _scaled(self, fn, scale, deformation_m, velocity_m_s, acceleration_m_s2):
        c1 = self.c1_Pa(velocity_m_s, acceleration_m_s2)
        try:
            return fn(self._delta(deformation_m)) * scale(c1)
        except ParameterError as exc:
            if exc.name != "deformation":
                raise
            r0 = self.geometry.cell_radius_m
            value = exc.value * r0 if isinstance(exc.value, float) else exc.value
            raise ParameterError(
                "deformation_m",
                value,
                "m",
                f"outside the model's reach: formulation {self.formulation!r} has "
                f"equilibria for d in [{self.master_curve.delta_min * r0:.6g}, "
                f"{self.max_deformation_m:.6g}] m",
            ) from None

    def force_N(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        """Injection force (0 for d <= 0); vectorised over deformation_m."""
        return self._scaled(self.master_curve.force, self.geometry.force_scale_N, deformation_m,
                            velocity_m_s, acceleration_m_s2)

    def pressure_Pa(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        return self._scaled(self.master_curve.pressure, self.geometry.pressure_scale_Pa,
                            deformation_m, velocity_m_s, acceleration_m_s2)

    def max_stress_Pa(self, deformation_m, velocity_m_s=0.0, acceleration_m_s2=0.0):
        """Largest principal membrane stress (the puncture criterion)."""
        return self._scaled(self.master_curve.max_stress, lambda c1: c1, deformation_m,
                            velocity_m_s, acceleration_m_s2)

    # --- full solve -----------------------------------------------------------------------
    def solve(self, *, deformation_m=None, psi_b_rad=None, velocity_m_s=0.0,
              acceleration_m_s2=0.0, fields=True, samples=201):
        """
        One equilibrium state in SI units (an EquilibriumState; failures have converged=False).
        """
        c1 = self.c1_Pa(velocity_m_s, acceleration_m_s2)
        if (deformation_m is None) == (psi_b_rad is None):
            raise ParameterError("deformation_m", deformation_m, "m",
                                 "give exactly one of deformation_m or psi_b_rad")
        if int(samples) < 16:
            raise ParameterError("samples", samples, "1", "must be >= 16")
        if deformation_m is not None:
            d = finite("deformation_m", deformation_m, "m")
            if d <= 0:
                raise ParameterError(
                    "deformation_m", d, "m", "must be > 0 (the needle must press the cell)"
                )
            if d >= 2 * self.geometry.cell_radius_m:
                raise ParameterError(
                    "deformation_m",
                    d,
                    "m",
                    f"must be below the cell diameter {2 * self.geometry.cell_radius_m:g} m",
                )
            sol = self.backend.solve(
                d / self.geometry.cell_radius_m, fields=fields, samples=int(samples)
            )
        else:
            pb = finite("psi_b_rad", psi_b_rad, "rad")
            if not 0 < pb < np.pi / 2:
                raise ParameterError("psi_b_rad", pb, "rad", "must lie in (0, pi/2)")
            sol = self.backend.solve(psi_b=pb, fields=fields, samples=int(samples))
        return sol.to_si(self.geometry, c1)

    def describe(self) -> dict:
        """Every parameter of the model, JSON-ready (recorded as MCAP metadata)."""
        out = {"formulation": self.formulation, "law": repr(self.law)}
        out.update(self.geometry.as_dict())
        out.update(self.rate_law.as_dict())
        if isinstance(self.law, MooneyRivlin):
            out["alpha"] = self.law.alpha
        return out


def fetch_master_curve(model: CellModel) -> tuple[str, MasterCurve, str]:
    """
    ``(key, curve, origin)`` of ``model``'s master curve (from the disk cache, or built now and
    written to it): what a build process sends back to be served by
    :meth:`CellModel.use_master_curve`.
    """
    curve = model.master_curve
    return model.master_curve_key, curve, model.master_curve_state
