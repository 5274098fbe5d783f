"""The paper's two-step identification of the rate law, Eq. (27) (Section 5.2, Fig. 10).

Step 1, constant-velocity runs: ``C1v(v) = k2 v^2 + k1 v + k0`` by weighted linear least squares of
the runs' C1 (MPa) against their speed (mm/s), weights 1 / stderr^2.

Step 2, accelerated runs: ``epsilon = C1_acc / C1v(v at breakage)``, then
``epsilon(a) = g0 + 1 / (g1 + g2 a)`` by nonlinear least squares (scipy.optimize.least_squares),
with the full covariance of the epsilons (each shares the uncertainty of the step-1 polynomial,
so their errors are correlated; they are whitened before the fit).

What step 1 can identify is C1 at zero acceleration, C1v(v) * epsilon(0); the paper's own numbers
have g0 + 1/g1 = 1.0012, i.e. epsilon(0) = 1.  By default step 2 therefore holds
``epsilon(0) = g0 + 1/g1 = 1`` (two free parameters, g0 follows); ``anchor_zero=False`` fits all three.

Intervals: 95 %, from the covariance scaled by the reduced chi-square when it exceeds 1 (extra
scatter the per-run errors do not explain widens them), with Student-t quantiles when scaled.
A fit that cannot be posed (fewer distinct speeds or accelerations than free parameters, a
singular normal matrix or Jacobian, non-convergence) is returned with status "ill-posed" or
"failed" and the reason, never forced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

OK, ILL_POSED, FAILED = "ok", "ill-posed", "failed"
_COND_MAX = 1e12


@dataclass
class ParameterFit:
    name: str
    status: str
    reason: str = ""
    parameters: tuple = ()
    values: dict = field(default_factory=dict)
    stderr: dict = field(default_factory=dict)
    ci95: dict = field(default_factory=dict)
    covariance: np.ndarray = None
    n_points: int = 0
    n_distinct: int = 0
    dof: int = 0
    chi2_reduced: float = float("nan")
    units: str = ""
    notes: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == OK

    def as_dict(self) -> dict:
        out = {"status": self.status, "reason": self.reason, "units": self.units,
               "n_points": self.n_points, "n_distinct": self.n_distinct, "dof": self.dof,
               "chi2_reduced": _num(self.chi2_reduced), "notes": list(self.notes)}
        if self.ok:
            out["values"] = {k: float(v) for k, v in self.values.items()}
            out["stderr"] = {k: float(v) for k, v in self.stderr.items()}
            out["ci95"] = {k: [float(a), float(b)] for k, (a, b) in self.ci95.items()}
        return out


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _distinct(x, rel=1e-3):
    x = np.sort(np.asarray(x, dtype=float))
    if x.size == 0:
        return 0
    tol = rel * max(float(np.max(np.abs(x))), 1e-12)
    return int(1 + np.count_nonzero(np.diff(x) > tol))


def _intervals(names, values, cov, chi2, dof):
    scaled = dof > 0 and chi2 / dof > 1.0
    cov = cov * (chi2 / dof) if scaled else cov
    q = float(stats.t.ppf(0.975, dof)) if scaled else float(stats.norm.ppf(0.975))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return cov, {n: float(s) for n, s in zip(names, se)}, \
        {n: (float(v - q * s), float(v + q * s)) for n, v, s in zip(names, values, se)}, scaled


def fit_c1v(velocity_mm_s, c1_MPa, stderr_MPa) -> ParameterFit:
    """Step 1: k0, k1, k2 (C1 in MPa, v in mm/s)."""
    v = np.asarray(velocity_mm_s, float)
    y = np.asarray(c1_MPa, float)
    se = np.asarray(stderr_MPa, float)
    names = ("k0", "k1", "k2")
    res = ParameterFit("k", ILL_POSED, parameters=names, n_points=int(v.size), n_distinct=_distinct(v),
                       units="C1v in MPa, v in mm/s")
    if res.n_distinct < 3:
        res.reason = (f"{res.n_distinct} distinct constant speeds for 3 parameters (k0, k1, k2): "
                      "run injections at 3 or more speeds")
        return res
    if np.any(~(se > 0)):
        res.reason = "a run has no positive standard error of C1: weights undefined"
        return res
    w = 1.0 / se**2
    X = np.column_stack((np.ones_like(v), v, v * v))
    A = X.T @ (w[:, None] * X)
    if np.linalg.cond(A) > _COND_MAX:
        res.reason = "singular normal matrix: the speeds do not determine a quadratic"
        return res
    cov = np.linalg.inv(A)
    beta = cov @ (X.T @ (w * y))
    r = y - X @ beta
    chi2 = float(np.sum(w * r * r))
    dof = v.size - 3
    cov, se_p, ci, scaled = _intervals(names, beta, cov, chi2, dof)
    res.status, res.values, res.stderr, res.ci95, res.covariance = OK, dict(zip(names, beta)), se_p, ci, cov
    res.dof, res.chi2_reduced = dof, (chi2 / dof if dof > 0 else float("nan"))
    if dof == 0:
        res.notes.append("as many runs as parameters: no scatter left to check the per-run errors")
    if scaled:
        res.notes.append("intervals scaled by the reduced chi-square (scatter beyond the per-run errors)")
    return res


def c1v_MPa(kfit: ParameterFit, velocity_mm_s):
    v = np.asarray(velocity_mm_s, float)
    k = kfit.values
    return k["k0"] + k["k1"] * v + k["k2"] * v * v


def c1v_stderr_MPa(kfit: ParameterFit, velocity_mm_s):
    v = np.atleast_1d(np.asarray(velocity_mm_s, float))
    X = np.column_stack((np.ones_like(v), v, v * v))
    return np.sqrt(np.einsum("ij,jk,ik->i", X, kfit.covariance, X))


def reduction_coefficients(kfit: ParameterFit, velocity_mm_s, c1_MPa, stderr_MPa):
    """epsilon_i = C1_i / C1v(v_i) and their covariance (run errors + the shared step-1 error)."""
    v = np.asarray(velocity_mm_s, float)
    c1 = np.asarray(c1_MPa, float)
    base = c1v_MPa(kfit, v)
    eps = c1 / base
    X = np.column_stack((np.ones_like(v), v, v * v))
    G = -(eps / base)[:, None] * X
    cov = np.diag((np.asarray(stderr_MPa, float) / base) ** 2) + G @ kfit.covariance @ G.T
    return eps, cov


def epsilon_model(a, g0, g1, g2):
    return g0 + 1.0 / (g1 + g2 * np.asarray(a, float))


def fit_epsilon(acceleration_mm_s2, epsilon, covariance, *, anchor_zero: bool = True) -> ParameterFit:
    """Step 2: g0, g1, g2 of epsilon(a) = g0 + 1 / (g1 + g2 a)."""
    a = np.asarray(acceleration_mm_s2, float)
    e = np.asarray(epsilon, float)
    cov = np.atleast_2d(np.asarray(covariance, float))
    names = ("g0", "g1", "g2")
    free = 2 if anchor_zero else 3
    res = ParameterFit("g", ILL_POSED, parameters=names, n_points=int(a.size), n_distinct=_distinct(a),
                       units="epsilon dimensionless, a in mm/s^2")
    if anchor_zero:
        res.notes.append("epsilon(0) = g0 + 1/g1 = 1 held (the constant-velocity law defines C1 at a = 0)")
    if a.size == 0:
        res.reason = "no accelerated runs: g0, g1, g2 cannot be identified"
        return res
    if res.n_distinct < free:
        res.reason = (f"{res.n_distinct} distinct accelerations for {free} free parameters: "
                      f"run injections at {free} or more accelerations")
        return res
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        res.status, res.reason = FAILED, "covariance of epsilon is not positive definite"
        return res

    def full(p):
        if anchor_zero:
            g1, g2 = p
            return np.array([1.0 - 1.0 / g1, g1, g2])
        return np.asarray(p, float)

    def resid(p):
        return np.linalg.solve(L, epsilon_model(a, *full(p)) - e)

    # start: g0 a little below the smallest epsilon, then 1/(eps - g0) is linear in a
    g0s = float(np.min(e)) - 0.5 * float(np.ptp(e) + 1e-3)
    if anchor_zero:
        g0s = min(g0s, 1.0 - 1e-3)
    inv = 1.0 / np.clip(e - g0s, 1e-9, None)
    g2s, g1s = np.polyfit(a, inv, 1) if _distinct(a) >= 2 else (0.0, float(inv.mean()))
    if anchor_zero:
        g1s = 1.0 / (1.0 - g0s)
        g2s = float(np.median((inv - g1s) / np.where(a > 0, a, np.inf)))
    p0 = [max(g1s, 1e-3), g2s] if anchor_zero else [g0s, max(g1s, 1e-3), g2s]
    lo = [1e-9, -np.inf] if anchor_zero else [-np.inf, 1e-9, -np.inf]
    try:
        sol = optimize.least_squares(resid, p0, bounds=(lo, np.inf), x_scale="jac", method="trf",
                                     xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    except (ValueError, FloatingPointError) as exc:
        res.status, res.reason = FAILED, f"least squares failed: {exc}"
        return res
    if not sol.success:
        res.status, res.reason = FAILED, f"least squares did not converge: {sol.message}"
        return res
    J = sol.jac
    JTJ = J.T @ J
    if np.linalg.matrix_rank(J) < J.shape[1] or np.linalg.cond(JTJ) > _COND_MAX:
        res.reason = "singular Jacobian: the accelerations do not determine the parameters"
        return res
    cov_p = np.linalg.inv(JTJ)
    chi2 = float(2.0 * sol.cost)
    dof = a.size - free
    p = sol.x
    if anchor_zero:
        g1, g2 = p
        T = np.array([[1.0 / g1**2, 0.0], [1.0, 0.0], [0.0, 1.0]])    # d(g0, g1, g2) / d(g1, g2)
        cov_full = T @ cov_p @ T.T
    else:
        cov_full = cov_p
    values = full(p)
    if dof > 0 and chi2 / dof > 1.0:
        cov_full = cov_full * (chi2 / dof)
        q = float(stats.t.ppf(0.975, dof))
        res.notes.append("intervals scaled by the reduced chi-square (scatter beyond the per-run errors)")
    else:
        q = float(stats.norm.ppf(0.975))
    se = np.sqrt(np.clip(np.diag(cov_full), 0.0, None))
    res.status, res.covariance = OK, cov_full
    res.values = dict(zip(names, values))
    res.stderr = dict(zip(names, se))
    res.ci95 = {n: (float(v - q * s), float(v + q * s)) for n, v, s in zip(names, values, se)}
    res.dof, res.chi2_reduced = dof, (chi2 / dof if dof > 0 else float("nan"))
    if dof == 0:
        res.notes.append("as many accelerations as free parameters: no scatter left to check the errors")
    return res
