"""
Move profiles as exact piecewise-polynomial kinematics along a straight path.

A move is planned in the path coordinate ``s`` (metres from the start, along a unit direction) as
a list of constant-acceleration segments: ``s(t) = s0 + v0 tau + a tau^2 / 2`` with
``tau = t - t0``. Evaluating the plan at any time is exact (no integration, no drift).

Profiles (the numbering of ``MoveStage.action``):

- ``TRAPEZOID``: point to point. From the current speed, accelerate at ``a`` up to ``v`` (or less,
  a triangle, when the path is short), cruise, brake at ``a`` to rest exactly at the target.
- ``CONSTANT_VELOCITY`` (the paper's constant-velocity injection): ramp at ``a`` to ``v``, cruise
  at ``v``; the plan is rejected unless the cruise velocity is reached before the target (or before
  braking must start). With ``stop_at_target`` it brakes at ``a`` to rest at the target, otherwise
  it stops abruptly on reaching it (an idealised hard stop: the velocity drops to zero).
- ``CONSTANT_ACCELERATION`` (the paper's accelerated injection): from the current speed,
  accelerate at ``a`` until the target or until the speed cap ``v``, then cruise at ``v``; brake or
  stop abruptly at the target as above.
- ``TRAJECTORY`` (a planned injection, :mod:`.planning`): samples (time, path position, path
  speed) from rest at the start to rest at the end, executed as the piecewise cubic through them
  (:class:`SampledPath`: Hermite, the position and speed of every sample matched exactly, so a
  piecewise-cubic plan sampled at its own phase boundaries is executed as it is). Before the
  stage moves, every piece is checked against the velocity, acceleration and jerk limits and
  against leaving the straight segment from the start to the end.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .limits import MoveRejected

# Path lengths below this are "already there" (well below any encoder resolution).
_EPS_M = 1e-12


def along_injection(stage_z):
    """
    A stage-frame z velocity or acceleration (or array of them) along the injection direction,
    positive into the cell: the needle pierces the cell towards -z (the stage frame's rule, here
    once for the sensor, the simulated runs, the supervisor and the analysis).
    """
    return -stage_z


class Profile(IntEnum):
    TRAPEZOID = 0
    CONSTANT_VELOCITY = 1
    CONSTANT_ACCELERATION = 2
    TRAJECTORY = 3


class Motion(IntEnum):
    """Motion codes, equal to NeedleState.MOTION_*."""

    IDLE = 0
    CONSTANT_VELOCITY = 1
    CONSTANT_ACCELERATION = 2
    RAMP = 3
    STOPPING = 4


@dataclass(frozen=True)
class Segment:
    """Constant acceleration ``a_m_s2`` for ``duration_s`` from time ``t0_s`` (plan time)."""

    t0_s: float
    duration_s: float
    s0_m: float
    v0_m_s: float
    a_m_s2: float
    motion: Motion

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    def at(self, t_s: float):
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        return (self.s0_m + self.v0_m_s * tau + 0.5 * self.a_m_s2 * tau * tau,
                self.v0_m_s + self.a_m_s2 * tau)

    @property
    def s1_m(self) -> float:
        return self.at(self.t1_s)[0]


def _append(segs: list, duration: float, v0: float, a: float, motion: Motion):
    if duration <= 0.0:
        return
    t0 = segs[-1].t1_s if segs else 0.0
    s0 = segs[-1].s1_m if segs else 0.0
    segs.append(Segment(t0, duration, s0, v0, a, motion))


def plan_path(length_m: float, v0_m_s: float, v_m_s: float, a_m_s2: float, *,
              profile: Profile, stop_at_target: bool) -> tuple:
    """
    Segments covering ``length_m`` from speed ``v0_m_s`` (>= 0) along the path.

    ``v_m_s`` is the cruise speed (cap), ``a_m_s2`` the acceleration used for every ramp and brake.
    Raises MoveRejected when the profile cannot be executed as commanded.
    """
    L, v0, vc, a = float(length_m), float(v0_m_s), float(v_m_s), float(a_m_s2)
    brake = stop_at_target or profile == Profile.TRAPEZOID
    accel_code = (
        Motion.CONSTANT_ACCELERATION if profile == Profile.CONSTANT_ACCELERATION else Motion.RAMP
    )
    segs: list = []
    if L <= _EPS_M:
        if brake and v0 > 0.0:
            raise MoveRejected(
                "target_m",
                L,
                "m",
                "the stage is moving and the target is where it is now; "
                "it cannot brake to rest there",
            )
        return ()
    if profile == Profile.CONSTANT_ACCELERATION and v0 > vc * (1 + 1e-12):
        raise MoveRejected(
            "velocity_m_s",
            vc,
            "m/s",
            f"below the current speed {v0:g} m/s: an accelerated move cannot slow down",
        )

    if v0 <= vc:
        if brake:
            if v0 * v0 / (2 * a) > L * (1 + 1e-12):
                raise MoveRejected(
                    "acceleration_m_s2",
                    a,
                    "m/s^2",
                    f"too small to brake from {v0:g} m/s to rest within the {L:g} m to the target",
                )
            vp = min(vc, math.sqrt(max(v0 * v0, (2 * a * L + v0 * v0) / 2)))
            d_up, d_down = (vp * vp - v0 * v0) / (2 * a), vp * vp / (2 * a)
        else:
            vp = min(vc, math.sqrt(v0 * v0 + 2 * a * L))
            d_up, d_down = (vp * vp - v0 * v0) / (2 * a), 0.0
        if profile == Profile.CONSTANT_VELOCITY and vp < vc * (1 - 1e-9):
            raise MoveRejected(
                "target_m",
                L,
                "m",
                f"too close: {_needed_cv(v0, vc, a, brake):g} m are needed to reach the cruise "
                f"velocity {vc:g} m/s at {a:g} m/s^2" + (" and brake" if brake else ""),
            )
        d_cruise = max(0.0, L - d_up - d_down)
        _append(segs, (vp - v0) / a, v0, a, accel_code)
        _append(segs, d_cruise / vp if vp > 0 else 0.0, vp, 0.0, Motion.CONSTANT_VELOCITY)
        if brake:
            _append(segs, vp / a, vp, -a, Motion.STOPPING)
    else:  # faster than the cruise speed: ramp down to it first (trapezoid and constant velocity)
        d_down1 = (v0 * v0 - vc * vc) / (2 * a)
        d_down2 = vc * vc / (2 * a) if brake else 0.0
        if d_down1 + d_down2 > L * (1 + 1e-12):
            raise MoveRejected("target_m", L, "m",
                               f"too close to slow from {v0:g} m/s to {vc:g} m/s at {a:g} m/s^2"
                               + (" and brake" if brake else ""))
        _append(segs, (v0 - vc) / a, v0, -a, Motion.RAMP)
        _append(segs, (L - d_down1 - d_down2) / vc, vc, 0.0, Motion.CONSTANT_VELOCITY)
        if brake:
            _append(segs, vc / a, vc, -a, Motion.STOPPING)
    return tuple(segs)


def _needed_cv(v0: float, vc: float, a: float, brake: bool) -> float:
    return abs(vc * vc - v0 * v0) / (2 * a) + (vc * vc / (2 * a) if brake else 0.0)


def plan_brake(v0_m_s: float, a_m_s2: float, room_m: float = math.inf) -> tuple:
    """
    Brake from ``v0_m_s`` at ``a_m_s2`` to rest; if the rest point lies beyond ``room_m`` the
    stage hits the end of travel there and stops abruptly (limit switch).
    """
    v0, a = float(v0_m_s), float(a_m_s2)
    segs: list = []
    if v0 <= 0.0:
        return ()
    d = v0 * v0 / (2 * a)
    if d <= room_m:
        _append(segs, v0 / a, v0, -a, Motion.STOPPING)
    else:
        # time to cover room_m while braking: room = v0 t - a t^2 / 2 (smaller root)
        t = (v0 - math.sqrt(max(0.0, v0 * v0 - 2 * a * room_m))) / a
        _append(segs, t, v0, -a, Motion.STOPPING)
    return tuple(segs)


#: most samples a sampled trajectory may have (a bound on the checks and on the goal's size)
MAX_TRAJECTORY_SAMPLES = 100_000
# relative slack of the limit checks of a sampled trajectory (rounding of samples at a limit)
_LIMIT_TOL = 1e-9
# path slack of a sampled trajectory beyond its ends [m] (far below any encoder step)
_PATH_TOL_M = 1e-9


class SampledPath:
    """
    A sampled trajectory along a path: the cubic Hermite interpolant through samples
    ``(time_s[k], path_m[k], velocity_m_s[k])``, from rest at ``(0, 0)`` to rest at its last
    sample.  On each piece ``s(tau) = c0 + c1 tau + c2 tau^2 + c3 tau^3``: the acceleration is
    linear (its extremes at the samples), the jerk constant (a weighted mean of the sampled
    motion's jerk over the piece, with weights ``6 u (1 - u)``, so never above its largest).

    :meth:`check` raises MoveRejected naming the limit a piece breaks; :meth:`state` evaluates
    the interpolant (a binary search over the samples).
    """

    def __init__(self, time_s, path_m, velocity_m_s):
        t, s, v = (np.asarray(x, dtype=float).ravel() for x in (time_s, path_m, velocity_m_s))
        if not (t.size == s.size == v.size):
            raise MoveRejected("trajectory_time_s", t.size, "samples",
                               f"trajectory_path_m has {s.size} and trajectory_velocity_m_s "
                               f"{v.size}: one of each per sample")
        if not 2 <= t.size <= MAX_TRAJECTORY_SAMPLES:
            raise MoveRejected("trajectory_time_s", t.size, "samples",
                               f"must hold 2 to {MAX_TRAJECTORY_SAMPLES} samples")
        for name, x, unit in (("trajectory_time_s", t, "s"), ("trajectory_path_m", s, "m"),
                              ("trajectory_velocity_m_s", v, "m/s")):
            bad = np.flatnonzero(~np.isfinite(x))
            if bad.size:
                raise MoveRejected(f"{name}[{bad[0]}]", float(x[bad[0]]), unit, "must be finite")
        if t[0] != 0.0:
            raise MoveRejected("trajectory_time_s[0]", float(t[0]), "s",
                               "must be 0 (the samples are timed from the start of the move)")
        h = np.diff(t)
        if not np.all(h > 0):
            k = int(np.flatnonzero(h <= 0)[0]) + 1
            raise MoveRejected(f"trajectory_time_s[{k}]", float(t[k]), "s",
                               f"must be later than sample {k - 1} ({t[k - 1]:.9g} s)")
        if s[0] != 0.0:
            raise MoveRejected("trajectory_path_m[0]", float(s[0]), "m",
                               "must be 0 (the path starts where the stage is)")
        for k in (0, t.size - 1):
            if v[k] != 0.0:
                raise MoveRejected(f"trajectory_velocity_m_s[{k}]", float(v[k]), "m/s",
                                   "must be 0: a sampled trajectory runs from rest to rest")
        dp = np.diff(s)
        self.c0, self.c1 = s[:-1], v[:-1]
        self.c2 = (3.0 * dp / h - 2.0 * v[:-1] - v[1:]) / h
        self.c3 = (v[:-1] + v[1:] - 2.0 * dp / h) / h ** 2
        self.time_s, self.path_m, self.velocity_m_s = t, s, v
        self._t = t.tolist()
        self._coef = list(zip(t[:-1].tolist(), self.c0.tolist(), self.c1.tolist(),
                              self.c2.tolist(), self.c3.tolist()))
        self._motion = []

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    @property
    def length_m(self) -> float:
        return float(self.path_m[-1])

    def extremes(self) -> dict:
        """Largest |velocity|, |acceleration|, |jerk| and the path's range over all pieces."""
        h = np.diff(self.time_s)
        c1, c2, c3 = self.c1, self.c2, self.c3
        a0, a1 = 2.0 * c2, 2.0 * c2 + 6.0 * c3 * h
        # |v| at the samples and at each piece's vertex of v (tau = -c2 / (3 c3)) inside it
        with np.errstate(divide="ignore", invalid="ignore"):
            tv = np.where(c3 != 0.0, -c2 / (3.0 * c3), -1.0)
        inside = (tv > 0.0) & (tv < h)
        tv = np.where(inside, tv, 0.0)
        v_vertex = np.where(inside, c1 + 2.0 * c2 * tv + 3.0 * c3 * tv ** 2, 0.0)
        # the path's extremes: at the samples and where v = 0 inside a piece
        qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
        roots = []
        with np.errstate(divide="ignore", invalid="ignore"):
            disc = qb * qb - 4.0 * qa * qc
            sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            for r in ((-qb + sq) / (2.0 * qa), (-qb - sq) / (2.0 * qa),
                      np.where(qb != 0.0, -qc / qb, np.nan)):
                roots.append(np.where(np.isfinite(r) & (r > 0.0) & (r < h), r, 0.0))
        s_at = [self.c0 + c1 * r + c2 * r ** 2 + c3 * r ** 3 for r in roots]
        return {"velocity_m_s": float(max(np.abs(self.velocity_m_s).max(),
                                          np.abs(v_vertex).max())),
                "acceleration_m_s2": float(np.maximum(np.abs(a0), np.abs(a1)).max()),
                "jerk_m_s3": float(np.abs(6.0 * c3).max()),
                "path_min_m": float(min(self.path_m.min(), *(x.min() for x in s_at))),
                "path_max_m": float(max(self.path_m.max(), *(x.max() for x in s_at)))}

    def check(self, limits, length_m: float):
        """
        MoveRejected unless every piece keeps within ``limits`` (velocity, acceleration, jerk)
        and on the path from 0 to ``length_m`` (the stage's segment: travel and floor).
        """
        x = self.extremes()
        h = np.diff(self.time_s)
        # the rounding of the samples, amplified by the cubic's coefficients (6 ds / h^2,
        # 12 ds / h^3): a profile sampled at a limit is not refused for its last bits
        ulp = 64.0 * np.finfo(float).eps * max(float(np.abs(self.path_m).max()), 1e-300)
        slack = {"velocity_m_s": ulp / h.min(), "acceleration_m_s2": ulp / h.min() ** 2,
                 "jerk_m_s3": ulp / h.min() ** 3}
        for key, limit, unit in (("velocity_m_s", limits.max_velocity_m_s, "m/s"),
                                 ("acceleration_m_s2", limits.max_acceleration_m_s2, "m/s^2"),
                                 ("jerk_m_s3", limits.max_jerk_m_s3, "m/s^3")):
            if x[key] > limit * (1.0 + _LIMIT_TOL) + slack[key]:
                k = self._worst_piece(key, h)
                raise MoveRejected(
                    f"trajectory_{key}", x[key], unit,
                    f"exceeds the stage limit max_{key} = {limit:g} {unit} (between samples "
                    f"{k} and {k + 1}, t = {self.time_s[k]:.6g} s)")
        if x["path_min_m"] < -_PATH_TOL_M:
            raise MoveRejected("trajectory_path_m", x["path_min_m"], "m",
                               "goes behind the start of the move (off the straight path)")
        if x["path_max_m"] > length_m + _PATH_TOL_M:
            raise MoveRejected("trajectory_path_m", x["path_max_m"], "m",
                               f"goes beyond the end of the path ({length_m:.9g} m: the target, "
                               f"within the travel and above the floor)")

    def _worst_piece(self, key, h) -> int:
        c1, c2, c3 = self.c1, self.c2, self.c3
        if key == "jerk_m_s3":
            m = np.abs(6.0 * c3)
        elif key == "acceleration_m_s2":
            m = np.maximum(np.abs(2.0 * c2), np.abs(2.0 * c2 + 6.0 * c3 * h))
        else:
            tt = np.linspace(0.0, 1.0, 9)[:, None] * h
            m = np.abs(c1 + 2.0 * c2 * tt + 3.0 * c3 * tt ** 2).max(axis=0)
        return int(np.argmax(m))

    def label(self, acceleration_tol_m_s2: float):
        """
        The motion code of each piece (at its middle): accelerating ``CONSTANT_ACCELERATION``
        (the acceleration enters Eq. (27), as the planner reads it), braking ``STOPPING``,
        otherwise ``CONSTANT_VELOCITY``.
        """
        h = np.diff(self.time_s)
        a_mid = 2.0 * self.c2 + 3.0 * self.c3 * h
        self._motion = [Motion.CONSTANT_ACCELERATION if a > acceleration_tol_m_s2 else
                        Motion.STOPPING if a < -acceleration_tol_m_s2 else
                        Motion.CONSTANT_VELOCITY for a in a_mid.tolist()]

    def state(self, tau_s: float):
        """(s [m], ds/dt [m/s], d2s/dt2 [m/s^2], Motion) at ``tau_s`` from the start."""
        k = min(max(bisect.bisect_right(self._t, tau_s) - 1, 0), len(self._coef) - 1)
        t0, c0, c1, c2, c3 = self._coef[k]
        u = tau_s - t0
        motion = self._motion[k] if self._motion else Motion.CONSTANT_VELOCITY
        return (c0 + u * (c1 + u * (c2 + u * c3)), c1 + u * (2.0 * c2 + 3.0 * c3 * u),
                2.0 * c2 + 6.0 * c3 * u, motion)


_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MovePlan:
    """A planned straight-line move: start point, unit direction, path segments, start time."""

    move_id: int
    profile: Profile | None          # None for an emergency stop
    start_m: np.ndarray
    direction: np.ndarray            # unit vector (zero vector for an empty move)
    length_m: float                  # path length covered by the segments
    segments: tuple
    t_start_s: float
    target_m: np.ndarray
    hard_stop: bool                  # the velocity drops to zero at the end (no braking segment)
    sampled: SampledPath | None = None   # a sampled trajectory instead of the segments

    @property
    def duration_s(self) -> float:
        if self.sampled is not None:
            return self.sampled.duration_s
        return self.segments[-1].t1_s if self.segments else 0.0

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def path_state(self, t_s: float):
        """(s [m], ds/dt [m/s], d2s/dt2 [m/s^2], Motion) at absolute time ``t_s``."""
        tau = t_s - self.t_start_s
        if self.sampled is not None and tau < self.duration_s:
            return self.sampled.state(max(tau, 0.0))
        if not self.segments or tau >= self.duration_s:
            return self.length_m, 0.0, 0.0, Motion.IDLE
        tau = max(tau, 0.0)
        for seg in self.segments:
            if tau < seg.t1_s:
                s, v = seg.at(tau)
                return s, v, seg.a_m_s2, seg.motion
        return self.length_m, 0.0, 0.0, Motion.IDLE  # pragma: no cover (guarded above)

    def state(self, t_s: float):
        """(position [m], velocity [m/s], acceleration [m/s^2], Motion) as 3-vectors at ``t_s``."""
        p, v, a, motion = self.state_tuples(t_s)
        return np.array(p), np.array(v), np.array(a), motion

    def state_tuples(self, t_s: float):
        """:meth:`state` with (x, y, z) tuples of floats (the stage's samples, without numpy)."""
        s, v, a, motion = self.path_state(t_s)
        if t_s - self.t_start_s >= self.duration_s:
            return tuple(self.target_m.tolist()), _ZERO3, _ZERO3, Motion.IDLE
        s, v, a = float(s), float(v), float(a)
        (ox, oy, oz), (dx, dy, dz) = self.start_m.tolist(), self.direction.tolist()
        return ((ox + s * dx, oy + s * dy, oz + s * dz), (v * dx, v * dy, v * dz),
                (a * dx, a * dy, a * dz), motion)
