"""
C1 of one injection: least squares of the model force to the measured one between B and C.

Model (paper Section 5.2 with the master curve of the mechanics layer)::

    F_true(t) = sum_j beta_j W_j(t) h r0 Phi((z_B - z(t)) / r0)   in contact, up to the breakage C
    F_true(t) = F_post + (F_C - F_post) exp(-(t - t_C) / tau)       after it (continuous at C)
    F_meas(t) = LP[F_true](t) + b + noise                           (decay already undone, LP =
    sensor low-pass)

``W`` shapes C1 over the run (Eq. (27): C1 follows the instantaneous speed, and the acceleration
of a constant-acceleration pierce, so it changes during a run; the fitted C1 is the one at
breakage, the paper's C_{1v,2}).  Before any rate law is known: C1 linear in the speed between
the approach and the pierce (or constant); with one: ``C1v(v(t))``, with separate amplitudes
before and during an accelerated pierce (its epsilon(a) is what step 2 identifies).  The speed
and acceleration follow the simulated cell's policy (speed into the cell; the acceleration only
where the logged motion code says constant acceleration).

The amplitudes, F_post and b enter linearly (linear least squares for given B, C and tau); the
contact position z_B is found by a 1-D search of the profile residual over a wide interval (the
force rises as about d^2.5, so the detected onset can come 150 um after the contact), the
puncture sample and tau by scans at every z_B.  The standard errors come from the Jacobian and
the residual variance, with the noise correlation of the low-pass taken into account (a sandwich
covariance with the noise covariance sigma_w^2 H H^T of the filter H: ordinary least squares on
low-passed noise would understate them by about sqrt(fs / (2 ENBW)), a factor 5 at 1 kHz and
20 Hz).  Where the contact point trades off against C1 (small forces against the noise) the
linearised errors understate the uncertainty; the profile likelihood in z_B is then scanned to
one unit of chi-square and its interval is reported instead.  The reported C1 intervals are
profiled over the puncture sample and the post-puncture relaxation time too: a relaxation shorter
than the low-pass looks like a later step, so at 2 mm/s (a contact of some 60 samples) the two
trade off over several samples and, through the force at the breakage, against C1.  An
independent estimate of the contact position (the cell top from the image) can enter as a
Gaussian prior on z_B, weighed in the noise unit of the fit's own residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from scipy import optimize

from .bound import C1Bound, c1_bound
from .chain import ForwardChain
from .events import Events, detect_events
from .run import Run, RunError
from ..motion.profiles import Motion, along_injection

_PHI_STEP = 1e-6


@dataclass(frozen=True)
class CellCurve:
    """The cell as the fit needs it: geometry and the dimensionless master curve Phi(d / r0)."""

    cell_radius_m: float
    membrane_thickness_m: float
    tip_radius_m: float
    alpha: float
    phi: Callable                    # delta -> F / (C1 h r0), vectorised
    max_delta: float = math.inf      # reach of the master curve
    source: str = "CellModel"

    def as_dict(self) -> dict:
        return {"cell_radius_m": self.cell_radius_m,
                "membrane_thickness_m": self.membrane_thickness_m,
                "tip_radius_m": self.tip_radius_m, "alpha": self.alpha,
                "max_deformation_m": self.max_delta * self.cell_radius_m,
                "master_curve": self.source}


@dataclass
class RunFit:
    source: str
    c1_Pa: float
    c1_stderr_Pa: float
    contact_position_m: float
    contact_position_stderr_m: float
    contact_time_s: float
    puncture_index: int              # last sample before the membrane broke
    puncture_time_s: float
    puncture_force_N: float          # fitted true force at breakage (lag-free)
    puncture_force_stderr_N: float
    puncture_deformation_m: float
    puncture_deformation_stderr_m: float
    measured_peak_force_N: float
    uncorrected_deformation_m: float
    velocity_mm_s: float             # speed at breakage
    acceleration_mm_s2: float        # median |a| while in contact
    post_puncture_force_N: float
    post_relaxation_s: float         # time constant of the force after the puncture (0: a step)
    baseline_N: float
    fit_residual_N: float            # rms residual in the fit window
    noise_N: float                   # rms of the baseline noise
    window: tuple                    # (first, last + 1) sample of the fit window
    shape: str                       # "constant" or "C1v(v(t))"
    events: Events
    model_force_N: np.ndarray        # filtered model on the window (for figures)
    true_model_force_N: np.ndarray   # unfiltered model on the window
    warnings: list = field(default_factory=list)
    truth: dict = field(default_factory=dict)
    #: the profile of the residual in z_B: scanned z_m, C1 there, and the chi-square scale
    profile: dict = field(default_factory=dict)
    #: 95 % interval of C1 from the profile likelihood (z_B profiled, C1 exact at each z_B)
    c1_ci95_Pa: tuple = (math.nan, math.nan)
    #: the Cramer-Rao bound on C1 at the fitted parameters (:mod:`.bound`)
    bound: Optional[C1Bound] = None
    #: the Gaussian prior on the contact position used, (z_m, sigma_m), or None
    contact_prior: Optional[tuple] = None


class _Problem:
    """
    The fit window of one run and the linear least squares for given (z_B, k_C).

    The true force in contact is ``sum_j beta_j W_j(t) h r0 Phi(delta(t))``: one amplitude per
    column of C1 weights ``W`` (m x n).  One column is a C1 of fixed shape over the run (constant,
    or the rate law's, normalised at the breakage so that its amplitude IS C1 there); two columns
    let C1 go from one value at the approach speed to another at the pierce speed (the first pass,
    before any rate law is known).  ``c1_at(beta, k_C)`` is C1 at the last intact sample.
    """

    def __init__(self, t, z, f, weights, cell: CellCurve, chain: ForwardChain, normalise: bool):
        self.t, self.z, self.f = t, z, f
        self.w = np.atleast_2d(np.asarray(weights, float))
        self.m = self.w.shape[0]
        self.normalise = normalise
        self.cell, self.chain = cell, chain
        self.n = f.size
        self.ones = np.ones(self.n)

    def weights(self, k_c):
        if self.normalise:
            # a column that carries the breakage is scaled to 1 there; the others are left as they
            # are
            at = self.w[:, k_c - 1:k_c]
            return self.w / np.where(at > 0, at, 1.0)
        return self.w

    def c1_weights(self, k_c):
        """d C1(breakage) / d beta."""
        return self.weights(k_c)[:, k_c - 1]

    def delta(self, z_b):
        return np.clip((z_b - self.z) / self.cell.cell_radius_m, 0.0, None)

    def phi(self, z_b):
        c = self.cell
        return (c.membrane_thickness_m * c.cell_radius_m
                * np.asarray(c.phi(self.delta(z_b)), dtype=float))

    def dphi(self, z_b):
        c = self.cell
        d = self.delta(z_b)
        lo = np.clip(d - _PHI_STEP, 0, None)
        out = (
            c.membrane_thickness_m
            * (np.asarray(c.phi(d + _PHI_STEP)) - np.asarray(c.phi(lo)))
            / (d + _PHI_STEP - lo)
        )
        out[d <= 0] = 0.0
        return out

    def g(self, z_b, k_c):
        """Unit-amplitude true forces [N/Pa] on the window, one row per column."""
        g = self.phi(z_b)[None, :] * self.weights(k_c)
        g[:, k_c:] = 0.0
        return g

    def dg(self, z_b, k_c):
        out = self.dphi(z_b)[None, :] * self.weights(k_c)
        out[:, k_c:] = 0.0
        return out

    # --- after the puncture -----------------------------------------------------------------
    # The force is continuous at the breakage and relaxes to F_post with a time constant tau:
    # F(i >= k_C) = F_post + (F_k - F_post) exp(-(i - k_C + 1) / tau), F_k the intact model force
    # at k_C (tau = 0: a step).  Continuity ties the drop to C1, so the model cannot bend the
    # end of the rise into the drop; tau is chosen from a short grid.
    def set_tau(self, tau_samples):
        self.tau = float(tau_samples)
        if not hasattr(self, "_taus"):
            self._taus = {}
        if self.tau not in self._taus:
            i = np.arange(self.n, dtype=float)
            e = np.exp(-(i + 1.0) / self.tau) if self.tau > 0 else np.zeros(self.n)
            self._taus[self.tau] = (self.chain.lowpass(e), e)
        self._exp, self._exp_raw = self._taus[self.tau]

    def _shifted(self, resp, k_c):
        col = np.zeros(self.n)
        col[k_c:] = resp[:self.n - k_c]
        return col

    def step_column(self, k_c):
        """Low-passed unit step at sample k_c (a shifted step response: computed once)."""
        if not hasattr(self, "_step"):
            self._step = self.chain.lowpass(self.ones)
        return self._shifted(self._step, k_c)

    def columns(self, z_b, k_c):
        e = self._shifted(self._exp, k_c)
        g = self.g(z_b, k_c)
        cols = [self.chain.lowpass(g[j]) + g[j, k_c - 1] * e for j in range(self.m)]
        return np.column_stack(cols + [self.step_column(k_c) - e, self.ones])

    def true_jacobian(self, z_b, k_c, beta):
        """d(model force before the filter) / d(amplitudes, z_B, F_post, b), n x (m + 3)."""
        e = self._shifted(self._exp_raw, k_c)
        g, dg = self.g(z_b, k_c), self.dg(z_b, k_c)
        amp = [g[j] + g[j, k_c - 1] * e for j in range(self.m)]
        dz = sum(beta[j] * (dg[j] + dg[j, k_c - 1] * e) for j in range(self.m))
        step = np.zeros(self.n)
        step[k_c:] = 1.0
        return np.column_stack(amp + [dz, step - e, self.ones])

    def c1_variance(self, X, k_c):
        """cw^T (X^T X + ridge)^-1 cw: the variance of C1 at fixed (z_B, k_C), in RSS units."""
        G = X.T @ X
        if self.ridge is not None:
            G[self.ridge[0], self.ridge[0]] += self.ridge[2]
        a = np.zeros(G.shape[0])
        a[:self.m] = self.c1_weights(k_c)
        scale = np.sqrt(np.diag(G))
        zero = scale == 0
        scale[zero] = 1.0
        Gs = G / np.outer(scale, scale)
        # a column that is zero (e.g. no contact before an accelerated pierce from rest): its
        # amplitude is 0, as in the solve, and it carries no variance
        Gs[zero, zero] = 1.0
        a[zero] = 0.0
        try:
            inv = np.linalg.inv(Gs) / np.outer(scale, scale)
        except np.linalg.LinAlgError:
            return math.inf
        return float(max(a @ inv @ a, 0.0))

    def true_force(self, z_b, k_c, beta):
        """The fitted force before the filter (for figures)."""
        i = np.arange(self.n) - k_c
        e = np.where(i >= 0, self._shifted(self._exp_raw, k_c), 0.0)
        post = np.where(i >= 0, beta[self.m] * (1.0 - e), 0.0)
        g = self.g(z_b, k_c)
        intact = beta[:self.m] @ g
        return intact + float(beta[:self.m] @ g[:, k_c - 1]) * e + post

    #: (column, target, weight): a Gaussian prior on one amplitude, weight in residual units
    ridge = None

    def _lsq(self, X):
        # normal equations scaled to unit diagonal (C1 is in Pa, the other amplitudes in N)
        G = X.T @ X
        rhs = X.T @ self.f
        if self.ridge is not None:
            j, t, w = self.ridge
            G[j, j] += w
            rhs[j] += w * t
        scale = np.sqrt(np.diag(G))
        zero = scale == 0
        scale[zero] = 1.0
        Gs = G / np.outer(scale, scale)
        Gs[zero, zero] = 1.0                          # a column that is zero: amplitude 0
        try:
            beta = np.linalg.solve(Gs, rhs / scale) / scale
        except np.linalg.LinAlgError:
            beta = np.linalg.lstsq(X, self.f, rcond=None)[0]
        r = self.f - X @ beta
        rss = float(r @ r)
        if self.ridge is not None:
            rss += w * (beta[j] - t) ** 2
        return rss, beta, r

    def solve(self, z_b, k_c):
        X = self.columns(z_b, k_c)
        rss, beta, r = self._lsq(X)
        return rss, beta, X, r

    def scan_k(self, z_b, k_values):
        """
        RSS for every candidate puncture sample at fixed z_B, by updating the filtered columns.

        Cutting the true force at k instead of k + 1 removes g_k times the impulse response
        shifted to k (the filter is linear), so the scan costs one filter pass, not one per k.
        A normalisation of the weights at the breakage only rescales a column, which leaves the
        RSS unchanged, so the unnormalised weights are used here.
        """
        ks, G, rhs, extra, d, Gs = self._scan_normal(z_b, k_values)
        f = self.f
        try:
            beta = np.linalg.solve(Gs, (rhs / d)[:, :, None])[:, :, 0] / d
        except np.linalg.LinAlgError:
            beta = (
                np.stack(
                    [np.linalg.lstsq(Gs[j], rhs[j] / d[j], rcond=None)[0] for j in range(len(ks))]
                )
                / d
            )
        rss = float(f @ f) + extra - np.einsum("ij,ij->i", beta, rhs)
        return dict(zip(ks, rss.tolist()))

    def scan_k_c1(self, z_b, k_values):
        """
        For every candidate puncture sample at fixed z_B: the RSS, C1 at the breakage and C1's
        variance at fixed (z_B, k) in RSS units (as :meth:`c1_variance`), as arrays over the
        sorted ``k_values``.
        """
        ks, G, rhs, extra, d, Gs = self._scan_normal(z_b, k_values)
        f = self.f
        scale = d[:, :, None] * d[:, None, :]
        try:
            inv = np.linalg.inv(Gs) / scale
        except np.linalg.LinAlgError:
            inv = np.linalg.pinv(Gs) / scale
        beta = np.einsum("kij,kj->ki", inv, rhs)
        rss = float(f @ f) + extra - np.einsum("ij,ij->i", beta, rhs)
        # d C1(breakage) / d beta: the unnormalised weights at the last intact sample
        a = np.zeros_like(beta)
        a[:, :self.m] = self.w[:, np.asarray(ks) - 1].T
        a[np.einsum("kii->ki", G) == 0] = 0.0
        c1 = np.einsum("ki,ki->k", beta, a)
        q = np.clip(np.einsum("ki,kij,kj->k", a, inv, a), 0.0, None)
        return rss, c1, q

    def _scan_intact(self, z_b, ks):
        """
        The low-passed intact columns for every candidate puncture sample at z_B, (m, n) each:
        independent of the relaxation time, so kept for the next call at the same z_B.

        Cutting the true force at k instead of k + 1 removes g_k times the impulse response
        shifted to k (the filter is linear): one filter pass for all k.
        """
        key = (float(z_b), ks[0], ks[-1], len(ks))
        if getattr(self, "_intact_key", None) == key:
            return self._intact
        n, m = self.n, self.m
        g_full = self.phi(z_b)[None, :] * self.w
        if not hasattr(self, "_h"):
            self._h = self.chain.impulse_response(n)
        h = self._h
        g_cut = g_full.copy()
        g_cut[:, ks[-1]:] = 0.0
        y = np.stack([self.chain.lowpass(g_cut[j]) for j in range(m)])
        Y = np.empty((len(ks), m, n))
        k = ks[-1]
        for j in range(len(ks) - 1, -1, -1):
            while k > ks[j]:
                k -= 1
                y[:, k:] -= g_full[:, k:k + 1] * h[None, :n - k]
            Y[j] = y
        self._intact_key = key
        self._intact = (g_full, Y, g_full[:, np.asarray(ks) - 1].T)
        return self._intact

    def _scan_relaxation(self, ks):
        """
        For every candidate puncture sample k, at the current tau (none of it depends on z_B):
        the low-passed relaxation after a breakage at k (0 before it), (K, n); the columns of
        the post-puncture level and the baseline, (K, 2, n); their block of the normal equations
        and of the right-hand side.
        """
        key = (self.tau, ks[0], ks[-1], len(ks))
        cache = self.__dict__.setdefault("_relax", {})
        if key not in cache:
            n = self.n
            if not hasattr(self, "_step"):
                self._step = self.chain.lowpass(self.ones)
            first = n - np.asarray(ks)
            zeros = np.zeros(n)
            e = np.lib.stride_tricks.sliding_window_view(np.concatenate((zeros, self._exp)),
                                                         n)[first]
            step = np.lib.stride_tricks.sliding_window_view(
                np.concatenate((zeros, self._step)), n)[first]
            tail = np.empty((len(ks), 2, n))
            tail[:, 0] = step - e
            tail[:, 1] = 1.0
            cache[key] = (e, tail, np.einsum("kin,kjn->kij", tail, tail),
                          np.einsum("kin,n->ki", tail, self.f))
        return cache[key]

    def _scan_normal(self, z_b, k_values):
        """
        The batched normal equations of the columns for every candidate puncture sample:
        (ks, G, rhs, extra RSS of the ridge, diagonal scale, G scaled to unit diagonal).
        """
        ks = sorted(k_values)
        m = self.m
        g_full, Y, g_at = self._scan_intact(z_b, ks)
        e, tail, G_tail, rhs_tail = self._scan_relaxation(ks)
        # the amplitudes' columns: the intact force, and after the breakage at each k the
        # relaxation, continuous with the intact force there
        amp = np.multiply(g_at[:, :, None], e[:, None, :])
        amp += Y
        # batched normal equations of the columns (amplitudes, post level, baseline) for every k
        G = np.empty((len(ks), m + 2, m + 2))
        G[:, :m, :m] = np.einsum("kin,kjn->kij", amp, amp)
        G[:, :m, m:] = np.einsum("kin,kjn->kij", amp, tail)
        G[:, m:, :m] = G[:, :m, m:].transpose(0, 2, 1)
        G[:, m:, m:] = G_tail
        rhs = np.concatenate((np.einsum("kin,n->ki", amp, self.f), rhs_tail), axis=1)
        extra = 0.0
        if self.ridge is not None:
            jr, t, w = self.ridge
            G[:, jr, jr] += w
            rhs[:, jr] += w * t
            extra = w * t * t
        d = np.sqrt(np.einsum("kii->ki", G))
        d[d == 0] = 1.0
        Gs = G / (d[:, :, None] * d[:, None, :])
        # a column that is zero for this z_B: amplitude 0
        zero = np.einsum("kii->ki", G) == 0
        if zero.any():
            kk, ii = np.nonzero(zero)
            Gs[kk, ii, ii] = 1.0
        return ks, G, rhs, extra, d, Gs


#: relaxation times of the force after the puncture tried by the fit [s]
POST_PUNCTURE_TAUS_S = (0.0, 0.002, 0.005, 0.012)


#: how far before the detected onset the contact point is searched, in units of the feed from
#: the onset to the peak.  A membrane's force rises as about d^2.5 (the zebrafish master curve),
#: so the first part of the contact is below the noise: with a slow approach (0.1 mm/s) the
#: detected onset of a 200 um deformation comes some 150 um after the true contact.
EARLY_CONTACT_SPAN = 6.0


def injection_rate(velocity_m_s, acceleration_m_s2, motion=None):
    """
    Speed and acceleration as the rate law takes them (the simulated cell's policy).

    Speed into the cell ``max(-v_z, 0)`` (the needle pierces towards -z); acceleration ``-a_z``
    clipped at 0, and, where the stage's motion codes are known, only in a constant-acceleration
    injection (a short ramp to a cruise speed is not an accelerated injection:
    :mod:`cell_injection.sensing.cell_contact`).
    """
    v = np.asarray(velocity_m_s, float)
    a = np.asarray(acceleration_m_s2, float)
    acc = np.clip(along_injection(a), 0.0, None)
    if motion is not None:
        acc = np.where(np.asarray(motion) == Motion.CONSTANT_ACCELERATION, acc, 0.0)
    return np.clip(along_injection(v), 0.0, None), acc


def _first_pass_weights(speed, k_peak, in_reach, accelerating):
    """
    C1 weights when no rate law is known yet.

    A supervisor presses the cell first at its slow approach speed and pierces faster; C1 follows
    the speed (Eq. (27)), so a constant C1 over such a run is the wrong model shape.  Without a
    constant-acceleration pierce: C1 linear in the speed between the approach speed and the speed
    at the peak (two amplitudes), or constant if the speed hardly changes.  With one: a C1 of its
    own before the pierce and one during it (at the start of an accelerated pierce C1 drops by
    epsilon(a), Eq. (27)).
    """
    if accelerating is not None and accelerating[k_peak] and not accelerating.all():
        # (a C1 linear in the speed within the pierce as well is too ill-conditioned to fit here:
        # its two amplitudes cancel; the refit with the identified C1v(v) shapes the pierce)
        pierce = accelerating.astype(float)
        return (
            np.stack((1.0 - pierce, pierce)),
            "first pass: one C1 before, one during the accelerated pierce",
        )
    v_hi = float(speed[k_peak])
    moving = speed[:k_peak + 1][in_reach[:k_peak + 1] & (speed[:k_peak + 1] > 0)]
    v_lo = float(moving.min()) if moving.size else v_hi
    if not v_hi > 0 or v_hi - v_lo < 0.2 * v_hi:
        return np.ones((1, speed.size)), "constant"
    w = np.clip((speed - v_lo) / (v_hi - v_lo), 0.0, 1.0)
    return np.stack((1.0 - w, w)), "first pass: C1 linear in the speed"


def fit_run(run: Run, cell: CellCurve, chain: ForwardChain, c1v: Optional[Callable] = None,
            *, events: Optional[Events] = None, post_taus_s=None, start: Optional["RunFit"] = None,
            contact_prior: Optional[tuple] = None, approach_c1: Optional[tuple] = None) -> RunFit:
    """
    Fit C1 (and B, C) of one run.

    ``c1v(speed_m_s, acceleration_m_s2)`` gives the shape of C1 over the run (any scale: only
    ratios matter); None: no rate law known yet, C1 linear in the speed between the approach and
    the pierce (constant when the speed does not change).  ``post_taus_s``: relaxation times of
    the force after the puncture to try (default :data:`POST_PUNCTURE_TAUS_S`).  ``start``: an
    earlier fit of the same run (a refit with another C1 shape searches near it, with its
    relaxation time).  ``contact_prior = (z_m, sigma_m)``: an independent estimate of the contact
    position (e.g. the cell top measured in the microscope image), a Gaussian prior on z_B.
    ``approach_c1 = (scale, rel_stderr(speed_mm_s))``: with a rate-law shape in absolute units
    (``scale`` Pa per unit of ``c1v``) and the step-1 relative error of C1v at a speed, the C1 of
    the approach before an accelerated pierce is held to C1v(v) within that error (a = 0 there,
    so the law is known; a free amplitude lets the fit explain a late contact by a huge approach
    C1 on the last few um before the pierce).

    The steps, in order (:class:`_RunFitter`): read the record and find its events, check that
    the force drops while the needle moves into the cell, choose the searched contact interval
    and the fit window, set the shape of C1 over the window, the noise scale and the priors,
    locate the contact and the puncture, weigh the priors in the fit's own noise unit and refine
    them, then the covariance, the profile interval (over z_B, the puncture sample and the
    relaxation time), the bound and the derived quantities at the breakage.
    """
    f = _RunFitter(run, cell, chain, c1v, events=events, post_taus_s=post_taus_s, start=start,
                   contact_prior=contact_prior, approach_c1=approach_c1)
    f.read_record()
    f.check_puncture()
    f.choose_window()
    f.set_c1_shape()
    f.set_noise_and_priors()
    z_b, k_c = f.locate_contact()
    z_b, k_c = f.rescale_priors(z_b, k_c)
    return f.result(z_b, k_c)


@dataclass
class _Covariance:
    """The linearised covariance of (amplitudes, z_B, F_post, b) at the best fit."""

    cov: np.ndarray
    s2_noise: float                  # marginal variance of the (low-passed) noise
    hh: float                        # sum(h^2) of the low-pass impulse response (1: none)
    c1_se: float
    zb_se: float


class _RunFitter:
    """
    The state of one run's fit, one method per step of :func:`fit_run` (called in that order).

    Lengths in m, times in s; ``k`` indices count samples of the fit window, ``i`` of the record.
    """

    def __init__(self, run, cell, chain, c1v, *, events, post_taus_s, start, contact_prior,
                 approach_c1):
        self.run, self.cell, self.chain, self.c1v = run, cell, chain, c1v
        self.events, self.post_taus_s, self.start = events, post_taus_s, start
        self.contact_prior, self.approach_c1 = contact_prior, approach_c1

    # --- the record -----------------------------------------------------------------------------
    def read_record(self):
        """The force with the amplifier decay undone, its events and the filter's lag."""
        run, chain = self.run, self.chain
        self.warnings = list(run.warnings) + list(chain.warnings)
        self.t_all = run.time_s
        self.f_all = chain.undo_decay(run.force_N)
        self.fs = fs = 1.0 / run.sample_period_s
        dts = np.diff(self.t_all)
        if dts.max() > 1.5 / fs:
            self.warnings.append(
                f"gaps in the force record (largest {dts.max():.4g} s against {1 / fs:.4g} s "
                "sampling): the filter model assumes one sample per period"
            )
        lag = chain.delay_s
        self.settle = chain.memory_samples(0.01) if chain.has_lowpass else 0
        self.ev = self.events or detect_events(self.t_all, self.f_all, source=run.source,
                                               lag_s=lag, settle_samples=self.settle)
        self.z_all = run.tip_z_m
        self.lag_n = int(math.ceil(lag * fs))

    def check_puncture(self):
        """
        Raise unless the force drops while the needle moves into the cell.

        A membrane breaks while the needle moves into it; a force that falls as the needle slows
        down or is withdrawn (C1 follows the speed, Eq. (27), so a stopping needle unloads the
        cell) is an indentation without a puncture, e.g. a pierce the supervisor aborted.  The
        supervisor stops the needle only after it has seen the drop, so at a real puncture the
        needle still moves at the pierce speed when the (lag-corrected) drop happens.
        """
        run, ev, t_all, lag_n = self.run, self.ev, self.t_all, self.lag_n
        speed_in, _ = injection_rate(run.velocity_m_s, run.acceleration_m_s2)
        j_pk = max(ev.peak_index - lag_n, 0)
        j_dr = min(max(ev.drop_index - lag_n, j_pk), speed_in.size - 1)
        v_pk, v_dr = float(speed_in[j_pk]), float(speed_in[j_dr])
        j_on = min(int(np.searchsorted(t_all, ev.contact_time_s)), j_pk)
        if v_pk <= 0.2 * float(np.max(speed_in[j_on:j_pk + 1])) or v_dr < 0.7 * v_pk:
            raise RunError(
                run.source,
                f"no puncture: the force peaks at {ev.peak_force_N:.4g} N "
                f"(t = {ev.peak_time_s:.4f} s) and falls as the needle slows down or is "
                f"withdrawn ({1e3 * v_pk:.3g} mm/s into the cell at the peak, "
                f"{1e3 * v_dr:.3g} mm/s at the drop), not while it moves into the cell",
            )

    def choose_window(self):
        """
        The interval searched for z_B and the fit window of samples around it.

        From half the detected depth after the onset to well before it (a refit with another C1
        shape searches the whole interval again, plus the earlier fit's neighbourhood: a poor
        first shape can leave the earlier fit in a wrong, narrow valley); a contact prior widens
        it to 3 sigma around the prior's centre.
        """
        run, ev, t_all, z_all, start = self.run, self.ev, self.t_all, self.z_all, self.start
        lag_n = self.lag_n
        pre = max(int(0.05 * self.fs), 10 * lag_n, 20)
        self.z_b0 = z_b0 = float(np.interp(ev.contact_time_s, t_all, z_all))
        self.z_pk = z_pk = float(z_all[ev.peak_index])
        self.depth0 = depth0 = max(z_b0 - z_pk, 1e-12)
        self.z_top = z_top = float(np.max(z_all[:ev.peak_index + 1]))
        z_lo, z_hi = z_b0 - 0.5 * depth0, min(z_b0 + EARLY_CONTACT_SPAN * depth0, z_top)
        if start is not None:
            span = max(20.0 * start.contact_position_stderr_m, 0.02 * depth0)
            z_lo = min(z_lo, start.contact_position_m - span)
            z_hi = min(max(z_hi, start.contact_position_m + span), z_top)
        if self.contact_prior is not None:
            z_pr, s_pr = (float(x) for x in self.contact_prior)
            self.z_pr, self.s_pr = z_pr, s_pr
            if not (math.isfinite(z_pr) and s_pr > 0):
                raise RunError(
                    run.source,
                    f"contact prior ({z_pr} m, {s_pr} m): needs a finite position and "
                    "a positive standard deviation",
                )
            z_lo, z_hi = min(z_lo, z_pr - 3.0 * s_pr), min(max(z_hi, z_pr + 3.0 * s_pr), z_top)
        z_lo = max(z_lo, z_pk + 1e-3 * depth0)
        self.z_lo = z_lo
        self.z_hi = z_hi = max(z_hi, min(z_lo + 0.5 * depth0, z_top))
        above = np.flatnonzero(z_all[:ev.peak_index + 1] > z_hi)
        i0 = (int(above[-1]) + 1 if above.size else 0) - pre
        if i0 < 0:
            if above.size:
                self.warnings.append(
                    "the record starts less than the fit lead-in before contact: "
                    "the fit window is cut"
                )
            i0 = 0
        self.i0, self.i1 = i0, min(ev.drop_index + max(5, 2 * lag_n), t_all.size)
        sl = slice(self.i0, self.i1)
        self.motion = None if run.motion is None else run.motion[sl]
        self.speed, self.accel = injection_rate(run.velocity_m_s[sl], run.acceleration_m_s2[sl],
                                                self.motion)
        self.z = z_all[sl]
        self.k_peak = ev.peak_index - i0
        self.accelerating = (
            None if self.motion is None
            else (np.asarray(self.motion) == Motion.CONSTANT_ACCELERATION)
        )

    # --- the model ------------------------------------------------------------------------------
    def set_c1_shape(self):
        """The C1 weights over the window, the least-squares problem and its search ranges."""
        speed, accel, k_peak, accelerating = self.speed, self.accel, self.k_peak, self.accelerating
        c1v, ev, i0, fs = self.c1v, self.ev, self.i0, self.fs
        if c1v is None:
            weights, shape_name = _first_pass_weights(
                speed, k_peak, self.z < self.z_b0 + 0.5 * self.depth0, accelerating
            )
            normalise = False
        else:
            w = np.asarray(c1v(speed, accel), float)
            if not np.all(np.isfinite(w)) or np.any(w[:k_peak + 1] <= 0):
                raise RunError(
                    self.run.source,
                    "the rate law gives a non-positive or non-finite C1 on this run",
                )
            shape_name, normalise = "rate law C1(v(t), a(t))", True
            weights = w[None, :]
            if accelerating is not None and accelerating[k_peak] and not accelerating.all():
                # a constant-acceleration pierce after an approach: its C1 is epsilon(a) C1v(v),
                # with epsilon constant at constant a; a free amplitude for each part makes the
                # fit of this run depend on the shape of C1v(v) only, not on the step-2 law (what
                # step 2 then identifies is the ratio at the breakage, as the paper's epsilon)
                weights = np.stack((w * ~accelerating, w * accelerating))
                shape_name = (
                    "rate law: C1v(v(t)), separate amplitudes before and during the accelerated "
                    "pierce"
                )
        self.shape_name = shape_name
        sl = slice(self.i0, self.i1)
        self.prob = prob = _Problem(self.t_all[sl], self.z, self.f_all[sl], weights, self.cell,
                                    self.chain, normalise)
        self.m = prob.m
        # the puncture samples scanned, and the relaxation times tried after the puncture
        lag_n = self.lag_n
        i_b0 = int(np.searchsorted(self.t_all, ev.contact_time_s)) - i0
        lo_k = max(k_peak - 3 * lag_n - 3, min(i_b0 + 2, k_peak))
        hi_k = min(ev.drop_index - i0 + 1, prob.n)
        self.k_range = range(max(lo_k, 2), max(hi_k, lo_k + 1) + 1)
        taus = [t * fs for t in
                (POST_PUNCTURE_TAUS_S if self.post_taus_s is None else self.post_taus_s)]
        #: the relaxation times the C1 interval is profiled over (the whole grid, also in a refit)
        self.interval_taus = list(taus)
        if self.start is not None:
            taus = [self.start.post_relaxation_s * fs]
        self.taus = taus

    def set_noise_and_priors(self):
        """
        One unit of chi-square in residual units, and the priors in them.

        The prior enters the residual in its units: one unit of chi-square is sigma^2 / sum(h^2)
        of residual (the low-passed noise of marginal variance sigma^2 has 1 / sum(h^2)
        correlated samples per independent one), sigma from the baseline before the contact.
        With ``approach_c1`` the approach amplitude of an accelerated run gets a Gaussian prior
        (a ridge) at C1v(v).
        """
        chain, prob, speed = self.chain, self.prob, self.speed
        hh_pre = (
            float(np.sum(chain.impulse_response(chain.memory_samples() + 1) ** 2))
            if chain.has_lowpass
            else 1.0
        )
        self.rss_per_chi2 = rss_per_chi2 = (
            max(_pre_contact_noise(self.f_all, self.settle, self.ev), 1e-300) ** 2 / hh_pre
        )
        self.ridge_sigma = None
        approach_c1 = self.approach_c1
        if approach_c1 is not None and self.m == 2 and self.c1v is not None:
            before = (~self.accelerating) & (speed > 0) & (self.z < self.z_hi)
            before[self.k_peak:] = False
            if before.any():
                v_app = float(np.median(speed[before]))
                self.ridge_sigma = ridge_sigma = (
                    float(approach_c1[0]) * max(float(approach_c1[1](1e3 * v_app)), 1e-3)
                )
                prob.ridge = (0, float(approach_c1[0]), rss_per_chi2 / ridge_sigma ** 2)

    def penalty(self, z_b):
        """The contact prior in residual units."""
        if self.contact_prior is None:
            return 0.0
        return self.rss_per_chi2 * ((z_b - self.z_pr) / self.s_pr) ** 2

    def profile(self, z_b):
        """
        Residual (and prior) minimised over the puncture sample and the post-puncture relaxation.
        """
        prob = self.prob
        best = (math.inf, None, None)
        for tau in self.active_taus:
            prob.set_tau(tau)
            rss = prob.scan_k(z_b, self.k_range)
            k = min(rss, key=rss.get)
            if rss[k] < best[0]:
                best = (rss[k], k, tau)
        prob.set_tau(best[2])
        return best[0] + self.penalty(z_b), best[1]

    def c1_of(self, z_b, k_c):
        """
        C1, the true force at the breakage and C1's variance at fixed z_B (RSS units) for the
        best fit at this z_B and puncture sample.
        """
        prob, m = self.prob, self.m
        _, beta, X, _ = prob.solve(z_b, k_c)
        return (float(beta[:m] @ prob.c1_weights(k_c)),
                float(beta[:m] @ prob.g(z_b, k_c)[:, k_c - 1]), prob.c1_variance(X, k_c))

    def nuisance_scan(self, z_b):
        """
        At fixed z_B, every (puncture sample, relaxation time) of the grid: the residual with
        the prior, C1 at the breakage and its variance at fixed (z_B, k, tau) (RSS units).

        The puncture sample and the relaxation time trade off against each other (a relaxation
        shorter than the low-pass looks like a later step) and, through the force at the
        breakage, against C1: the C1 interval is profiled over them as over z_B.
        """
        prob, held = self.prob, self.prob.tau
        out = []
        for tau in self.interval_taus:
            prob.set_tau(tau)
            rss, c1, q = prob.scan_k_c1(z_b, self.k_range)
            out.append((rss + self.penalty(z_b), c1, q))
        prob.set_tau(held)
        return tuple(np.concatenate(x) for x in zip(*out))

    # --- the search -----------------------------------------------------------------------------
    def locate_contact(self):
        """
        (z_B, puncture sample) of the best fit.

        z_B: coarse grid of the profile, then Brent's method between the neighbours of the best
        point (:meth:`refine_contact`); the puncture sample is re-chosen at every z_B (the two
        trade off: alternating searches stall in the wrong valley when the onset estimate is
        poor).  A refit starts from an earlier fit: a coarser grid, plus that fit's
        neighbourhood.  The relaxation time is chosen at the best grid point, held in between.
        """
        prob, start = self.prob, self.start
        z_lo, z_hi = self.z_lo, self.z_hi
        grid = np.linspace(z_lo, z_hi, 31 if start is None else 13)
        if start is not None:
            near = (
                start.contact_position_m
                + np.linspace(-1.0, 1.0, 5) * 2.0 * start.contact_position_stderr_m
            )
            grid = np.unique(np.concatenate((grid, near[(near > z_lo) & (near < z_hi)])))
        self.active_taus = list(self.taus)
        prof, tau_at = [], []
        for zb in grid:
            prof.append(self.profile(zb)[0])
            tau_at.append(prob.tau)
        j = int(np.argmin(prof))
        # the relaxation time hardly trades off with z_B: chosen at the best grid point, then held
        prob.set_tau(tau_at[j])
        self.active_taus = [prob.tau]
        self.bracket = (grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)])
        return self.refine_contact()

    def refine_contact(self):
        """
        Brent's method for z_B within :attr:`bracket` at the held relaxation time, the
        relaxation time chosen again at the best z_B (every one of the grid), then a final polish
        of z_B at the chosen puncture sample (smooth in z_B there).
        """
        prob, depth0, profile, penalty = self.prob, self.depth0, self.profile, self.penalty
        z_lo, z_hi, z_top = self.z_lo, self.z_hi, self.z_top
        lo, hi = self.bracket
        res = optimize.minimize_scalar(lambda zb: profile(zb)[0], bounds=(lo, hi),
                                       method="bounded", options={"xatol": 1e-6 * depth0})
        z_b = float(res.x)
        self.active_taus = list(self.taus)
        k_c = profile(z_b)[1]
        self.active_taus = [prob.tau]
        res = optimize.minimize_scalar(
            lambda zb: prob.solve(zb, k_c)[0] + penalty(zb),
            bounds=(z_b - 0.02 * depth0, z_b + 0.02 * depth0),
            method="bounded",
            options={"xatol": 1e-7 * depth0},
        )
        if res.fun <= prob.solve(z_b, k_c)[0] + penalty(z_b):
            z_b = float(res.x)
        if z_b >= z_hi - 1e-3 * (z_hi - z_lo) and z_hi < z_top:
            self.warnings.append(
                "the best contact point is at the early end of the searched interval: "
                "the contact may be earlier still"
            )
        return z_b, k_c

    def rescale_priors(self, z_b, k_c):
        """
        The priors weighed in the noise unit of the fit itself, then the contact refined again.

        The search weighs the priors with the noise of the record before the contact
        (:func:`_pre_contact_noise`: the soft start of the contact is in it, and a few
        correlation times of noise); the errors and the profile use the noise of the fit's own
        residual.  Two units would weigh the prior by their ratio (1.1-1.6 on simulated slow
        runs): too narrow an interval whenever the prior is off.  The unit of the residual at
        the first optimum is taken for both, and z_B refined within the same bracket.
        """
        if self.contact_prior is None and self.ridge_sigma is None:
            return z_b, k_c
        prob, m = self.prob, self.m
        rss, beta, X, _ = prob.solve(z_b, k_c)
        J, _ = self.jacobian(z_b, k_c, beta, X)
        a_c1 = np.concatenate((prob.c1_weights(k_c), np.zeros(J.shape[1] - m)))
        lin = self.covariance(J, rss, a_c1)
        self.rss_per_chi2 = max(lin.s2_noise, 1e-300) / lin.hh
        if self.ridge_sigma is not None:
            prob.ridge = prob.ridge[:2] + (self.rss_per_chi2 / self.ridge_sigma ** 2,)
        warned = list(self.warnings)
        out = self.refine_contact()
        self.warnings = warned + [w for w in self.warnings[len(warned):] if w not in warned]
        return out

    # --- the errors -----------------------------------------------------------------------------
    def jacobian(self, z_b, k_c, beta, X):
        """d(filtered model) / d(amplitudes, z_B, F_post, b) at the best fit, n x (m + 3)."""
        prob, m, chain = self.prob, self.m, self.chain
        dg_full = prob.dg(z_b, k_c)
        e_sh = prob._shifted(prob._exp, k_c)
        d_col = sum(
            beta[j] * (chain.lowpass(dg_full[j]) + dg_full[j, k_c - 1] * e_sh) for j in range(m)
        )
        return np.column_stack([X[:, :m], d_col, X[:, m], X[:, m + 1]]), dg_full

    def covariance(self, J, rss, a_c1):
        """
        The sandwich covariance of the parameters, with the priors' information added.

        A C1 shape that vanishes wherever the needle touches the cell (e.g. the approach part of
        a run whose whole contact is at one speed or one acceleration) carries no information:
        its amplitude is fixed at 0 (zero variance) instead of making the fit singular.  The
        noise is the low-passed white noise (covariance sigma_w^2 H H^T); correlated noise leaves
        fewer effective degrees of freedom than n - p: E[rss] = s2 (n - tr(P Gamma1)).
        """
        prob, m, chain = self.prob, self.m, self.chain
        p = J.shape[1]
        dof = max(prob.n - p, 1)
        s2_out = rss / dof
        scale = np.linalg.norm(J, axis=0)
        dead = scale == 0
        scale[dead] = 1.0
        Js = J / scale
        try:
            A_inv = np.linalg.inv(Js.T @ Js + np.diag(dead.astype(float)))
        except np.linalg.LinAlgError:
            raise RunError(
                self.run.source,
                "singular fit: contact point and C1 cannot be separated in this record",
            ) from None
        A_inv[dead, :] = A_inv[:, dead] = 0.0
        if chain.has_lowpass:
            extra = chain.memory_samples()
            h = chain.impulse_response(extra + prob.n)
            HtJ = np.column_stack([chain.lowpass_adjoint(Js[:, j], extra) for j in range(p)])
            meat1 = (HtJ.T @ HtJ) / float(h @ h)    # J^T Gamma J for unit marginal noise variance
            s2 = rss / max(prob.n - float(np.trace(A_inv @ meat1)), 1.0)
            cov_s = s2 * (A_inv @ meat1 @ A_inv)
            hh = float(h @ h)
        else:
            s2, hh = s2_out, 1.0
            cov_s = s2_out * A_inv
        cov = cov_s / np.outer(scale, scale)
        if self.contact_prior is not None:
            # the prior's information on z_B added to the data's (a rank-one update)
            cz = cov[:, m].copy()
            cov = cov - np.outer(cz, cz) / (cz[m] + self.s_pr ** 2)
        if self.ridge_sigma is not None:
            c0 = cov[:, 0].copy()
            cov = cov - np.outer(c0, c0) / (c0[0] + self.ridge_sigma ** 2)
        return _Covariance(cov, s2, hh, float(math.sqrt(max(a_c1 @ cov @ a_c1, 0.0))),
                           float(math.sqrt(max(cov[m, m], 0.0))))

    def puncture_spread(self, z_b, k_c, dchi):
        """
        Half the spread of the puncture samples within one unit of chi-square of the best.

        The puncture sample is chosen by a scan, so its uncertainty is not in the Jacobian (the
        low-passed noise has about 1 / sum(h^2) correlated samples per independent one).
        """
        scan = self.prob.scan_k(z_b, self.k_range)
        near = [k for k, v in scan.items() if (v - scan[k_c]) * dchi < 1.0] or [k_c]
        return 0.5 * (max(near) - min(near))

    def profile_interval(self, z_b, rss, zb_se, dchi, c1):
        """
        The profile likelihood in z_B, its C1 ranges (68 % and 95 %) and the figure's data.

        Where the force rises softly the residual is flat along a valley of (z_B, C1) pairs, and
        the linearised errors can understate the uncertainty.  The profile (every other
        parameter, the puncture sample included, re-fitted at each z_B) is scanned out to where
        it rises by the 95 % level of chi-square; if its 68 % interval is wider than the
        linearised one, it is what is reported, for z_B, C1 and the deformation.  The profile's
        C1 range is asymmetric (C1 grows steeply as the contact moves towards the puncture): it
        is reported beside the symmetric standard error.
        """
        prof = _profile_interval(self.profile, self.c1_of, z_b, rss + self.penalty(z_b), zb_se,
                                 dchi, self.z_top, self.z_pk + 1e-3 * self.depth0,
                                 nuisance=self.nuisance_scan)
        c_range = prof["c1_68"]
        profile_info = {"z_m": prof["z"], "c1_Pa": prof["c1"], "delta_chi2": prof["d"],
                        "c1_interval_Pa": (min(c_range[0], c1), max(c_range[1], c1))}
        c1_ci95 = (min(prof["c1_95"][0], c1), max(prof["c1_95"][1], c1))
        return prof, profile_info, c1_ci95

    def result(self, z_b, k_c) -> RunFit:
        """The fit at (z_B, k_C): C1 and its errors, the bound, the quantities at breakage."""
        run, prob, m, cell = self.run, self.prob, self.m, self.cell
        ev, fs, z, i0 = self.ev, self.fs, self.z, self.i0
        warnings = self.warnings
        rss, beta, X, r = prob.solve(z_b, k_c)
        cw = prob.c1_weights(k_c)
        c1 = float(beta[:m] @ cw)
        f_post, b = float(beta[m]), float(beta[m + 1])
        if not c1 > 0:
            raise RunError(
                run.source,
                f"the fit gives a non-positive C1 = {c1:.4g} Pa: the force record "
                "does not look like an indentation",
            )
        J, dg_full = self.jacobian(z_b, k_c, beta, X)
        p = J.shape[1]
        a_c1 = np.concatenate((cw, np.zeros(p - m)))
        lin = self.covariance(J, rss, a_c1)
        cov, s2_noise, c1_se, zb_se = lin.cov, lin.s2_noise, lin.c1_se, lin.zb_se

        # derived quantities at breakage (last sample before the drop)
        kc1 = k_c - 1
        g_true = prob.g(z_b, k_c)
        f_punct = float(beta[:m] @ g_true[:, kc1])
        depth = z_b - float(z[kc1])
        v_c = float(self.speed[kc1])
        hh = lin.hh
        dchi = hh / max(s2_noise, 1e-300)
        k_half = self.puncture_spread(z_b, k_c, dchi)
        prof, profile_info, c1_ci95 = self.profile_interval(z_b, rss, zb_se, dchi, c1)
        half_z, half_c, half_f = prof["half_z"], prof["half_c"], prof["half_f"]
        # the bound at the fitted parameters; the noise level (white, before the filter) from
        # the residual
        jac = prob.true_jacobian(z_b, k_c, beta)
        ridge_sigma = self.ridge_sigma
        extra = [(0, 1.0 / ridge_sigma ** 2)] if ridge_sigma is not None else None
        bound = c1_bound(jac, a_c1, math.sqrt(s2_noise / hh), contact_column=m,
                         prior_sigma_m=self.s_pr if self.contact_prior is not None else None,
                         extra_information=extra, c1_Pa=c1)
        if half_z > zb_se or half_c > c1_se:
            warnings.append(
                f"the contact point is poorly determined by the force (profile interval "
                f"+-{1e6 * half_z:.3g} um against +-{1e6 * zb_se:.3g} um linearised): C1 and the "
                f"deformation carry the profile's uncertainty"
            )
            zb_se = max(zb_se, half_z)
            c1_se = max(c1_se, half_c)
        grad = np.zeros(p)
        grad[:m] = g_true[:, kc1]
        grad[m] = float(beta[:m] @ dg_full[:, kc1])
        f_punct_se = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
        if zb_se > math.sqrt(max(cov[m, m], 0.0)):
            f_punct_se = max(f_punct_se, half_f)
        depth_se = float(math.sqrt(zb_se ** 2 + (v_c / fs) ** 2 * (k_half ** 2 + 1.0 / 12.0)))
        in_contact = (z < z_b)
        in_contact[k_c:] = False
        # the acceleration of the pierce at the breakage (an approach at constant speed can take
        # most of the contact; Eq. (27) is evaluated at the rate when the membrane breaks)
        idx = np.flatnonzero(in_contact)
        acc = self.accel[idx[-5:]]
        acc_mm = 1e3 * float(np.median(acc)) if acc.size else 0.0
        rev = slice(None, None, -1)
        t_b = float(np.interp(z_b, z[:k_c][rev], prob.t[:k_c][rev]))
        if depth / cell.cell_radius_m > cell.max_delta:
            warnings.append(
                f"deformation at puncture {depth:.4g} m is beyond the master curve's reach "
                f"{cell.max_delta * cell.cell_radius_m:.4g} m"
            )
        resid = float(math.sqrt(rss / prob.n))
        if ev.noise_N > 0 and resid > 3.0 * ev.noise_N:
            warnings.append(
                f"fit residual {resid:.3g} N is {resid / ev.noise_N:.1f} times the baseline "
                "noise: the model does not describe this run well"
            )
        truth = _truth_at(run, i0 + kc1)
        return RunFit(
            source=run.source, c1_Pa=c1, c1_stderr_Pa=c1_se, contact_position_m=z_b,
            contact_position_stderr_m=zb_se, contact_time_s=t_b, puncture_index=i0 + kc1,
            puncture_time_s=float(prob.t[kc1]), puncture_force_N=f_punct,
            puncture_force_stderr_N=f_punct_se, puncture_deformation_m=float(depth),
            puncture_deformation_stderr_m=depth_se, measured_peak_force_N=ev.peak_force_N,
            uncorrected_deformation_m=ev.uncorrected_deformation_m(self.t_all, run.tip_z_m),
            velocity_mm_s=1e3 * v_c, acceleration_mm_s2=acc_mm, post_puncture_force_N=f_post,
            post_relaxation_s=prob.tau / fs, baseline_N=b, fit_residual_N=resid,
            noise_N=ev.noise_N, window=(i0, self.i1), shape=self.shape_name, events=ev,
            model_force_N=X @ beta, true_model_force_N=prob.true_force(z_b, k_c, beta),
            warnings=warnings, truth=truth, profile=profile_info, c1_ci95_Pa=c1_ci95,
            bound=bound,
            contact_prior=(self.z_pr, self.s_pr) if self.contact_prior is not None else None)


