"""
Dimensionless master curves: F / (C1 h r0), P r0 / (C1 h) and sigma_max / C1 against d / r0.

The dimensionless solution depends only on delta = d / r0, rho0 / r0 and the constitutive law;
C1 (and so the injection speed, through the rate law) only rescales force, pressure, tensions and
stresses.  One table per cell geometry therefore answers every (d, v, a) query without a solve.

The table is interpolated by a spline in (log delta, log value), which is exact for a power
law and keeps the relative error uniform from small to large deformation: quintic where the
spline through every other knot says it beats the cubic (a smooth piece: its error falls as
h^6 instead of h^4), cubic where not (a piece whose knots crowd towards a break, where F is
less smooth and a quintic oscillates).  Below the
smallest tabulated deformation the curve continues as the power law of its first two points
(the small-deformation limit F -> 0 as delta -> 0); above the largest one the model has no
state, and a query there is an error.  A curve may be split at breaks (tabulated deformations
where the solution changes its kind, e.g. the needle contact from a disc of the face to the
edge: F is continuous there, its second derivative is not): one spline per piece.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, PPoly, make_interp_spline

from ..errors import ParameterError


#: a piece of at least this many knots may be interpolated by a quintic spline
QUINTIC_MIN_KNOTS = 11


def _spline(x, y, degree):
    """Not-a-knot interpolating spline of degree 3, 5 or 7 as (breakpoints, coefficients)."""
    if degree == 3:
        sp = CubicSpline(x, y, bc_type="not-a-knot")
        return sp.x, sp.c
    pp = PPoly.from_spline(make_interp_spline(x, y, k=degree))
    # the end knots are repeated degree + 1 times: drop their empty intervals
    n = len(pp.x)
    return pp.x[degree: n - degree], pp.c[:, degree: n - degree - 1]


def _alternate_knot_error(x, y, degree):
    """Max error at the left-out knots of the spline through every other knot (ends kept)."""
    keep = np.zeros(x.size, dtype=bool)
    keep[::2] = True
    keep[-1] = True
    bx, c = _spline(x[keep], y[keep], degree)
    return float(np.max(np.abs(PPoly(c, bx)(x[~keep]) - y[~keep])))


def _degree(x, y):
    """Quintic where the spline through every other knot says it beats the cubic, else 3."""
    if x.size >= QUINTIC_MIN_KNOTS and (_alternate_knot_error(x, y, 5)
                                        < _alternate_knot_error(x, y, 3)):
        return 5
    return 3


def refinement_points(delta, values, breaks=(), tol=1e-6):
    """
    Deformations where a table of ``values`` (> 0) against ``delta`` needs another state: the
    log-midpoints of the intervals where the spline the curve uses on that piece (pieces
    between ``breaks``; cubic or quintic, :func:`_degree`) and the spline of the next odd
    degree through the same knots differ by more than ``tol`` in log value: the higher
    degree is the better one where the curve is resolved, so their difference estimates the
    used spline's error (pieces of fewer than six knots are left alone).
    """
    delta = np.asarray(delta, float)
    values = np.asarray(values, float)
    order = np.argsort(delta)
    delta, values = delta[order], values[order]
    inner = sorted(b for b in breaks if delta[0] < b < delta[-1])
    edges = [delta[0]] + inner + [delta[-1]]
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (delta >= lo) & (delta <= hi)
        x, y = np.log(delta[inside]), np.log(values[inside])
        if x.size < 6:
            continue
        mid = 0.5 * (x[1:] + x[:-1])
        degree = _degree(x, y)
        if x.size < degree + 3:
            continue
        fits = (_spline(x, y, degree), _spline(x, y, degree + 2))
        used, higher = (PPoly(c, bx)(mid) for bx, c in fits)
        out += [float(math.exp(m)) for m, e in zip(mid, np.abs(used - higher)) if e > tol]
    return out


@dataclass(frozen=True)
class _LogSpline:
    x: np.ndarray          # log delta breakpoints
    c: np.ndarray          # (degree + 1, n-1) polynomial coefficients per interval (scipy layout)
    slope0: float          # d log y / d log delta at the first knot (power-law extension)
    y0: float              # log y at the first knot

    @classmethod
    def fit(cls, delta, values):
        x = np.log(np.asarray(delta, float))
        y = np.log(np.asarray(values, float))
        bx, c = _spline(x, y, _degree(x, y))
        slope0 = float((y[1] - y[0]) / (x[1] - x[0]))
        return cls(np.asarray(bx, float), np.ascontiguousarray(c), slope0, float(y[0]))

    def scalar(self, delta: float) -> float:
        if delta <= 0.0:
            return 0.0
        lx = math.log(delta)
        x = self.x
        if lx <= x[0]:
            return math.exp(self.y0 + self.slope0 * (lx - x[0]))
        i = min(bisect.bisect_right(x, lx) - 1, len(x) - 2)
        t = lx - x[i]
        c = self.c
        val = c[0, i]
        for k in range(1, c.shape[0]):
            val = val * t + c[k, i]
        return math.exp(val)

    def vector(self, delta: np.ndarray) -> np.ndarray:
        delta = np.asarray(delta, float)
        out = np.zeros_like(delta)
        pos = delta > 0.0
        lx = np.log(delta[pos])
        x, c = self.x, self.c
        i = np.clip(np.searchsorted(x, lx, side="right") - 1, 0, len(x) - 2)
        t = lx - x[i]
        val = c[0, i]
        for k in range(1, c.shape[0]):
            val = val * t + c[k, i]
        below = lx < x[0]
        val[below] = self.y0 + self.slope0 * (lx[below] - x[0])
        out[pos] = np.exp(val)
        return out


class _PiecewiseLogSpline:
    """One :class:`_LogSpline` per piece between breaks (each break a knot of both pieces)."""

    def __init__(self, delta, values, breaks=()):
        delta = np.asarray(delta, float)
        values = np.asarray(values, float)
        self.breaks = np.array(sorted(b for b in breaks if delta[0] < b < delta[-1]), float)
        edges = np.concatenate([[delta[0]], self.breaks, [delta[-1]]])
        self.pieces = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            inside = (delta >= lo) & (delta <= hi)
            self.pieces.append(_LogSpline.fit(delta[inside], values[inside]))

    def scalar(self, delta: float) -> float:
        return self.pieces[bisect.bisect_right(self.breaks, delta)].scalar(delta)

    def vector(self, delta: np.ndarray) -> np.ndarray:
        delta = np.asarray(delta, float)
        if not self.breaks.size:
            return self.pieces[0].vector(delta)
        which = np.searchsorted(self.breaks, delta, side="right")
        out = np.zeros_like(delta)
        for i, piece in enumerate(self.pieces):
            sel = which == i
            if sel.any():
                out[sel] = piece.vector(delta[sel])
        return out


class MasterCurve:
    """Interpolated dimensionless force, pressure and peak stress of one cell geometry."""

    def __init__(self, delta, force, pressure, max_stress, *, formulation: str, tip_ratio: float,
                 law: str, psi_b=None, build_time_s: float = float("nan"),
                 solver_error: float = float("nan"), breaks=()):
        delta = np.asarray(delta, float)
        order = np.argsort(delta)
        self.delta = delta[order]
        self.force_table = np.asarray(force, float)[order]
        self.pressure_table = np.asarray(pressure, float)[order]
        self.max_stress_table = np.asarray(max_stress, float)[order]
        self.psi_b_table = None if psi_b is None else np.asarray(psi_b, float)[order]
        if self.delta.size < 4:
            raise ParameterError(
                "delta", self.delta.size, "points", "a master curve needs >= 4 states"
            )
        if np.any(np.diff(self.force_table) <= 0):
            raise ParameterError("force", "table", "1", "force must increase with deformation")
        self.formulation = formulation
        self.tip_ratio = tip_ratio
        self.law = law
        self.build_time_s = build_time_s
        self.solver_error = solver_error
        self.breaks = tuple(float(b) for b in sorted(breaks))
        self._f = _PiecewiseLogSpline(self.delta, self.force_table, self.breaks)
        self._p = _PiecewiseLogSpline(self.delta, self.pressure_table, self.breaks)
        self._s = _PiecewiseLogSpline(self.delta, self.max_stress_table, self.breaks)
        self.interpolation_error = self._estimate_interpolation_error()

    @property
    def delta_max(self) -> float:
        return float(self.delta[-1])

    @property
    def delta_min(self) -> float:
        return float(self.delta[0])

    @property
    def error_bound(self) -> float:
        """
        Estimated relative error of a cached force against a direct solve of the same solver.

        The discretisation error of the solver itself is ``solver_error`` (separate, because a
        direct solve carries it too).
        """
        return self.interpolation_error

    def _estimate_interpolation_error(self) -> float:
        """
        Relative error of the spline: the error of the spline through every other knot.

        The coarse spline's error bounds the full one's wherever interpolation converges at all;
        no O(h^4) reduction is assumed, because a tension-field curve has slope breaks where
        elements change between taut and wrinkled, and there a spline converges slowly.
        """
        if self.delta.size < 9:
            return float("nan")
        # every other knot of each piece (the piece ends kept)
        keep = np.zeros(self.delta.size, dtype=bool)
        edges = [0] + [int(np.searchsorted(self.delta, b)) for b in self.breaks]
        edges.append(self.delta.size - 1)
        for lo, hi in zip(edges[:-1], edges[1:]):
            keep[lo: hi + 1: 2] = True
            keep[hi] = True
        coarse = _PiecewiseLogSpline(self.delta[keep], self.force_table[keep], self.breaks)
        mid = ~keep
        if not mid.any():
            return float("nan")
        err = np.abs(coarse.vector(self.delta[mid]) / self.force_table[mid] - 1.0)
        return float(err.max())

    #: a table that starts below this d/r0 continues to F = 0 as a power law; one that starts
    #: higher (a formulation with no state at small deformation) refuses queries below its start
    SMALL_DEFORMATION_LIMIT = 0.05

    @property
    def extends_to_zero(self) -> bool:
        return self.delta_min <= self.SMALL_DEFORMATION_LIMIT

    def _check(self, delta):
        arr = np.asarray(delta, float)
        if not np.all(np.isfinite(arr)):
            raise ParameterError("deformation", delta, "r0", "must be finite")
        if not self.extends_to_zero and np.any((arr > 0) & (arr < self.delta_min * (1 - 1e-12))):
            raise ParameterError("deformation", float(np.min(arr[arr > 0])), "r0",
                                 f"below the reach of formulation {self.formulation!r}: it has no "
                                 f"state below {self.delta_min:.4g} r0")
        if np.any(arr > self.delta_max * (1 + 1e-12)):
            raise ParameterError("deformation", float(np.max(arr)), "r0",
                                 f"beyond the model's reach (largest deformation with an "
                                 f"equilibrium: {self.delta_max:.4g} r0, formulation "
                                 f"{self.formulation!r})")
        return arr

    def _eval(self, spline, delta):
        if np.ndim(delta) == 0:
            d = float(delta)
            if (not math.isfinite(d) or d > self.delta_max * (1 + 1e-12)
                    or (0 < d < self.delta_min and not self.extends_to_zero)):
                self._check(d)
            return spline.scalar(d)
        return spline.vector(self._check(delta))

    def force(self, delta):
        """F / (C1 h r0) at delta = d / r0 (0 for delta <= 0)."""
        return self._eval(self._f, delta)

    def pressure(self, delta):
        """P r0 / (C1 h)."""
        return self._eval(self._p, delta)

    def max_stress(self, delta):
        """Largest principal membrane stress / C1."""
        return self._eval(self._s, delta)

    def deformation_at_stress(self, stress_ratio: float) -> float:
        """delta at which the peak stress / C1 reaches stress_ratio (inf if never)."""
        s = self.max_stress_table
        if stress_ratio > s[-1]:
            return math.inf
        lo, hi = 0.0, self.delta_max
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if self.max_stress(mid) < stress_ratio:
                lo = mid
            else:
                hi = mid
        return hi

    def to_arrays(self) -> dict:
        return {"delta": self.delta, "force": self.force_table, "pressure": self.pressure_table,
                "max_stress": self.max_stress_table}

    @classmethod
    def from_solutions(cls, solutions, **kw) -> "MasterCurve":
        ok = [s for s in solutions if s.converged]
        if len(ok) < 4:
            reasons = "; ".join(sorted({s.message for s in solutions if not s.converged}))[:400]
            raise ParameterError("master_curve", len(ok), "states",
                                 f"too few converged states to build a master curve ({reasons})")
        peak = [max(float(np.max(s.fields.stress_m)), float(np.max(s.fields.stress_c)))
                if s.fields is not None else float("nan") for s in ok]
        # a state where the solution changes its kind splits the curve
        breaks = [s.deformation for s in ok if s.diagnostics.get("curve_break")]
        return cls([s.deformation for s in ok], [s.force for s in ok], [s.pressure for s in ok],
                   peak, psi_b=[s.psi_b for s in ok], formulation=ok[0].formulation,
                   tip_ratio=ok[0].tip_ratio, law=ok[0].law, breaks=breaks, **kw)
