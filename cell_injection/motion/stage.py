"""The XYZ stage simulator: a fixed-step, deterministic clock over exact move plans."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..validation import positive
from .limits import MoveRejected, StageLimits, vector3
from .profiles import _ZERO3, Motion, MovePlan, Profile, SampledPath, plan_brake, plan_path

# A current velocity counts as "along the new path" if its sideways part is below this fraction.
_PARALLEL_TOL = 1e-9


@dataclass(frozen=True)
class StageSample:
    """
    The stage at ``time_s``. ``position_m`` is the encoder reading (quantised);
    ``true_position_m`` the exact one. Vectors are (x, y, z) tuples in SI units.
    """

    time_s: float
    position_m: tuple
    true_position_m: tuple
    velocity_m_s: tuple
    acceleration_m_s2: tuple
    motion: Motion
    move_id: int          # move being executed, or the last one (0: none yet)
    moving: bool

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.velocity_m_s))


class StageSimulator:
    """See the package docstring (:mod:`cell_injection.motion`) for the API."""

    def __init__(self, limits: StageLimits | None = None, position_m=None, time_s: float = 0.0):
        self.limits = limits if limits is not None else StageLimits()
        if position_m is None:  # the middle of the travel box
            position_m = (np.asarray(self.limits.lower_m) + np.asarray(self.limits.upper_m)) / 2
        p = self.limits.check_position("position_m", position_m, error=ParameterError)
        self._t = float(time_s)
        # fixed-step clock: t = base + n dt (no accumulated rounding from repeated additions)
        self._t_base, self._dt, self._n = self._t, None, 0
        self._rest = p                # position while idle
        self._plan: MovePlan | None = None
        self._pending: MovePlan | None = None   # a move that starts when the current braking ends
        self._next_id = 1
        self._last_id = 0

    # -- state ------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._t

    @property
    def moving(self) -> bool:
        return self._plan is not None and (
            self._t < self._plan.t_end_s or self._pending is not None
        )

    @property
    def move_id(self) -> int:
        """Id of the last move started (0: none yet)."""
        return self._last_id

    @property
    def plan(self) -> MovePlan | None:
        """The move being executed (None when idle)."""
        return self._plan if self.moving else None

    def _state(self):
        if self._plan is None:
            return self._rest.copy(), np.zeros(3), np.zeros(3), Motion.IDLE
        return self._plan.state(self._t)

    def sample(self) -> StageSample:
        """The stage now, without advancing time."""
        if self._plan is None:
            p, v, a, motion = tuple(self._rest.tolist()), _ZERO3, _ZERO3, Motion.IDLE
        else:
            p, v, a, motion = self._plan.state_tuples(self._t)
        q = self.limits.quantise(p)
        return StageSample(
            self._t,
            tuple(q.tolist()),
            p,
            v,
            a,
            Motion(motion),
            self._last_id,
            self.moving,
        )

    def remaining_m(self) -> float:
        """Path length left in the current move (0 when idle)."""
        if not self.moving:
            return 0.0
        s = self._plan.path_state(self._t)[0]
        rest = self._pending.length_m if self._pending is not None else 0.0
        return max(0.0, self._plan.length_m - s) + rest

    # -- commands ---------------------------------------------------------------------------
    def step(self, dt_s: float) -> StageSample:
        """Advance the clock by ``dt_s`` and return the sample at the new time."""
        dt = positive("dt_s", dt_s, "s")
        if dt != self._dt:
            self._t_base, self._dt, self._n = self._t, dt, 0
        self._n += 1
        self._t = self._t_base + self._n * dt
        self._settle()
        return self.sample()

    def advance_to(self, time_s: float) -> StageSample:
        """Jump the clock to ``time_s`` (not before the current time)."""
        if not time_s >= self._t:
            raise ParameterError(
                "time_s", time_s, "s", f"must not be before the current time {self._t:g} s"
            )
        self._t = float(time_s)
        self._t_base, self._dt, self._n = self._t, None, 0
        self._settle()
        return self.sample()

    def _settle(self):
        while self._plan is not None and self._t >= self._plan.t_end_s:
            self._rest = self._plan.target_m.copy()
            self._plan, self._pending = self._pending, None

    def start_move(
        self,
        target_m,
        profile=Profile.TRAPEZOID,
        velocity_m_s: float | None = None,
        acceleration_m_s2: float | None = None,
        stop_at_target: bool = True,
        trajectory=None,
    ) -> MovePlan:
        """
        Plan a straight move from the current state to ``target_m`` and start it now.

        ``velocity_m_s`` and ``acceleration_m_s2`` default to the stage limits. A running move is
        replaced (its current velocity is the start velocity of the new one, which must lie along
        the new path). If the stage moves along another direction it first brakes to rest at the
        maximum deceleration and the new move starts from there. Raises MoveRejected (a
        ParameterError) when a limit would be broken; the current motion is then left unchanged.

        ``Profile.TRAJECTORY``: ``trajectory`` = (times [s], path positions [m], path speeds
        [m/s]) or a :class:`~.profiles.SampledPath`, from rest where the stage is (it must be at
        rest) along the straight line towards ``target_m``, to rest within one encoder step of
        it; velocity, acceleration and ``stop_at_target`` are not used.  Refused, naming the
        limit, when a piece breaks the velocity, acceleration or jerk limit or leaves the path.
        """
        brake_first, plan = self._plan_move(target_m, profile, velocity_m_s, acceleration_m_s2,
                                            stop_at_target, trajectory)
        self._next_id += 1
        self._last_id = plan.move_id
        cur_p = self._state()[0]
        if brake_first is not None:
            self._rest, self._plan, self._pending = cur_p, brake_first, plan
        else:
            self._rest, self._plan, self._pending = cur_p, plan, None
        self._settle()
        return plan

    def check_move(self, *args, **kwargs) -> MovePlan:
        """
        The plan ``start_move`` would run now, without starting it: the same arguments, the same
        errors.
        """
        return self._plan_move(*args, **kwargs)[1]

    def _plan_move(self, target_m, profile=Profile.TRAPEZOID, velocity_m_s=None,
                   acceleration_m_s2=None, stop_at_target=True, trajectory=None):
        lim = self.limits
        try:
            profile = Profile(int(profile))
        except (TypeError, ValueError):
            raise MoveRejected(
                "profile",
                profile,
                "",
                "must be 0 (trapezoid), 1 (constant velocity), 2 (constant acceleration) or 3 "
                "(sampled trajectory)",
            ) from None
        if profile == Profile.TRAJECTORY:
            return None, self._plan_trajectory(target_m, trajectory)
        v = lim.max_velocity_m_s if velocity_m_s is None else velocity_m_s
        a = lim.max_acceleration_m_s2 if acceleration_m_s2 is None else acceleration_m_s2
        v = positive("velocity_m_s", v, "m/s")
        a = positive("acceleration_m_s2", a, "m/s^2")
        if v > lim.max_velocity_m_s:
            raise MoveRejected(
                "velocity_m_s", v, "m/s", f"exceeds the stage limit {lim.max_velocity_m_s:g} m/s"
            )
        if a > lim.max_acceleration_m_s2:
            raise MoveRejected("acceleration_m_s2", a, "m/s^2",
                               f"exceeds the stage limit {lim.max_acceleration_m_s2:g} m/s^2")
        target = lim.check_position("target_m", vector3("target_m", target_m))

        p0, vel0, _, _ = self._state()
        move_id = self._next_id
        brake_first = None
        t0 = self._t
        if not self._along(p0, vel0, target):
            brake_first = self._brake_plan(p0, vel0, move_id)
            p0, vel0, t0 = brake_first.target_m, np.zeros(3), brake_first.t_end_s
        delta = target - p0
        length = float(np.linalg.norm(delta))
        direction = delta / length if length > 0 else np.zeros(3)
        v0 = float(vel0 @ direction) if length > 0 else 0.0
        segs = plan_path(length, v0, v, a, profile=profile, stop_at_target=bool(stop_at_target))
        brakes = bool(stop_at_target) or profile == Profile.TRAPEZOID
        return brake_first, MovePlan(move_id, profile, p0, direction, length, segs, t0, target,
                                     hard_stop=not brakes)

    def _plan_trajectory(self, target_m, trajectory) -> MovePlan:
        lim = self.limits
        target = lim.check_position("target_m", vector3("target_m", target_m))
        if trajectory is None:
            raise MoveRejected("trajectory_time_s", None, "s",
                               "a sampled trajectory (profile 3) needs its samples")
        path = trajectory if isinstance(trajectory, SampledPath) else SampledPath(*trajectory)
        p0, vel0, _, _ = self._state()
        speed = float(np.linalg.norm(vel0))
        if speed > 0.0:
            raise MoveRejected("profile", int(Profile.TRAJECTORY), "",
                               f"a sampled trajectory starts from rest; the stage moves at "
                               f"{speed:g} m/s")
        delta = target - p0
        distance = float(np.linalg.norm(delta))
        if distance <= lim.encoder_resolution_m:
            raise MoveRejected("target_m", tuple(target.tolist()), "m",
                               "is where the stage is: a sampled trajectory needs a path")
        if abs(path.length_m - distance) > lim.encoder_resolution_m:
            raise MoveRejected("trajectory_path_m[-1]", path.length_m, "m",
                               f"must end at target_m: {distance:.9g} m from the stage (within "
                               f"encoder_resolution_m = {lim.encoder_resolution_m:g} m)")
        direction = delta / distance
        end = lim.check_position("target_m", p0 + path.length_m * direction)
        path.check(lim, path.length_m)
        path.label(1e-6 * lim.max_acceleration_m_s2)
        return MovePlan(self._next_id, Profile.TRAJECTORY, p0, direction, path.length_m, (),
                        self._t, end, hard_stop=False, sampled=path)

    def set_limits(self, limits: StageLimits):
        """Replace the limits (only at rest, and the current position must lie inside them)."""
        if self.moving:
            raise ParameterError(
                "limits", limits, "", "cannot change the stage limits during a move"
            )
        limits.check_position("position_m", self._state()[0], error=ParameterError)
        self.limits = limits

    @staticmethod
    def _along(p0, vel0, target) -> bool:
        """True if the stage is at rest or moves straight towards ``target``."""
        speed = float(np.linalg.norm(vel0))
        if speed == 0.0:
            return True
        delta = target - p0
        length = float(np.linalg.norm(delta))
        if length == 0.0:
            return False
        u = delta / length
        v0 = float(vel0 @ u)
        return v0 > 0 and float(np.linalg.norm(vel0 - v0 * u)) <= _PARALLEL_TOL * speed

    def _brake_plan(self, p0, vel0, move_id) -> MovePlan:
        speed = float(np.linalg.norm(vel0))
        direction = vel0 / speed
        a_max = self.limits.max_acceleration_m_s2
        room = self.limits.distance_to_boundary(p0, direction)
        segs = plan_brake(speed, a_max, room)
        length = segs[-1].s1_m
        return MovePlan(
            move_id,
            None,
            p0,
            direction,
            length,
            segs,
            self._t,
            p0 + length * direction,
            hard_stop=length < speed * speed / (2 * a_max) * (1 - 1e-12),
        )

    def stop(self) -> MovePlan | None:
        """
        Emergency stop: brake at the maximum deceleration along the current velocity.

        Returns the braking plan (None if the stage was at rest). If the stage would run past the
        end of travel while braking it stops there (limit switch).
        """
        p0, vel0, _, _ = self._state()
        self._pending = None
        if float(np.linalg.norm(vel0)) == 0.0:
            self._rest, self._plan = p0, None
            return None
        plan = self._brake_plan(p0, vel0, self._plan.move_id if self._plan else self._last_id)
        self._rest, self._plan = p0, plan
        return plan

    def braking_distance_m(self, speed_m_s: float | None = None) -> float:
        """Distance to rest at the maximum deceleration from ``speed_m_s`` (default: current)."""
        s = self.sample().speed_m_s if speed_m_s is None else float(speed_m_s)
        return s * s / (2 * self.limits.max_acceleration_m_s2)
