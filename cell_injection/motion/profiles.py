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
"""

from __future__ import annotations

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

    @property
    def duration_s(self) -> float:
        return self.segments[-1].t1_s if self.segments else 0.0

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def path_state(self, t_s: float):
        """(s [m], ds/dt [m/s], d2s/dt2 [m/s^2], Motion) at absolute time ``t_s``."""
        tau = t_s - self.t_start_s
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
