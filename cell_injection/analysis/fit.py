"""C1 of one injection: least squares of the model force to the measured one between B and C.

Model (paper Section 5.2 with the master curve of the mechanics layer)::

    F_true(t) = C1 * s(t) * h r0 Phi((z_B - z(t)) / r0)      in contact, up to the breakage C
    F_true(t) = F_post + (F_C - F_post) exp(-(t - t_C) / tau)  after it (continuous at C)
    F_meas(t) = LP[F_true](t) + b + noise                      (decay already undone, LP = sensor low-pass)

``s(t)`` is 1 for a constant C1, or ``C1(v(t), a(t)) / C1(v_C, a_C)`` from a rate law (Eq. (27):
C1 follows the instantaneous speed and acceleration, so it changes during a run, and the fitted
C1 is the one at breakage, as the paper's C_{1v,2}).

C1, F_post and b enter linearly (linear least squares for given B, C and tau); the contact
position z_B is found by a bounded 1-D search of the profile residual, the puncture sample and
tau by scans at every z_B.  The standard errors come from the Jacobian in (C1, z_B, F_post, b)
and the residual variance, with the noise correlation of the low-pass taken into account (a
sandwich covariance with the noise covariance sigma_w^2 H H^T of the filter H): ordinary least
squares on low-passed noise would understate them by about sqrt(fs / (2 ENBW)), a factor 5 at
1 kHz and 20 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from scipy import optimize

from .chain import ForwardChain
from .events import Events, detect_events
from .run import Run, RunError

_PHI_STEP = 1e-6


@dataclass(frozen=True)
class CellCurve:
    """The cell as the fit needs it: geometry and the dimensionless master curve Phi(d / r0)."""

    radius_m: float
    thickness_m: float
    tip_radius_m: float
    alpha: float
    phi: Callable                    # delta -> F / (C1 h r0), vectorised
    max_delta: float = math.inf      # reach of the master curve
    source: str = "CellModel"

    def as_dict(self) -> dict:
        return {"radius_m": self.radius_m, "thickness_m": self.thickness_m,
                "tip_radius_m": self.tip_radius_m, "alpha": self.alpha,
                "max_deformation_m": self.max_delta * self.radius_m, "master_curve": self.source}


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


class _Problem:
    """The fit window of one run and the linear least squares for given (z_B, k_C)."""

    def __init__(self, t, z, f, speed, accel, cell: CellCurve, chain: ForwardChain, c1v):
        self.t, self.z, self.f, self.speed, self.accel = t, z, f, speed, accel
        self.cell, self.chain, self.c1v = cell, chain, c1v
        self.n = f.size
        self.ones = np.ones(self.n)

    def shape(self, k_c):
        if self.c1v is None:
            return self.ones
        if not hasattr(self, "_c1_rel"):
            self._c1_rel = np.asarray(self.c1v(self.speed, self.accel), float)
        return self._c1_rel / self._c1_rel[k_c - 1]

    def delta(self, z_b):
        return np.clip((z_b - self.z) / self.cell.radius_m, 0.0, None)

    def g(self, z_b, k_c):
        """Unit-C1 true force [N/Pa] on the window."""
        c = self.cell
        g = c.thickness_m * c.radius_m * np.asarray(c.phi(self.delta(z_b)), dtype=float)
        g = g * self.shape(k_c)
        g[k_c:] = 0.0
        return g

    def dg(self, z_b, k_c):
        c = self.cell
        d = self.delta(z_b)
        dphi = (np.asarray(c.phi(d + _PHI_STEP)) - np.asarray(c.phi(np.clip(d - _PHI_STEP, 0, None)))) / \
            (d + _PHI_STEP - np.clip(d - _PHI_STEP, 0, None))
        out = c.thickness_m * dphi * self.shape(k_c)
        out[d <= 0] = 0.0
        out[k_c:] = 0.0
        return out

    # --- after the puncture -----------------------------------------------------------------
    # The force is continuous at the breakage and relaxes to F_post with a time constant tau:
    # F(i >= k_C) = F_post + (F_k - F_post) exp(-(i - k_C + 1) / tau), F_k the intact model force
    # at k_C (tau = 0: a step).  Continuity ties the drop to C1, so the model cannot bend the
    # end of the rise into the drop; tau is chosen from a short grid.
    def set_tau(self, tau_samples):
        self.tau = float(tau_samples)
        i = np.arange(self.n, dtype=float)
        e = np.exp(-(i + 1.0) / self.tau) if self.tau > 0 else np.zeros(self.n)
        self._exp = self.chain.lowpass(e)
        self._exp_raw = e

    def _shifted(self, resp, k_c):
        col = np.zeros(self.n)
        col[k_c:] = resp[:self.n - k_c]
        return col

    def step_column(self, k_c):
        """Low-passed unit step at sample k_c (a shifted step response: computed once)."""
        if not hasattr(self, "_step"):
            self._step = self.chain.lowpass(self.ones)
        return self._shifted(self._step, k_c)

    def g_at(self, z_b, k_c):
        """Intact unit-C1 force at the last sample before the drop (what the membrane carried)."""
        c = self.cell
        j = min(k_c - 1, self.n - 1)
        d = np.clip((z_b - self.z[j:j + 1]) / c.radius_m, 0.0, None)
        return float(c.thickness_m * c.radius_m * np.asarray(c.phi(d))[0] * self.shape(k_c)[j])

    def columns(self, z_b, k_c):
        e = self._shifted(self._exp, k_c)
        return np.column_stack((self.chain.lowpass(self.g(z_b, k_c)) + self.g_at(z_b, k_c) * e,
                                self.step_column(k_c) - e, self.ones))

    def true_force(self, z_b, k_c, beta):
        """The fitted force before the filter (for figures)."""
        i = np.arange(self.n) - k_c
        e = np.where(i >= 0, self._shifted(self._exp_raw, k_c), 0.0)
        post = np.where(i >= 0, beta[1] * (1.0 - e), 0.0)
        return beta[0] * (self.g(z_b, k_c) + self.g_at(z_b, k_c) * e) + post

    def _lsq(self, X):
        # normal equations scaled to unit diagonal (C1 is in Pa, the other amplitudes in N)
        G = X.T @ X
        scale = np.sqrt(np.diag(G))
        scale[scale == 0] = 1.0
        try:
            beta = np.linalg.solve(G / np.outer(scale, scale), (X.T @ self.f) / scale) / scale
        except np.linalg.LinAlgError:
            beta = np.linalg.lstsq(X, self.f, rcond=None)[0]
        r = self.f - X @ beta
        return float(r @ r), beta, r

    def solve(self, z_b, k_c):
        X = self.columns(z_b, k_c)
        rss, beta, r = self._lsq(X)
        return rss, beta, X, r

    def scan_k(self, z_b, k_values):
        """RSS for every candidate puncture sample at fixed z_B, by updating one filtered column.

        Cutting the true force at k instead of k + 1 removes g_k times the impulse response
        shifted to k (the filter is linear), so the scan costs one filter pass, not one per k.
        The shape's reference speed only rescales the column, which leaves the RSS unchanged.
        """
        ks = sorted(k_values)
        n = self.n
        g_full = self.g(z_b, n)
        h = self.chain.impulse_response(n)
        g_cut = g_full.copy()
        g_cut[ks[-1]:] = 0.0
        y = self.chain.lowpass(g_cut)
        if not hasattr(self, "_step"):
            self._step = self.chain.lowpass(self.ones)
        C = np.zeros((len(ks), 3, n))
        C[:, 2, :] = 1.0
        k = ks[-1]
        for j in range(len(ks) - 1, -1, -1):
            while k > ks[j]:
                k -= 1
                y[k:] -= g_full[k] * h[:n - k]
            kj = ks[j]
            e = self._exp[:n - kj]
            C[j, 0] = y
            C[j, 0, kj:] += g_full[kj - 1] * e
            C[j, 1, kj:] = self._step[:n - kj] - e
        f = self.f
        # batched normal equations of the three columns for every k
        G = np.einsum("kin,kjn->kij", C, C)
        rhs = np.einsum("kin,n->ki", C, f)
        d = np.sqrt(np.einsum("kii->ki", G))
        d[d == 0] = 1.0
        Gs = G / (d[:, :, None] * d[:, None, :])
        try:
            beta = np.linalg.solve(Gs, (rhs / d)[:, :, None])[:, :, 0] / d
        except np.linalg.LinAlgError:
            beta = np.stack([np.linalg.lstsq(Gs[j], rhs[j] / d[j], rcond=None)[0] for j in range(len(ks))]) / d
        rss = float(f @ f) - np.einsum("ij,ij->i", beta, rhs)
        return dict(zip(ks, rss.tolist()))


#: relaxation times of the force after the puncture tried by the fit [s]
POST_PUNCTURE_TAUS_S = (0.0, 0.002, 0.005, 0.012)


def injection_rate(velocity_m_s, acceleration_m_s2):
    """Speed |v| and the rate of change of the speed, clipped at 0, as the rate law takes them."""
    v = np.asarray(velocity_m_s, float)
    a = np.asarray(acceleration_m_s2, float)
    return np.abs(v), np.clip(np.where(v < 0, -a, a), 0.0, None)


def fit_run(run: Run, cell: CellCurve, chain: ForwardChain, c1v: Optional[Callable] = None,
            *, events: Optional[Events] = None, post_taus_s=None, start: Optional["RunFit"] = None) -> RunFit:
    """Fit C1 (and B, C) of one run.

    ``c1v(speed_m_s, acceleration_m_s2)`` gives the shape of C1 over the run (any scale: only
    ratios matter); None: C1 constant.  ``post_taus_s``: relaxation times of the force after
    the puncture to try (default :data:`POST_PUNCTURE_TAUS_S`).  ``start``: an earlier fit of the
    same run (a refit with another C1 shape searches near it, with its relaxation time).
    """
    warnings = list(run.warnings) + list(chain.warnings)
    t_all = run.time_s
    f_all = chain.undo_decay(run.force_N)
    fs = 1.0 / run.sample_period_s
    dts = np.diff(t_all)
    if dts.max() > 1.5 / fs:
        warnings.append(f"gaps in the force record (largest {dts.max():.4g} s against {1 / fs:.4g} s "
                        "sampling): the filter model assumes one sample per period")
    lag = chain.delay_s
    ev = events or detect_events(t_all, f_all, source=run.source, lag_s=lag)

    lag_n = int(math.ceil(lag * fs))
    pre = max(int(0.05 * fs), 10 * lag_n, 20)
    i_b0 = int(np.searchsorted(t_all, ev.contact_time_s))
    i0 = i_b0 - pre
    if i0 < 0:
        warnings.append("the record starts less than the fit lead-in before contact: the fit window is cut")
        i0 = 0
    i1 = min(ev.drop_index + max(5, 2 * lag_n), t_all.size)
    sl = slice(i0, i1)
    speed, accel = injection_rate(run.velocity_m_s[sl], run.acceleration_m_s2[sl])
    prob = _Problem(t_all[sl], run.tip_z_m[sl], f_all[sl], speed, accel, cell, chain, c1v)

    z = prob.z
    k_peak = ev.peak_index - i0
    z_b0 = float(np.interp(ev.contact_time_s, prob.t, z))
    depth0 = max(z_b0 - float(z[k_peak]), 1e-12)
    lo_k = max(k_peak - 3 * lag_n - 3, i_b0 - i0 + 2)
    hi_k = min(ev.drop_index - i0 + 1, prob.n)
    k_range = range(max(lo_k, 2), max(hi_k, lo_k + 1) + 1)

    taus = [t * fs for t in (POST_PUNCTURE_TAUS_S if post_taus_s is None else post_taus_s)]
    if start is not None:
        taus = [start.post_relaxation_s * fs]

    def profile(z_b):
        """Residual minimised over the puncture sample and the post-puncture relaxation."""
        best = (math.inf, None, None)
        for tau in taus:
            prob.set_tau(tau)
            rss = prob.scan_k(z_b, k_range)
            k = min(rss, key=rss.get)
            if rss[k] < best[0]:
                best = (rss[k], k, tau)
        prob.set_tau(best[2])
        return best[0], best[1]

    # z_B: coarse grid of the profile, then Brent's method between the neighbours of the best
    # point; the puncture sample is re-chosen at every z_B (the two trade off: alternating
    # searches stall in the wrong valley when the onset estimate is poor)
    if start is None:
        grid = np.linspace(z_b0 - 0.5 * depth0, z_b0 + 0.5 * depth0, 17)
    else:
        span = min(max(20.0 * start.contact_position_stderr_m, 0.02 * depth0), 0.5 * depth0)
        grid = np.linspace(start.contact_position_m - span, start.contact_position_m + span, 11)
    prof = [profile(zb)[0] for zb in grid]
    prof_c1 = [prob.solve(zb, profile(zb)[1])[1][0] for zb in grid]
    j = int(np.argmin(prof))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    res = optimize.minimize_scalar(lambda zb: profile(zb)[0], bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-6 * depth0})
    z_b = float(res.x)
    k_c = profile(z_b)[1]
    # final polish of z_B at the chosen puncture sample (smooth in z_B there)
    res = optimize.minimize_scalar(lambda zb: prob.solve(zb, k_c)[0],
                                   bounds=(z_b - 0.02 * depth0, z_b + 0.02 * depth0), method="bounded",
                                   options={"xatol": 1e-7 * depth0})
    if res.fun <= prob.solve(z_b, k_c)[0]:
        z_b = float(res.x)

    rss, beta, X, r = prob.solve(z_b, k_c)
    c1, f_post, b = (float(x) for x in beta)
    if not c1 > 0:
        raise RunError(run.source, f"the fit gives a non-positive C1 = {c1:.4g} Pa: the force record "
                                   "does not look like an indentation")
    # Jacobian in (C1, z_B, F_post, b) and the sandwich covariance
    dg_full = prob.dg(z_b, k_c)
    d_col = chain.lowpass(dg_full) + dg_full[k_c - 1] * prob._shifted(prob._exp, k_c)
    J = np.column_stack((X[:, 0], c1 * d_col, X[:, 1], X[:, 2]))
    p = J.shape[1]
    dof = max(prob.n - p, 1)
    s2_out = rss / dof
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    try:
        A_inv = np.linalg.inv(Js.T @ Js)
    except np.linalg.LinAlgError:
        raise RunError(run.source, "singular fit: contact point and C1 cannot be separated in this record") \
            from None
    if chain.has_lowpass:
        extra = chain.memory_samples()
        h = chain.impulse_response(extra + prob.n)
        HtJ = np.column_stack([chain.lowpass_adjoint(Js[:, j], extra) for j in range(p)])
        meat1 = (HtJ.T @ HtJ) / float(h @ h)        # J^T Gamma J for unit marginal noise variance
        # E[rss] = s2 (n - tr(P Gamma1)): correlated noise leaves fewer effective dof than n - p
        s2 = rss / max(prob.n - float(np.trace(A_inv @ meat1)), 1.0)
        cov_s = s2 * (A_inv @ meat1 @ A_inv)
    else:
        s2 = s2_out
        cov_s = s2_out * A_inv
    s2_noise = s2
    cov = cov_s / np.outer(scale, scale)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))

    # derived quantities at breakage (last sample before the drop)
    kc1 = k_c - 1
    g_true = prob.g(z_b, k_c)
    dg = prob.dg(z_b, k_c)
    f_punct = c1 * g_true[kc1]
    grad = np.array([g_true[kc1], c1 * dg[kc1]])
    f_punct_se = float(math.sqrt(max(grad @ cov[:2, :2] @ grad, 0.0)))
    depth = z_b - float(z[kc1])
    v_c = float(speed[kc1])
    # the puncture sample is chosen by a scan, so its uncertainty is not in the Jacobian: the
    # samples whose residual is within one unit of chi-square of the best (the low-passed noise
    # has about 1 / sum(h^2) correlated samples per independent one) bound it
    hh = float(h @ h) if chain.has_lowpass else 1.0
    scan = prob.scan_k(z_b, k_range)
    near = [k for k, v in scan.items() if (v - scan[k_c]) * hh / max(s2_noise, 1e-300) < 1.0] or [k_c]
    k_half = 0.5 * (max(near) - min(near))
    # Profile check of z_B: where the force rises softly the residual is flat along a valley of
    # (z_B, C1) pairs and the linearised errors understate the uncertainty.  The grid points within
    # one unit of chi-square of the best bound z_B and C1; if they span more than the linearised
    # interval, they are what is reported.
    prof = np.asarray(prof)
    near_z = (prof - min(prof.min(), rss)) * hh / max(s2_noise, 1e-300) < 1.0
    if near_z.sum() >= 3:
        zs, cs = grid[near_z], np.asarray(prof_c1)[near_z]
        half_z = 0.5 * float(np.ptp(np.append(zs, z_b)))
        half_c = 0.5 * float(np.ptp(np.append(cs, c1)))
        if half_z > se[1] or half_c > se[0]:
            warnings.append(f"the contact point is poorly determined by the force (profile interval "
                            f"+-{1e6 * half_z:.3g} um): C1 and the deformation carry the profile's "
                            f"uncertainty, not the linearised one")
            se = se.copy()
            se[1] = max(se[1], half_z)
            se[0] = max(se[0], half_c)
    depth_se = float(math.sqrt(se[1] ** 2 + (v_c / fs) ** 2 * (k_half ** 2 + 1.0 / 12.0)))
    in_contact = (z < z_b)
    in_contact[k_c:] = False
    # the acceleration of the pierce: the last third of the contact (an approach at constant
    # speed can take the first part, and what matters is the rate near the breakage)
    idx = np.flatnonzero(in_contact)
    acc = accel[idx[(2 * idx.size) // 3:]]
    acc_mm = 1e3 * float(np.median(acc)) if acc.size else 0.0
    rev = slice(None, None, -1)
    t_b = float(np.interp(z_b, z[:k_c][rev], prob.t[:k_c][rev]))
    if depth / cell.radius_m > cell.max_delta:
        warnings.append(f"deformation at puncture {depth:.4g} m is beyond the master curve's reach "
                        f"{cell.max_delta * cell.radius_m:.4g} m")
    resid = float(math.sqrt(rss / prob.n))
    if ev.noise_N > 0 and resid > 3.0 * ev.noise_N:
        warnings.append(f"fit residual {resid:.3g} N is {resid / ev.noise_N:.1f} times the baseline noise: "
                        "the model does not describe this run well")
    truth = {}
    if run.truth:
        j = i0 + kc1
        for key, name in (("c1_Pa", "true_c1_Pa"), ("true_force_N", "true_puncture_force_N"),
                          ("deformation_m", "true_deformation_m")):
            if key in run.truth:
                truth[name] = float(np.asarray(run.truth[key])[j])
    return RunFit(source=run.source, c1_Pa=c1, c1_stderr_Pa=float(se[0]), contact_position_m=z_b,
                  contact_position_stderr_m=float(se[1]), contact_time_s=t_b, puncture_index=i0 + kc1,
                  puncture_time_s=float(prob.t[kc1]), puncture_force_N=float(f_punct),
                  puncture_force_stderr_N=f_punct_se, puncture_deformation_m=float(depth),
                  puncture_deformation_stderr_m=depth_se, measured_peak_force_N=ev.peak_force_N,
                  uncorrected_deformation_m=ev.uncorrected_deformation_m(t_all, run.tip_z_m),
                  velocity_mm_s=1e3 * v_c, acceleration_mm_s2=acc_mm, post_puncture_force_N=f_post,
                  post_relaxation_s=prob.tau / fs,
                  baseline_N=b, fit_residual_N=resid, noise_N=ev.noise_N, window=(i0, i1),
                  shape="constant" if c1v is None else "rate law C1(v(t), a(t))", events=ev,
                  model_force_N=X @ beta, true_model_force_N=prob.true_force(z_b, k_c, beta),
                  warnings=warnings, truth=truth)
