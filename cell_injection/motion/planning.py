"""
The injection that deforms the cell least: a planned motion from the standoff to the puncture.

The cell (:mod:`cell_injection.sensing.cell_contact`) breaks where its peak membrane stress
``C1 s(d / r0)`` reaches its strength ``sigma_b(C1)``, with C1 = C1(v, a) of the rate law at the
moment of breakage.  The deformation at puncture is therefore the first d where
``s(d / r0) >= sigma_b(C1) / C1``: with a strength that grows more slowly than C1 (the default,
and the fixed critical stress) a stiffer membrane at that moment breaks earlier.  Eq. (27)
makes C1 grow with the speed and fall with the acceleration (epsilon(a) < 1), so the least
deformation comes from the highest speed at the breakage with no acceleration left, reached
within what the stage and the needle allow:

- the stage's velocity, acceleration and jerk limits (:class:`PlanLimits`);
- the travel from the standoff, where the fast approach leaves the needle at rest, to the cell;
- the end-effector vibration the paper warns about (:class:`VibrationMode`): the needle holder
  is a second-order mode of frequency f and damping ratio zeta driven by the stage
  acceleration, ``x'' + 2 zeta w x' + w^2 x = -a_stage(t)`` (x the tip's deflection relative to
  the stage); its amplitude while the needle is in the cell (from the earliest contact, the
  expected cell top less ``contact_margin_m``, to the puncture) must stay below
  ``max_vibration_m``.

The motion is an S-curve from rest at the standoff (jerk +J for A / J, acceleration A, jerk -J
for A / J) to a cruise speed v_c held through the puncture: three numbers (v_c, A, J) searched
on a grid (the structure follows from the rate law: accelerate as early as the vibration
allows, break at cruise speed).  The two profiles of the paper are members of the family and
are searched the same way: **constant velocity** (the stage's fastest ramp, the largest A and J,
done before the earliest contact, one speed through the contact interval) and **constant
acceleration** (one A from the standoff, the puncture before the speed cap, so the acceleration
enters Eq. (27) at the breakage).  Whether the acceleration of the planned S-curve enters the
rate law is a choice (``acceleration_in_rate_law``; default yes: Eq. (27) read as a law of the
current state); the constant-acceleration profile always does.

Kinematics are exact (piecewise polynomials, evaluated on a time grid of ``time_step_s``); the
vibration is the exact discretisation of the mode for an input linear between samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy import linalg, signal

from ..errors import ParameterError
from ..validation import in_range, non_negative, positive
from .limits import StageLimits

#: the default end-effector mode: a needle holder on a micromanipulator (assumed values; the
#: paper names the vibration, not its parameters)
DEFAULT_MODE_FREQUENCY_HZ = 40.0
DEFAULT_MODE_DAMPING_RATIO = 0.05
DEFAULT_MAX_VIBRATION_M = 0.5e-6
DEFAULT_MAX_JERK_M_S3 = StageLimits.max_jerk_m_s3

KIND_PLANNED = "planned"
KIND_CONSTANT_VELOCITY = "constant velocity"
KIND_CONSTANT_ACCELERATION = "constant acceleration"


@dataclass(frozen=True)
class VibrationMode:
    """The end effector's mode: ``x'' + 2 zeta w x' + w^2 x = -a(t)``, w = 2 pi f."""

    frequency_Hz: float = DEFAULT_MODE_FREQUENCY_HZ
    damping_ratio: float = DEFAULT_MODE_DAMPING_RATIO

    def __post_init__(self):
        positive("frequency_Hz", self.frequency_Hz, "Hz")
        in_range("damping_ratio", self.damping_ratio, 0.0, 1.0, "1", hi_open=True)

    @property
    def omega_rad_s(self) -> float:
        return 2.0 * math.pi * self.frequency_Hz

    def step_response_m(self, time_s, acceleration_m_s2: float) -> np.ndarray:
        """Deflection after a step of the stage acceleration at t = 0, from rest (analytic)."""
        w, z = self.omega_rad_s, self.damping_ratio
        t = np.asarray(time_s, float)
        wd = w * math.sqrt(1.0 - z * z)
        decay = np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1.0 - z * z) * np.sin(wd * t))
        return -acceleration_m_s2 / w ** 2 * (1.0 - decay)

    def response_m(self, acceleration_m_s2, time_step_s: float) -> np.ndarray:
        """
        Deflection at t_k = k dt for an acceleration held at ``acceleration_m_s2[k]`` over
        [t_k, t_k+1) (sample an acceleration at the middle of each step for second-order
        accuracy), from rest at t_0.  Exact for piecewise-constant input (zero-order hold);
        rows of a 2-D input are separate runs.
        """
        dt = positive("time_step_s", time_step_s, "s")
        a = np.asarray(acceleration_m_s2, float)
        b, den = self._discrete(dt)
        return signal.lfilter(b, den, a, axis=-1)

    def _discrete(self, dt):
        """
        (b, a) of the exact zero-order-hold discretisation: x[k+1] = Phi x[k] + Gamma u[k]
        with Phi = exp(A dt) and Gamma from the matrix exponential of [[A, B], [0, 0]] dt.
        """
        w, z = self.omega_rad_s, self.damping_ratio
        M = np.zeros((3, 3))
        M[:2, :2] = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]) * dt
        M[1, 2] = -dt
        E = linalg.expm(M)
        phi, gam = E[:2, :2], E[:2, 2]
        # y = [1, 0] (zI - Phi)^-1 Gamma u; the first row of adj(zI - Phi) is [z - p11, p01]
        b = np.array([0.0, gam[0], -phi[1, 1] * gam[0] + phi[0, 1] * gam[1]])
        return b, np.poly(phi)


@dataclass(frozen=True)
class PlanLimits:
    """
    Velocity, acceleration and jerk limits of the stage (those of a
    :class:`~cell_injection.motion.StageLimits`, :meth:`of_stage`).
    """

    max_velocity_m_s: float = 5e-3
    max_acceleration_m_s2: float = 5e-2
    max_jerk_m_s3: float = DEFAULT_MAX_JERK_M_S3

    def __post_init__(self):
        positive("max_velocity_m_s", self.max_velocity_m_s, "m/s")
        positive("max_acceleration_m_s2", self.max_acceleration_m_s2, "m/s^2")
        positive("max_jerk_m_s3", self.max_jerk_m_s3, "m/s^3")

    @classmethod
    def of_stage(cls, stage_limits, max_jerk_m_s3: Optional[float] = None):
        """The limits of a StageLimits (its jerk limit unless ``max_jerk_m_s3`` is given)."""
        return cls(stage_limits.max_velocity_m_s, stage_limits.max_acceleration_m_s2,
                   stage_limits.max_jerk_m_s3 if max_jerk_m_s3 is None else max_jerk_m_s3)


@dataclass(frozen=True)
class SCurve:
    """
    From rest: jerk +J for A / J, acceleration A, jerk -J for A / J, then cruise at v_c.

    A speed too low for the full acceleration gives a triangle (peak sqrt(v_c J)).
    """

    cruise_velocity_m_s: float
    acceleration_m_s2: float
    jerk_m_s3: float

    @property
    def peak_acceleration_m_s2(self) -> float:
        return min(self.acceleration_m_s2, math.sqrt(self.cruise_velocity_m_s * self.jerk_m_s3))

    @property
    def phases_s(self) -> tuple:
        """(jerk phase, constant-acceleration phase) durations."""
        a = self.peak_acceleration_m_s2
        t1 = a / self.jerk_m_s3
        return t1, max(self.cruise_velocity_m_s / a - t1, 0.0)

    @property
    def ramp_end_s(self) -> float:
        t1, t2 = self.phases_s
        return 2.0 * t1 + t2

    def state(self, time_s):
        """(s [m], v [m/s], a [m/s^2], jerk [m/s^3]) at the times, along the path."""
        return scurve_state(time_s, self.cruise_velocity_m_s, self.acceleration_m_s2,
                            self.jerk_m_s3)

    def rate_along_path(self, travel_m, acceleration_counts: bool = True):
        """
        (speed [m/s], acceleration the rate law sees [m/s^2]) where the profile has covered
        ``travel_m`` (vectorised; beyond the ramp: the cruise).
        """
        x = np.asarray(travel_m, float)
        t_end = self.ramp_end_s
        t = np.linspace(0.0, t_end, 4001)
        s, v, a, _ = self.state(t)
        v_x = np.interp(x, s, v, left=0.0, right=self.cruise_velocity_m_s)
        a_x = np.interp(x, s, a, left=0.0, right=0.0) if acceleration_counts else np.zeros_like(x)
        return v_x, np.clip(a_x, 0.0, None)

    @property
    def ramp_length_m(self) -> float:
        """Path covered by the ramp from rest to the cruise speed."""
        return float(self.state(self.ramp_end_s)[0])

    def knots_s(self) -> tuple:
        """The ramp's phase boundaries (where its jerk changes)."""
        t1, t2 = self.phases_s
        return tuple(sorted({0.0, t1, t1 + t2, 2.0 * t1 + t2}))

    def sampled(self, length_m: float, sample_period_s: float = 1e-3):
        """
        The profile as a sampled trajectory from rest to rest over ``length_m``: the ramp, the
        cruise, and the ramp mirrored in time to brake to rest at the end (the same acceleration
        and jerk).  Samples every ``sample_period_s`` and at every phase boundary, so the stage's
        piecewise cubic through them (:class:`~cell_injection.motion.profiles.SampledPath`) is
        the profile itself.  Returns (times [s], path positions [m], path speeds [m/s]).
        """
        L = positive("length_m", length_m, "m")
        dt = positive("sample_period_s", sample_period_s, "s")
        ramp_s, ramp_t = self.ramp_length_m, self.ramp_end_s
        if 2.0 * ramp_s > L:
            raise ParameterError("length_m", L, "m", f"too short for the ramp to "
                                 f"{self.cruise_velocity_m_s:g} m/s and back: {2 * ramp_s:g} m "
                                 f"are needed")
        brake_t = ramp_t + (L - 2.0 * ramp_s) / self.cruise_velocity_m_s
        total = brake_t + ramp_t
        n = int(math.ceil(total / dt))
        knots = self.knots_s()
        t = np.unique(np.concatenate([np.linspace(0.0, total, n + 1), knots,
                                      [brake_t + (ramp_t - k) for k in knots]]))
        t = t[(t >= 0.0) & (t <= total)]
        # merge samples closer than a thousandth of the period (a knot beside a grid point)
        t = t[np.concatenate([[True], np.diff(t) > 1e-3 * dt])]
        t[-1] = total
        s_up, v_up = self.state(t)[:2]
        s_dn, v_dn = self.state(total - t)[:2]
        braking = t > brake_t
        s = np.where(braking, L - s_dn, s_up)
        v = np.where(braking, v_dn, v_up)
        s[0], v[0], s[-1], v[-1] = 0.0, 0.0, L, 0.0
        return t, s, v


