"""Travel, velocity and acceleration limits of the XYZ stage, and the error for a rejected move."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..validation import finite, positive

AXES = ("x", "y", "z")


class MoveRejected(ParameterError):
    """
    A move that would break a stage limit (travel range, velocity, acceleration) or cannot be
    executed as commanded. Carries the offending parameter, its value and unit, and why.
    """


def vector3(name: str, value, unit: str = "m") -> np.ndarray:
    """A finite 3-vector (x, y, z) as a float array; ParameterError naming the axis otherwise."""
    try:
        items = list(value)
    except TypeError:
        raise ParameterError(
            name, value, unit, "must be a sequence of 3 numbers (x, y, z)"
        ) from None
    if len(items) != 3:
        raise ParameterError(name, value, unit, "must have exactly 3 components (x, y, z)")
    return np.array([finite(f"{name}[{ax}]", v, unit) for ax, v in zip(AXES, items)], dtype=float)


@dataclass(frozen=True)
class StageLimits:
    """
    Limits of the stage. Defaults: 30 mm travel per axis (-15 mm to +15 mm, so the stage origin,
    where the cell top is expected, lies mid-travel), 5 mm/s, 50 mm/s^2, 2 m/s^3, 0.25 um
    encoder.

    ``lower_m``/``upper_m`` are the travel limits per axis; ``encoder_resolution_m`` is the step of
    the reported position (it models the stage's positioning accuracy). Velocity and acceleration
    limits apply to the magnitude of the vector along the straight path of a move, so no single
    axis exceeds them either.

    ``dish_z_m`` is the hard floor: the plane of the dish the cell lies on. No target may lie below
    it and every brake stops on it at the latest (it acts as the lower z end of travel), so no
    move, stop or interrupted move ever takes the tip below it. ``-inf``: no floor.

    ``max_jerk_m_s3`` bounds the jerk of a sampled trajectory (``Profile.TRAJECTORY``); the
    stage's own profiles are constant-acceleration segments and a brake is not jerk-limited.
    """

    lower_m: tuple = (-0.015, -0.015, -0.015)
    upper_m: tuple = (0.015, 0.015, 0.015)
    max_velocity_m_s: float = 5e-3
    max_acceleration_m_s2: float = 5e-2
    encoder_resolution_m: float = 0.25e-6
    dish_z_m: float = -math.inf
    max_jerk_m_s3: float = 2.0

    def __post_init__(self):
        lo = vector3("lower_m", self.lower_m)
        hi = vector3("upper_m", self.upper_m)
        for i, ax in enumerate(AXES):
            if not hi[i] > lo[i]:
                raise ParameterError(
                    f"upper_m[{ax}]", hi[i], "m", f"must exceed lower_m[{ax}] = {lo[i]:g} m"
                )
        object.__setattr__(self, "lower_m", tuple(lo))
        object.__setattr__(self, "upper_m", tuple(hi))
        object.__setattr__(
            self, "max_velocity_m_s", positive("max_velocity_m_s", self.max_velocity_m_s, "m/s")
        )
        object.__setattr__(self, "max_acceleration_m_s2",
                           positive("max_acceleration_m_s2", self.max_acceleration_m_s2, "m/s^2"))
        object.__setattr__(self, "max_jerk_m_s3",
                           positive("max_jerk_m_s3", self.max_jerk_m_s3, "m/s^3"))
        object.__setattr__(self, "encoder_resolution_m",
                           positive("encoder_resolution_m", self.encoder_resolution_m, "m"))
        dish = float(self.dish_z_m)
        if math.isnan(dish) or dish == math.inf:
            raise ParameterError("dish_z_m", dish, "m", "must be a number or -inf (no floor)")
        if not dish < hi[2]:
            raise ParameterError("dish_z_m", dish, "m", f"must lie below upper_m[z] = {hi[2]:g} m")
        object.__setattr__(self, "dish_z_m", dish)

    @property
    def floor_z_m(self) -> float:
        """Lowest z the tip may reach: the dish plane or the lower end of travel."""
        return max(self.lower_m[2], self.dish_z_m)

    @classmethod
    def symmetric(cls, travel_m: float = 0.03, **kw) -> "StageLimits":
        """Travel [-travel_m / 2, travel_m / 2] on every axis."""
        h = positive("travel_m", travel_m, "m") / 2
        return cls(lower_m=(-h, -h, -h), upper_m=(h, h, h), **kw)

    def check_position(self, name: str, position_m, error=MoveRejected) -> np.ndarray:
        """Return the position as an array, or raise ``error`` naming the axis out of range."""
        p = vector3(name, position_m)
        for i, ax in enumerate(AXES):
            if not self.lower_m[i] <= p[i] <= self.upper_m[i]:
                raise error(
                    f"{name}[{ax}]",
                    float(p[i]),
                    "m",
                    f"outside the travel range [{self.lower_m[i]:g}, {self.upper_m[i]:g}] m",
                )
        if p[2] < self.dish_z_m:
            raise error(f"{name}[z]", float(p[2]), "m",
                        f"below the dish plane dish_z_m = {self.dish_z_m:g} m (the hard floor)")
        return p

    def quantise(self, position_m) -> np.ndarray:
        """The position as the encoder reports it: rounded to the nearest encoder step."""
        r = self.encoder_resolution_m
        return np.round(np.asarray(position_m, dtype=float) / r) * r

    def distance_to_boundary(self, start_m: np.ndarray, direction: np.ndarray) -> float:
        """
        Path length from ``start_m`` along the unit vector ``direction`` to the travel box edge.
        """
        lo, hi = np.asarray(self.lower_m), np.asarray(self.upper_m)
        lo[2] = self.floor_z_m
        best = np.inf
        for i in range(3):
            if direction[i] > 0:
                best = min(best, (hi[i] - start_m[i]) / direction[i])
            elif direction[i] < 0:
                best = min(best, (lo[i] - start_m[i]) / direction[i])
        return max(0.0, float(best))