def _truth_at(run, j) -> dict:
    """A simulated run's own truth at record sample ``j`` (for reports; the fit never reads it)."""
    truth = {}
    if run.truth:
        for key, name in (("c1_Pa", "true_c1_Pa"), ("true_force_N", "true_puncture_force_N"),
                          ("deformation_m", "true_deformation_m")):
            if key in run.truth:
                truth[name] = float(np.asarray(run.truth[key])[j])
    return truth


def _pre_contact_noise(force, settle, ev):
    """
    Noise of the (low-passed) force before the rise: all samples from the settled filter to the
    threshold crossing, less a quadratic trend (the soft start of the contact).  The baseline of
    :func:`detect_events` is too short for this in a record that starts shortly before contact:
    its few correlation times give a noise estimate that is often 2 times too small.
    """
    seg = np.asarray(force[settle:ev.threshold_index], float)
    if seg.size < 30:
        return ev.noise_N
    x = np.arange(seg.size, dtype=float)
    trend = np.polyval(np.polyfit(x, seg, 2), x)
    return float(np.std(seg - trend))


#: delta chi-square of a 95 % interval of one parameter
CHI2_95 = 3.841458820694124


def _profile_interval(profile, c1_of, z_b, rss_min, se_lin, dchi, z_top, z_bottom, max_steps=14,
                      nuisance=None):
    """
    The profile likelihood in z_B out to the 95 % level on either side, and what it implies.

    Steps out from the best z_B in multiples of the linearised error (doubling when the profile
    stays flat), interpolates the crossing of the 95 % level and evaluates the profile there.
    At each scanned z_B the residual is exactly quadratic in C1 (the amplitudes enter linearly),
    so the profile of C1 itself is ``min over z_B of d(z_B) + (C1 - C1(z_B))^2 / q(z_B)``
    (chi-square units): the C1 interval at a level L is the union over the scanned z_B of
    ``C1(z_B) +- sqrt((L - d(z_B)) q(z_B))``.  C1 is far from linear in z_B (it grows steeply as
    the contact moves towards the puncture), hence asymmetric intervals.  Returns the scanned
    points (z, C1, delta chi-square), the 68 % half-widths of z_B, C1 and the breakage force, and
    the C1 intervals at 68 % and 95 %.

    ``nuisance(z)``: (residual, C1, variance) arrays over the other discrete parameters at z (the
    puncture sample and the relaxation time); the C1 intervals are then the union over them too,
    the profile of C1 over every parameter, not only z_B.
    """
    step0 = max(se_lin, 1e-9)

    def point(zz, k=None):
        rss, kk = profile(zz) if k is None else (None, k)
        d = 0.0 if rss is None else max((rss - rss_min) * dchi, 0.0)
        c, f, q = c1_of(zz, kk)
        return (d, c, f, q / dchi)

    pts = {z_b: point(z_b, profile(z_b)[1])}
    ends = {}
    for sign in (-1.0, 1.0):
        prev_z, prev_d = z_b, 0.0
        step, found = step0, {}
        for _ in range(max_steps):
            zz = prev_z + sign * step
            if (sign > 0 and zz > z_top) or (sign < 0 and zz < z_bottom):
                break
            pts[zz] = point(zz)
            d = pts[zz][0]
            for level in (1.0, CHI2_95):
                if level not in found and d >= level:
                    frac = (level - prev_d) / max(d - prev_d, 1e-300)
                    found[level] = prev_z + sign * frac * abs(zz - prev_z)
            if CHI2_95 in found:
                break
            prev_z, prev_d = zz, max(d, prev_d)
            step *= 2.0 if d < 0.25 * CHI2_95 else 1.0
        for level in (1.0, CHI2_95):
            end = found.get(level, prev_z)
            if end not in pts:
                pts[end] = point(end)
            ends[(sign, level)] = end
    zs = sorted(pts)
    arr = np.array([pts[zz] for zz in zs])            # d, C1, F_C, q (chi-square units)
    cand = arr[:, [0, 1, 3]]
    if nuisance is not None:
        more = []
        for zz in zs:
            rss, c, q = nuisance(zz)
            more.append(np.column_stack((np.clip((rss - rss_min) * dchi, 0.0, None), c,
                                         q / dchi)))
        cand = np.concatenate([cand] + more)

    def c1_interval(level):
        ok = cand[:, 0] < level
        if not ok.any():
            return float(arr[:, 1].min()), float(arr[:, 1].max())
        w = np.sqrt(np.clip(level - cand[ok, 0], 0.0, None) * cand[ok, 2])
        return float(np.min(cand[ok, 1] - w)), float(np.max(cand[ok, 1] + w))

    half_z = 0.5 * abs(ends[(1.0, 1.0)] - ends[(-1.0, 1.0)])
    inside = arr[arr[:, 0] <= 1.0 + 1e-9][:, 1:3]
    half_f = 0.5 * float(np.ptp(inside[:, 1])) if len(inside) > 1 else 0.0
    c68 = c1_interval(1.0 + 1e-9)
    return {"z": np.array(zs), "c1": arr[:, 1], "d": arr[:, 0], "half_z": half_z,
            "half_c": 0.5 * (c68[1] - c68[0]), "half_f": half_f, "c1_68": c68,
            "c1_95": c1_interval(CHI2_95)}