def scurve_state(time_s, cruise_velocity_m_s, acceleration_m_s2, jerk_m_s3):
    """
    :meth:`SCurve.state` broadcast over arrays of profiles (e.g. a column of profiles
    against a row of times).
    """
    t = np.asarray(time_s, float)
    vc = np.asarray(cruise_velocity_m_s, float)
    J = np.asarray(jerk_m_s3, float)
    A = np.minimum(np.asarray(acceleration_m_s2, float), np.sqrt(vc * J))
    t1 = A / J
    t2 = np.maximum(vc / A - t1, 0.0)
    b1, b2, b3 = t1, t1 + t2, 2.0 * t1 + t2
    v1, s1 = 0.5 * J * t1 ** 2, J * t1 ** 3 / 6.0
    v2, s2 = v1 + A * t2, s1 + v1 * t2 + 0.5 * A * t2 ** 2
    v3 = v2 + A * t1 - 0.5 * J * t1 ** 2
    s3 = s2 + v2 * t1 + 0.5 * A * t1 ** 2 - J * t1 ** 3 / 6.0
    p1, p2, p3 = t < b1, t < b2, t < b3
    u1, u2 = t - b1, t - b2
    u3 = t - b3
    s = np.where(p1, J * t ** 3 / 6.0, np.where(
        p2, s1 + v1 * u1 + 0.5 * A * u1 ** 2, np.where(
            p3, s2 + v2 * u2 + 0.5 * A * u2 ** 2 - J * u2 ** 3 / 6.0, s3 + v3 * u3)))
    v = np.where(p1, 0.5 * J * t ** 2, np.where(
        p2, v1 + A * u1, np.where(p3, v2 + A * u2 - 0.5 * J * u2 ** 2, v3)))
    a = np.where(p1, J * t, np.where(p2, A, np.where(p3, A - J * u2, 0.0)))
    j = np.where(p1, J, np.where(p2, 0.0, np.where(p3, -J, 0.0)))
    shape = np.broadcast(t, vc, A, J).shape
    return tuple(np.broadcast_to(x, shape) for x in (s, v, a, j))


