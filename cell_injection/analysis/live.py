"""
Live estimate during the pierce: C1, the contact point and the coming puncture, from the
force record so far.

The model, sensor chain and estimator are those of the offline fit (:mod:`.fit`), restricted to
what exists before the puncture::

    F_meas(t) = LP[C1 W(t) / W(t_now) h r0 Phi((z_B - z(t)) / r0)](t) + b + noise

(``W`` the shape of C1 over the run from the rate law, normalised at the latest sample, so the
amplitude is C1 now; the amplifier decay undone exactly, the model low-passed like the sensor).
For a given contact position z_B the amplitude and the baseline b enter linearly, so the
residual of every candidate z_B on a fixed grid is kept as running sums (the low-pass runs on
with its state, one filter pass over the new samples only): an update costs O(grid x new
samples), whatever the record's length.  The estimate is the profile likelihood over z_B, as
offline: the best grid point (refined by a parabola), and 95 % intervals for z_B, C1 and
everything derived from them as the range over the (z_B, C1) region within chi-square 3.84 of
the best (at each z_B the residual is exactly quadratic in C1).  One unit of chi-square is
``sigma_w^2`` of residual, the white noise before the low-pass (:mod:`.bound`), estimated from
the residual.  A Gaussian prior on the cell top (the microscope) adds its term.

The puncture follows from the puncture criterion of the simulated cell
(:class:`PunctureCriterion`: the peak membrane stress ``C1 s(d / r0)`` reaches the membrane's
strength ``sigma_b(C1)``), along the rest of the motion extrapolated from the latest sample (a
constant velocity, or the constant acceleration of a constant-acceleration pierce up to its
speed cap), with C1 following the rate law's shape: the first deformation where
``s(d / r0) >= sigma_b(C1) / C1``.

Before the record says anything (no force above the noise, the contact not bracketed, the
deformation at puncture not determined to ``max_rel_halfwidth``) the estimate carries a status
and no numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from scipy import signal

from ..errors import ParameterError
from ..validation import positive
from .chain import ForwardChain
from ..motion.profiles import Motion
from .fit import CHI2_95, CellCurve, injection_rate

#: statuses of a :class:`LiveEstimate`
STATUS_OK = "ok"
STATUS_NO_CONTACT = "no contact yet"
STATUS_UNDETERMINED = "not determined yet"

#: the record must favour a contact over "no contact yet" by this much chi-square (5 sigma)
CONTACT_EVIDENCE_CHI2 = 25.0


@dataclass(frozen=True)
class PunctureCriterion:
    """
    The membrane breaks where its peak stress ``C1 stress_ratio(d / r0)`` reaches
    ``strength_Pa(C1)``; both callables are vectorised.
    """

    stress_ratio: Callable           # delta -> max stress / C1
    strength_Pa: Callable            # C1 [Pa] -> strength [Pa]
    max_delta: float

    @classmethod
    def of_cell(cls, cell) -> "PunctureCriterion":
        """
        The criterion of a :class:`~cell_injection.sensing.cell_contact.SimulatedCell` (its
        model's master curve and its ``strength_Pa``; a cell without one has the fixed
        ``critical_stress_Pa``).
        """
        mc = cell.model.master_curve
        strength = getattr(cell, "strength_Pa", None)
        if strength is None:
            sigma = float(cell.critical_stress_Pa)
            return cls(mc.max_stress, lambda c1: np.full(np.shape(c1), sigma), mc.delta_max)
        # tabulated on a log grid of C1 (the cell's function is scalar)
        grid = np.logspace(2.0, 10.0, 801)
        table = np.log(np.array([strength(float(c)) for c in grid]))

        def strength_Pa(c1):
            return np.exp(np.interp(np.log(np.asarray(c1, float)), np.log(grid), table))
        return cls(mc.max_stress, strength_Pa, mc.delta_max)


def rate_law_shape(rate_law) -> Callable:
    """
    C1 [Pa] (speed [m/s], acceleration [m/s^2]) of a mechanics rate law, vectorised; None: a
    constant shape (ones).
    """
    if not hasattr(rate_law, "k0"):                  # a constant C1
        value = 1.0 if rate_law is None else float(rate_law.c1_value_Pa)
        return lambda speed, accel: np.full(np.broadcast(speed, accel).shape, value)
    r = rate_law

    def shape(speed_m_s, accel_m_s2):
        v = 1e3 * np.asarray(speed_m_s, float)
        a = 1e3 * np.asarray(accel_m_s2, float)
        return 1e6 * (r.k0 + r.k1 * v + r.k2 * v * v) * (r.g0 + 1.0 / (r.g1 + r.g2 * a))
    return shape


@dataclass
class LiveEstimate:
    """The estimate after ``samples`` force samples.  Numbers only when ``status == "ok"``."""

    status: str
    time_s: float
    samples: int
    message: str = ""
    c1_Pa: Optional[float] = None
    c1_ci95_Pa: Optional[tuple] = None
    contact_position_m: Optional[float] = None
    contact_ci95_m: Optional[tuple] = None
    deformation_m: Optional[float] = None            # now (tip below the estimated contact)
    puncture_deformation_m: Optional[float] = None
    puncture_deformation_ci95_m: Optional[tuple] = None
    puncture_force_N: Optional[float] = None
    puncture_force_ci95_N: Optional[tuple] = None
    puncture_position_m: Optional[float] = None      # tip z at the predicted puncture
    puncture_position_ci95_m: Optional[tuple] = None
    puncture_probability: Optional[float] = None     # that the tip has passed the puncture
    noise_white_N: Optional[float] = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    def as_dict(self) -> dict:
        keys = ("status", "time_s", "samples", "message", "c1_Pa", "c1_ci95_Pa",
                "contact_position_m", "contact_ci95_m", "deformation_m",
                "puncture_deformation_m", "puncture_deformation_ci95_m", "puncture_force_N",
                "puncture_force_ci95_N", "puncture_position_m", "puncture_position_ci95_m",
                "puncture_probability", "noise_white_N")
        return {k: getattr(self, k) for k in keys}


def passed_probability(tip_z_m: float, z_m: float, low_m: float, high_m: float) -> float:
    """
    The probability that the tip at ``tip_z_m`` has passed the puncture position (moving towards
    -z), the position being estimated at ``z_m`` with the 95 % interval ``[low_m, high_m]``: a
    split normal, each side's deviation its half of the interval over 1.96.
    """
    gap = z_m - tip_z_m                       # > 0: the tip is below the estimate
    half = (z_m - low_m) if gap > 0 else (high_m - z_m)
    if not half > 0:
        return 1.0 if gap > 0 else 0.0 if gap < 0 else 0.5
    return float(0.5 * math.erfc(-gap / (half / 1.959963984540054) / math.sqrt(2.0)))


class LiveEstimator:
    """
    Incremental estimate of one pierce (see the module notes).

    - ``cell``: the fit's :class:`~cell_injection.analysis.fit.CellCurve`; ``chain``: its
      :class:`~cell_injection.analysis.chain.ForwardChain` (the low-pass must be known);
    - ``criterion``: a :class:`PunctureCriterion`; ``c1_shape(speed_m_s, accel_m_s2)``: the
      shape of C1 over the run (:func:`rate_law_shape`; None: constant);
    - the contact is searched on a grid from ``z_top_m`` down to ``z_bottom_m`` every
      ``grid_step_m`` (z in the stage frame, the needle pierces towards -z);
    - ``contact_prior = (z_m, sigma_m)``: the cell top seen in the microscope (Gaussian);
    - ``max_velocity_m_s``: the speed cap of a constant-acceleration pierce (for the forecast);
    - ``planned_rate(tip_z_m) -> (speed_m_s, acceleration_m_s2)``: the rest of a planned
      motion (speed into the cell and the acceleration the rate law sees, vectorised), used
      by the forecast instead of extrapolating the latest sample;
    - ``max_rel_halfwidth``: the puncture counts as determined when half the 95 % interval of
      its deformation is below this share of it.
    """

    def __init__(self, cell: CellCurve, chain: ForwardChain, criterion: PunctureCriterion, *,
                 z_top_m: float, z_bottom_m: float, grid_step_m: float = 1e-6,
                 c1_shape: Optional[Callable] = None, contact_prior: Optional[tuple] = None,
                 max_velocity_m_s: float = math.inf, max_rel_halfwidth: float = 0.5,
                 planned_rate: Optional[Callable] = None):
        if not chain.has_lowpass:
            raise ParameterError("lowpass_cutoff_Hz", None, "Hz",
                                 "the live estimate needs the sensor's low-pass")
        ba = chain.lowpass_coefficients
        if ba is None:
            raise ParameterError("lowpass_order", chain.spec.lowpass_order, "1",
                                 "the live estimate needs a Butterworth low-pass of order <= 4")
        positive("grid_step_m", grid_step_m, "m")
        if not z_top_m > z_bottom_m:
            raise ParameterError("z_bottom_m", z_bottom_m, "m",
                                 f"must lie below z_top_m = {z_top_m:g} m")
        if contact_prior is not None:
            z_p, s_p = (float(x) for x in contact_prior)
            if not (math.isfinite(z_p) and s_p > 0):
                raise ParameterError("contact_prior", contact_prior, "m",
                                     "needs a finite position and a positive standard deviation")
            contact_prior = (z_p, s_p)
        self.cell, self.chain, self.criterion = cell, chain, criterion
        self.c1_shape = c1_shape or rate_law_shape(None)
        self.contact_prior = contact_prior
        self.max_velocity_m_s = float(max_velocity_m_s)
        self.planned_rate = planned_rate
        self.max_rel_halfwidth = positive("max_rel_halfwidth", max_rel_halfwidth, "1")
        n = int(math.floor((z_top_m - z_bottom_m) / grid_step_m)) + 1
        self.grid_m = z_top_m - grid_step_m * np.arange(n)
        self._b, self._a = ba
        self._zi = np.zeros((n, max(len(self._a), len(self._b)) - 1))
        self._syy = np.zeros(n)
        self._sy = np.zeros(n)
        self._syf = np.zeros(n)
        self._n = 0
        self._sf = self._sff = 0.0
        self._hh = float(np.sum(chain.impulse_response(chain.memory_samples() + 1) ** 2))
        tau = chain.spec.amplifier_time_constant_s
        self._tau = None if tau is None or tau == math.inf else float(tau)
        self._fs = chain.spec.sample_rate_Hz
        self._integral = 0.0
        self._prev_v = 0.0
        self._last = None                            # (t, z, speed, accel, motion, W)
        self._z_min = math.inf                       # the lowest tip z fed so far
        self._scale = cell.membrane_thickness_m * cell.cell_radius_m
        # the stress ratio tabulated for the forecast (monotone on the reach)
        self._d_tab = np.linspace(0.0, criterion.max_delta, 2001)
        self._s_tab = np.maximum.accumulate(np.asarray(criterion.stress_ratio(self._d_tab), float))

    # ------------------------------------------------------------------ data
    def add(self, time_s, tip_z_m, velocity_m_s, acceleration_m_s2, force_N, motion=None):
        """
        New samples (arrays of equal length; velocity and acceleration are the stage's z
        components, negative while piercing; ``motion``: the stage's motion codes).
        """
        t = np.atleast_1d(np.asarray(time_s, float))
        z = np.atleast_1d(np.asarray(tip_z_m, float))
        f = np.atleast_1d(np.asarray(force_N, float))
        if not (t.size == z.size == f.size) or t.size == 0:
            raise ParameterError("force_N", f.size, "samples",
                                 f"must match time_s ({t.size}) and tip_z_m ({z.size}), > 0")
        mo = None if motion is None else np.atleast_1d(np.asarray(motion))
        speed, accel = injection_rate(np.atleast_1d(velocity_m_s),
                                      np.atleast_1d(acceleration_m_s2), mo)
        speed = np.broadcast_to(speed, t.shape)
        accel = np.broadcast_to(accel, t.shape)
        f = self._undo_decay(f)
        w = np.asarray(self.c1_shape(speed, accel), float)
        # only the candidate contacts the tip has been below so far: the others (a prefix of
        # the descending grid is reached) have had a zero model, filter state and sums
        self._z_min = min(self._z_min, float(z.min()))
        k = int(np.searchsorted(-self.grid_m, -self._z_min))
        if k > 0:
            delta = np.clip((self.grid_m[:k, None] - z[None, :]) / self.cell.cell_radius_m,
                            0.0, None)
            g = self._scale * np.asarray(self.cell.phi(delta), float) * w[None, :]
            g[delta <= 0.0] = 0.0
            y, self._zi[:k] = signal.lfilter(self._b, self._a, g, axis=1, zi=self._zi[:k])
            self._syy[:k] += np.einsum("ij,ij->i", y, y)
            self._sy[:k] += y.sum(axis=1)
            self._syf[:k] += y @ f
        self._n += f.size
        self._sf += float(f.sum())
        self._sff += float(f @ f)
        self._last = (float(t[-1]), float(z[-1]), float(speed[-1]), float(accel[-1]),
                      int(mo[-1]) if mo is not None else 0, float(w[-1]))

    def _undo_decay(self, f):
        if self._tau is None:
            return f
        prev = np.concatenate(([self._prev_v], f[:-1]))
        integral = self._integral + np.cumsum(0.5 * (f + prev)) / self._fs
        self._integral, self._prev_v = float(integral[-1]), float(f[-1])
        return f + integral / self._tau

    # ------------------------------------------------------------------ estimate
    def estimate(self) -> LiveEstimate:
        if self._last is None or self._n < 10:
            return LiveEstimate(STATUS_NO_CONTACT, math.nan, self._n, "too few samples")
        t_now, z_now, v_now, a_now, motion, w_now = self._last
        n = float(self._n)
        det = self._syy * n - self._sy ** 2
        contact = det > 1e-12 * np.maximum(self._syy * n, 1e-300)
        safe = np.where(contact, det, 1.0)
        beta = np.where(contact, (self._syf * n - self._sy * self._sf) / safe, 0.0)
        b0 = np.where(contact, (self._syy * self._sf - self._sy * self._syf) / safe, self._sf / n)
        rss = self._sff - beta * self._syf - b0 * self._sf
        rss_nc = self._sff - self._sf ** 2 / n
        rss = np.where(contact, rss, rss_nc)
        ok = contact & (beta > 0)
        rss_min = float(min(rss[ok].min(), rss_nc)) if ok.any() else rss_nc
        s2w = max(rss_min / max(n - 2.0, 1.0), 1e-300) / self._hh
        chi = (rss - rss_min) / s2w
        chi_nc = (rss_nc - rss_min) / s2w
        if self.contact_prior is not None:
            z_p, s_p = self.contact_prior
            prior = ((self.grid_m - z_p) / s_p) ** 2
            chi = chi + prior
            chi_nc = chi_nc + float(np.min(prior[~contact])) if (~contact).any() else chi_nc
        chi = np.where(ok, chi, np.inf)
        base = dict(time_s=t_now, samples=self._n, noise_white_N=math.sqrt(s2w))
        if not ok.any() or chi_nc - chi.min() < CONTACT_EVIDENCE_CHI2:
            return LiveEstimate(STATUS_NO_CONTACT, message="the force does not show a contact yet",
                                **base)
        j = int(np.argmin(chi))
        d = chi - chi[j]
        inside = d < CHI2_95
        idx = np.flatnonzero(inside)
        if idx[0] == 0 or not ok[idx[-1] + 1 if idx[-1] + 1 < ok.size else idx[-1]]:
            return LiveEstimate(STATUS_UNDETERMINED, message="the contact point is not bracketed "
                                "by the record yet", **base)
        # C1 now [Pa] and its variance at each z_B (the amplitude is C1 at W = 1)
        c1 = beta * w_now
        var = np.where(ok, s2w * n / safe, np.inf) * w_now ** 2
        half = np.sqrt(np.clip(CHI2_95 - d[idx], 0.0, None) * var[idx])
        c_lo, c_hi = float(np.min(c1[idx] - half)), float(np.max(c1[idx] + half))
        z_hat, c_hat = self._refine(j, chi, c1)
        z_lo, z_hi = self._crossings(j, d)
        # the forecast over the region: both ends of the C1 range at each z_B, and the best point
        zz = np.concatenate(([z_hat], self.grid_m[idx], self.grid_m[idx]))
        cc = np.concatenate(([c_hat], c1[idx] - half, c1[idx] + half))
        keep = cc > 0
        dp, fp, zp = self._forecast(zz[keep], cc[keep])
        if not (c_lo > 0 and keep[0] and np.isfinite(dp).all()):
            return LiveEstimate(STATUS_UNDETERMINED, message=f"the puncture is not determined yet "
                                f"(C1 95 % interval {c_lo:.3g} to {c_hi:.3g} Pa reaches states "
                                "that do not puncture within the model's reach)", **base)
        d_lo, d_hi = float(dp.min()), float(dp.max())
        if 0.5 * (d_hi - d_lo) > self.max_rel_halfwidth * float(dp[0]):
            return LiveEstimate(STATUS_UNDETERMINED, message=f"the puncture is not determined yet "
                                f"(deformation at puncture {1e6 * d_lo:.4g} to {1e6 * d_hi:.4g} "
                                "um)", **base)
        return LiveEstimate(STATUS_OK, c1_Pa=c_hat, c1_ci95_Pa=(c_lo, c_hi),
                            contact_position_m=z_hat, contact_ci95_m=(z_lo, z_hi),
                            deformation_m=max(z_hat - z_now, 0.0),
                            puncture_deformation_m=float(dp[0]),
                            puncture_deformation_ci95_m=(d_lo, d_hi),
                            puncture_force_N=float(fp[0]),
                            puncture_force_ci95_N=(float(fp.min()), float(fp.max())),
                            puncture_position_m=float(zp[0]),
                            puncture_position_ci95_m=(float(zp.min()), float(zp.max())),
                            puncture_probability=passed_probability(z_now, float(zp[0]),
                                                                    float(zp.min()),
                                                                    float(zp.max())),
                            **base)

    def _refine(self, j, chi, c1):
        """Parabola through the best grid point and its neighbours: z_B and C1 between them."""
        g = self.grid_m
        if 0 < j < g.size - 1 and np.isfinite(chi[j - 1]) and np.isfinite(chi[j + 1]):
            den = chi[j - 1] - 2.0 * chi[j] + chi[j + 1]
            if den > 0:
                u = float(np.clip(0.5 * (chi[j - 1] - chi[j + 1]) / den, -0.5, 0.5))
                k = j + (1 if u > 0 else -1)
                return (float(g[j] + u * (g[1] - g[0])),
                        float(c1[j] + abs(u) * (c1[k] - c1[j])))
        return float(g[j]), float(c1[j])

    def _crossings(self, j, d):
        """z_B where the profile crosses the 95 % level on either side of the best point."""
        g = self.grid_m
        out = []
        for step in (1, -1):
            k = j
            while 0 <= k + step < g.size and d[k + step] < CHI2_95:
                k += step
            if 0 <= k + step < g.size and np.isfinite(d[k + step]):
                u = (CHI2_95 - d[k]) / max(d[k + step] - d[k], 1e-300)
                out.append(float(g[k] + u * (g[k + step] - g[k])))
            else:
                out.append(float(g[k]))
        return min(out), max(out)

    def _forecast(self, z_b, c1_now):
        """Deformation, force and tip z at the puncture for each (z_B, C1 now) pair."""
        t_now, z_now, v_now, a_now, motion, w_now = self._last
        r0 = self.cell.cell_radius_m
        d_now = z_b - z_now
        accelerating = motion == Motion.CONSTANT_ACCELERATION and a_now > 0
        if not accelerating and self.planned_rate is None:
            ratio = self.criterion.strength_Pa(c1_now) / c1_now
            delta = np.interp(ratio, self._s_tab, self._d_tab, right=np.inf)
            delta = np.where(ratio > self._s_tab[-1], np.inf, delta)
            dp = delta * r0
            c1_p = c1_now
        else:
            # the rest of the pierce on a grid of travel u below the tip
            u = np.linspace(0.0, self.criterion.max_delta * r0, 801)
            if self.planned_rate is not None:
                v, a = (np.asarray(x, float) for x in self.planned_rate(z_now - u))
            else:
                v = np.sqrt(v_now ** 2 + 2.0 * a_now * u)
                a = np.where(v < self.max_velocity_m_s, a_now, 0.0)
                v = np.minimum(v, self.max_velocity_m_s)
            w = np.asarray(self.c1_shape(v, a), float) / w_now
            c1 = c1_now[:, None] * w[None, :]
            dd = (d_now[:, None] + u[None, :]) / r0
            s = np.interp(dd, self._d_tab, self._s_tab, right=np.inf)
            gap = s - self.criterion.strength_Pa(c1) / c1
            hit = gap >= 0.0
            first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
            dp = np.full(z_b.shape, np.inf)
            c1_p = np.full(z_b.shape, np.nan)
            for i in np.flatnonzero(first >= 0):
                k = first[i]
                if k == 0:
                    frac = 0.0
                else:
                    g0, g1 = gap[i, k - 1], gap[i, k]
                    frac = (k - 1) + (-g0) / max(g1 - g0, 1e-300)
                uu = float(np.interp(frac, np.arange(u.size), u))
                dp[i] = d_now[i] + uu
                c1_p[i] = c1_now[i] * float(np.interp(uu, u, w))
        fp = np.where(np.isfinite(dp), c1_p * self._scale
                      * np.asarray(self.cell.phi(np.where(np.isfinite(dp), dp, 0.0) / r0)), np.nan)
        return dp, fp, z_b - dp