@dataclass
class PlannedInjection:
    """One profile and what the model predicts for it (SI units)."""

    kind: str
    profile: Optional[SCurve]
    feasible: bool
    reason: str = ""
    puncture_time_s: float = math.nan
    puncture_deformation_m: float = math.nan
    puncture_force_N: float = math.nan
    puncture_c1_Pa: float = math.nan
    puncture_velocity_m_s: float = math.nan
    puncture_acceleration_m_s2: float = math.nan
    contact_time_s: float = math.nan
    max_vibration_m: float = math.nan       # largest |deflection| from the earliest contact on
    samples: dict = field(default_factory=dict)   # t, s, v, a, jerk, vibration (to the puncture)

    def as_dict(self) -> dict:
        p = self.profile
        out = {"kind": self.kind, "feasible": self.feasible, "reason": self.reason}
        if p is not None:
            t1, t2 = p.phases_s
            out.update(cruise_velocity_mm_s=1e3 * p.cruise_velocity_m_s,
                       acceleration_mm_s2=1e3 * p.peak_acceleration_m_s2,
                       jerk_m_s3=p.jerk_m_s3, jerk_phase_s=t1, acceleration_phase_s=t2,
                       ramp_end_s=p.ramp_end_s)
        if self.feasible:
            out.update(puncture_time_s=self.puncture_time_s,
                       puncture_deformation_um=1e6 * self.puncture_deformation_m,
                       puncture_force_uN=1e6 * self.puncture_force_N,
                       puncture_c1_kPa=1e-3 * self.puncture_c1_Pa,
                       puncture_velocity_mm_s=1e3 * self.puncture_velocity_m_s,
                       puncture_acceleration_mm_s2=1e3 * self.puncture_acceleration_m_s2,
                       contact_time_s=self.contact_time_s,
                       max_vibration_um=1e6 * self.max_vibration_m)
        return out


class InjectionPlanner:
    """
    Plans the injection of one cell (see the module notes).

    ``model``: a :class:`~cell_injection.mechanics.CellModel`; ``criterion``: the cell's
    :class:`~cell_injection.analysis.live.PunctureCriterion`; ``standoff_m``: the travel from the
    standoff (needle at rest) to the expected cell top; ``contact_margin_m``: how much earlier
    the contact may come (e.g. 3 x the cell top's standard deviation).
    """

    def __init__(self, model, criterion, *, limits: PlanLimits = PlanLimits(),
                 mode: VibrationMode = VibrationMode(),
                 max_vibration_m: float = DEFAULT_MAX_VIBRATION_M, standoff_m: float = 100e-6,
                 contact_margin_m: float = 15e-6, acceleration_in_rate_law: bool = True,
                 time_step_s: float = 5e-4):
        from ..analysis.live import rate_law_shape

        self.model, self.criterion = model, criterion
        self.limits, self.mode = limits, mode
        self.max_vibration_m = positive("max_vibration_m", max_vibration_m, "m")
        self.standoff_m = positive("standoff_m", standoff_m, "m")
        self.contact_margin_m = non_negative("contact_margin_m", contact_margin_m, "m")
        if self.contact_margin_m >= self.standoff_m:
            raise ParameterError("contact_margin_m", contact_margin_m, "m",
                                 f"must be smaller than standoff_m = {standoff_m:g} m")
        self.acceleration_in_rate_law = bool(acceleration_in_rate_law)
        self.time_step_s = positive("time_step_s", time_step_s, "s")
        self._c1 = rate_law_shape(model.rate_law)
        mc = model.master_curve
        self._r0 = model.geometry.cell_radius_m
        self._force_scale = model.geometry.membrane_thickness_m * self._r0
        self._phi = mc.force
        self._reach = float(mc.delta_max)
        c1_grid = np.geomspace(1e2, 1e10, 401)
        r = np.asarray(criterion.strength_Pa(c1_grid), float) / c1_grid
        self._stiffer_breaks_earlier = bool(np.all(np.diff(r) <= 0.0))
        # the peak stress / C1 tabulated (monotone on the reach) for the crossing searches
        self._d_tab = np.linspace(0.0, self._reach, 4001)
        self._s_tab = np.maximum.accumulate(np.asarray(criterion.stress_ratio(self._d_tab), float))

    # ------------------------------------------------------------------ profiles
    def _accel_counts(self, kind):
        return self.acceleration_in_rate_law or kind == KIND_CONSTANT_ACCELERATION

    def _batch(self, vc, acc, jerk, kind, keep_samples=False):
        """Evaluate profiles given as equal-length arrays (v_c, A, J); a list of dicts."""
        lim = self.limits
        vc, acc, jerk = (np.atleast_1d(np.asarray(x, float)) for x in (vc, acc, jerk))
        tol = 1 + 1e-9
        within = ((vc <= lim.max_velocity_m_s * tol) & (acc <= lim.max_acceleration_m_s2 * tol)
                  & (jerk <= lim.max_jerk_m_s3 * tol))
        s_c, r0, dt = self.standoff_m, self._r0, self.time_step_s
        peak = np.minimum(acc, np.sqrt(vc * jerk))
        t1 = peak / jerk
        t2 = np.maximum(vc / peak - t1, 0.0)
        ramp_end = 2.0 * t1 + t2
        s_ramp = scurve_state(ramp_end, vc, acc, jerk)[0]
        # the puncture at cruise speed (a stiffer membrane during the ramp only breaks later)
        c1c = self._c1(vc, 0.0)
        d_star = r0 * np.interp(self.criterion.strength_Pa(c1c) / c1c, self._s_tab, self._d_tab,
                                right=np.inf)
        t_star = ramp_end + np.maximum(s_c + np.minimum(d_star, self._reach * r0) - s_ramp,
                                       0.0) / vc
        t_reach = self._time_to(s_c + self._reach * r0, vc, acc, jerk)
        t_end = float(np.max(np.minimum(t_star, t_reach))) + 3.0 * dt
        t = np.arange(0.0, t_end, dt)[None, :]
        col = (slice(None), None)
        s, v, a, _ = scurve_state(t, vc[col], acc[col], jerk[col])
        a_rate = np.clip(a, 0.0, None) if self._accel_counts(kind) else np.zeros_like(a)
        c1 = self._c1(v, a_rate)
        d = s - s_c
        ratio = np.asarray(self.criterion.strength_Pa(c1), float) / c1
        s_d = np.interp(np.clip(d / r0, 0.0, None), self._d_tab, self._s_tab, right=np.inf)
        gap = np.where(d > 0, s_d - ratio, -np.inf)
        hit = gap >= 0.0
        any_hit = hit.any(axis=1)
        k = np.where(any_hit, np.argmax(hit, axis=1), t.size - 1)
        rows = np.arange(vc.size)
        g0 = gap[rows, np.maximum(k - 1, 0)]
        g1 = gap[rows, k]
        u = np.where(np.isfinite(g0), -g0 / np.maximum(g1 - g0, 1e-300), 0.0)
        tp = t[0, np.maximum(k - 1, 0)] + np.clip(u, 0.0, 1.0) * dt
        sp, vp, ap, _ = scurve_state(tp, vc, acc, jerk)
        c1p = self._c1(vp, np.clip(ap, 0.0, None) if self._accel_counts(kind) else 0.0)
        dp = sp - s_c
        fp = c1p * self._force_scale * np.asarray(
            self._phi(np.clip(dp / r0, 0.0, self._reach)), float)
        a_mid = scurve_state(t + 0.5 * dt, vc[col], acc[col], jerk[col])[2]
        x = self.mode.response_m(a_mid, dt)
        in_cell = (s >= s_c - self.contact_margin_m) & (np.arange(t.size)[None, :] <= k[col])
        vib = np.max(np.where(in_cell, np.abs(x), 0.0), axis=1)
        t_early = np.array([np.interp(s_c - self.contact_margin_m, s[i], t[0]) for i in rows])
        t_contact = np.array([np.interp(s_c, s[i], t[0]) for i in rows])
        out = []
        for i in rows:
            r = {"kind": kind, "profile": SCurve(float(vc[i]), float(acc[i]), float(jerk[i])),
                 "feasible": True, "reason": ""}
            if not within[i]:
                r.update(feasible=False, reason="beyond a stage limit")
            elif not any_hit[i] or not np.isfinite(dp[i]):
                r.update(feasible=False, reason="no puncture within the model's reach")
            elif vib[i] > self.max_vibration_m:
                r.update(feasible=False, reason=f"end-effector vibration {1e6 * vib[i]:.3g} um "
                         f"in the cell above {1e6 * self.max_vibration_m:.3g} um")
            elif kind == KIND_CONSTANT_VELOCITY and ramp_end[i] > t_early[i]:
                r.update(feasible=False, reason="the ramp is not over before the earliest contact")
            elif kind == KIND_CONSTANT_ACCELERATION and tp[i] > t1[i] + t2[i]:
                r.update(feasible=False, reason="the speed cap is reached before the puncture")
            if any_hit[i]:
                r.update(puncture_time_s=float(tp[i]), puncture_deformation_m=float(dp[i]),
                         puncture_force_N=float(fp[i]), puncture_c1_Pa=float(c1p[i]),
                         puncture_velocity_m_s=float(vp[i]),
                         puncture_acceleration_m_s2=float(ap[i]),
                         contact_time_s=float(t_contact[i]), max_vibration_m=float(vib[i]))
            if keep_samples:
                n = int(k[i]) + 1
                r["samples"] = {"time_s": t[0, :n], "position_m": s[i, :n],
                                "velocity_m_s": v[i, :n], "acceleration_m_s2": a[i, :n],
                                "vibration_m": x[i, :n]}
            out.append(r)
        return out

    @staticmethod
    def _time_to(distance_m, vc, acc, jerk):
        """When the profiles have covered ``distance_m`` (bisection; s(t) increases)."""
        lo = np.zeros_like(vc)
        hi = np.full_like(vc, 1e-3)
        for _ in range(60):
            short = scurve_state(hi, vc, acc, jerk)[0] < distance_m
            if not short.any():
                break
            hi = np.where(short, 2.0 * hi, hi)
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            short = scurve_state(mid, vc, acc, jerk)[0] < distance_m
            lo, hi = np.where(short, mid, lo), np.where(short, hi, mid)
        return hi

    def cruise_deformation_m(self, vc):
        """Deformation at puncture at the cruise speed ``vc``, no acceleration (inf: none)."""
        c1c = self._c1(np.asarray(vc, float), 0.0)
        return self._r0 * np.interp(self.criterion.strength_Pa(c1c) / c1c, self._s_tab,
                                    self._d_tab, right=np.inf)

    def evaluate(self, profile: SCurve, kind: str = KIND_PLANNED) -> PlannedInjection:
        """Puncture, vibration and limits of one profile (with its samples to the puncture)."""
        r = self._batch(profile.cruise_velocity_m_s, profile.acceleration_m_s2,
                        profile.jerk_m_s3, kind, keep_samples=True)[0]
        return PlannedInjection(**r)

    # ------------------------------------------------------------------ searches
    def best(self, vc, acc, jerk, kind, batch: int = 48) -> PlannedInjection:
        """The feasible profile of least deformation at puncture among (v_c, A, J) arrays."""
        vc, acc, jerk = np.broadcast_arrays(*(np.asarray(x, float) for x in (vc, acc, jerk)))
        order = np.argsort(vc.ravel())[::-1]          # similar horizons in one batch
        vc, acc, jerk = vc.ravel()[order], acc.ravel()[order], jerk.ravel()[order]
        # a profile cannot break before the deformation of its cruise speed when C1 is at most
        # C1(v_c, 0) before the cruise and a stiffer membrane breaks earlier: such profiles
        # are skipped once a better one is known (branch and bound, exact under those two)
        bound = self.cruise_deformation_m(vc) if (kind != KIND_CONSTANT_ACCELERATION
                                                  and self._stiffer_breaks_earlier) else None
        best = None
        for i0 in range(0, vc.size, batch):
            sl = np.arange(i0, min(i0 + batch, vc.size))
            if bound is not None and best is not None:
                sl = sl[bound[sl] <= best["puncture_deformation_m"] * (1.0 + TIE_REL)]
                if not sl.size:
                    continue
            for r in self._batch(vc[sl], acc[sl], jerk[sl], kind):
                if r["feasible"] and (best is None or _better(r, best, kind)):
                    best = r
        if best is None:
            return PlannedInjection(kind, None, False, "no feasible profile on the grid")
        return self.evaluate(best["profile"], kind)

    def velocities(self, n: int):
        return np.geomspace(0.2e-3, self.limits.max_velocity_m_s, n)

    def best_constant_velocity(self, n: int = 48) -> PlannedInjection:
        """
        The stage's fastest ramp (largest acceleration and jerk) to one speed, over before the
        earliest contact.
        """
        lim = self.limits
        return self.best(self.velocities(n), lim.max_acceleration_m_s2, lim.max_jerk_m_s3,
                         KIND_CONSTANT_VELOCITY)

    def best_constant_acceleration(self, n: int = 48) -> PlannedInjection:
        """
        One acceleration from the standoff (the stage's jerk onset), breaking before the speed
        cap (the stage's velocity limit).
        """
        lim = self.limits
        return self.best(lim.max_velocity_m_s, np.geomspace(1e-4, lim.max_acceleration_m_s2, n),
                         lim.max_jerk_m_s3, KIND_CONSTANT_ACCELERATION)

    def plan(self, n_velocity: int = 32, n_acceleration: int = 10,
             n_jerk: int = 6) -> PlannedInjection:
        """
        The S-curve of least deformation at puncture on a (v_c, A, J) grid, refined once
        around the best point; the best constant velocity is a member of the family, so the
        plan is never worse than it.  Of profiles that tie (within ``TIE_REL``), the one whose
        ramp ends longest before the puncture.
        """
        lim = self.limits
        vs = self.velocities(n_velocity)
        accs = np.geomspace(lim.max_acceleration_m_s2 / 50.0, lim.max_acceleration_m_s2,
                            n_acceleration)
        jerks = np.geomspace(lim.max_jerk_m_s3 / 20.0, lim.max_jerk_m_s3, n_jerk)
        V, A, J = np.meshgrid(vs, accs, jerks, indexing="ij")
        best = self.best(V, A, J, KIND_PLANNED)
        cv = self.best_constant_velocity()
        if cv.feasible:
            again = self.evaluate(cv.profile, KIND_PLANNED)
            if again.feasible and (not best.feasible
                                   or _better(vars(again), vars(best), KIND_PLANNED)):
                best = again
        if not best.feasible:
            return best
        p = best.profile
        fv, fa, fj = np.meshgrid(np.geomspace(0.92, 1.08, 9), np.geomspace(0.8, 1.25, 5),
                                 np.geomspace(0.8, 1.25, 5), indexing="ij")
        refined = self.best(np.minimum(p.cruise_velocity_m_s * fv, lim.max_velocity_m_s),
                            np.minimum(p.acceleration_m_s2 * fa, lim.max_acceleration_m_s2),
                            np.minimum(p.jerk_m_s3 * fj, lim.max_jerk_m_s3), KIND_PLANNED)
        if refined.feasible and _better(vars(refined), vars(best), KIND_PLANNED):
            best = refined
        return best


#: deformations at puncture within this share of each other are a tie
TIE_REL = 1e-6


def _margin_s(r) -> float:
    """How long before the puncture the profile's ramp is over (its acceleration died out)."""
    return r["puncture_time_s"] - r["profile"].ramp_end_s


def _better(r, best, kind) -> bool:
    """
    ``r`` deforms the cell less than ``best``; at a tie (many ramps reach the same cruise
    before the puncture) the one whose ramp ends longest before it, so a contact a little
    earlier than expected, or a sample a little late, does not meet the ramp's tail, where the
    acceleration lowers C1 steeply (Eq. (27): by 28 % at 2 mm/s^2 for the zebrafish preset).
    """
    d, d_best = r["puncture_deformation_m"], best["puncture_deformation_m"]
    if d < d_best * (1.0 - TIE_REL):
        return True
    if kind == KIND_CONSTANT_ACCELERATION or d > d_best * (1.0 + TIE_REL):
        return False
    return _margin_s(r) > _margin_s(best) + 1e-12


def write_csv(plan: PlannedInjection, path) -> None:
    """
    The sampled profile to the puncture: time, position along the path, velocity,
    acceleration, end-effector deflection (SI, units in the header).
    """
    s = plan.samples
    data = np.column_stack([s["time_s"], s["position_m"], s["velocity_m_s"],
                            s["acceleration_m_s2"], s["vibration_m"]])
    np.savetxt(path, data, delimiter=",", comments="",
               header="time_s,path_m,velocity_m_s,acceleration_m_s2,vibration_m")


def plot_plans(plans, planner: InjectionPlanner, path) -> None:
    """
    Velocity, acceleration and vibration of the profiles against the travel from the
    standoff, with the contact and each puncture marked.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(6.4, 7.0), sharex=True)
    s_c = 1e6 * planner.standoff_m
    for r in plans:
        if not r.feasible:
            continue
        s = r.samples
        x = 1e6 * s["position_m"]
        label = f"{r.kind}: d_p {1e6 * r.puncture_deformation_m:.1f} um"
        line, = axes[0].plot(x, 1e3 * s["velocity_m_s"], label=label)
        axes[1].plot(x, 1e3 * s["acceleration_m_s2"], color=line.get_color())
        axes[2].plot(x, 1e6 * s["vibration_m"], color=line.get_color())
        for ax in axes:
            ax.axvline(x[-1], color=line.get_color(), ls=":", lw=1)
    for ax in axes:
        ax.axvline(s_c, color="k", ls="--", lw=1)
    for sign in (1, -1):
        axes[2].axhline(sign * 1e6 * planner.max_vibration_m, color="r", lw=0.8)
    axes[0].set_ylabel("velocity [mm/s]")
    axes[1].set_ylabel("acceleration [mm/s^2]")
    axes[2].set_ylabel("tip vibration [um]")
    axes[2].set_xlabel("travel from the standoff [um] (dashed: expected contact, dotted: "
                       "puncture)")
    axes[0].legend(fontsize=8)
    axes[0].set_title("planned injection beside the best constant ones")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
