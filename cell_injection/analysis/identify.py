"""
The paper's two-step identification of the rate law, Eq. (27) (Section 5.2, Fig. 10).

Step 1, constant-velocity runs: ``C1v(v) = k2 v^2 + k1 v + k0`` by weighted linear least squares of
the runs' C1 (MPa) against their speed (mm/s), weights 1 / stderr^2 with each run's relative
error applied to the fitted curve (iteratively reweighted: errors proportional to C1 would
otherwise favour the runs that came out low).

Step 2, accelerated runs: ``epsilon = C1_acc / C1v(v at breakage)``, then
``epsilon(a) = g0 + 1 / (g1 + g2 a)`` by nonlinear least squares (scipy.optimize.least_squares),
with the full covariance of the epsilons (each shares the uncertainty of the step-1 polynomial,
so their errors are correlated; they are whitened before the fit).

What step 1 can identify is C1 at zero acceleration, C1v(v) * epsilon(0); the paper's own numbers
have g0 + 1/g1 = 1.0012, i.e. epsilon(0) = 1.  By default step 2 therefore holds
``epsilon(0) = g0 + 1/g1 = 1`` (two free parameters, g0 follows); ``anchor_zero=False`` fits all
three.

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

    #: (level -> {name: (lo, hi)}), set by the fit; intervals at other levels than 95 %
    interval_fn: object = None
    #: parameters the data do not determine (95 % interval wider than the value): name -> why
    undetermined: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == OK

    def interval(self, level: float) -> dict:
        """Confidence intervals at ``level`` (e.g. 0.997), same construction as ci95."""
        return self.interval_fn(level)

    def as_dict(self) -> dict:
        out = {"status": self.status, "reason": self.reason, "units": self.units,
               "n_points": self.n_points, "n_distinct": self.n_distinct, "dof": self.dof,
               "chi2_reduced": _num(self.chi2_reduced), "notes": list(self.notes)}
        if self.ok:
            out["values"] = {k: float(v) for k, v in self.values.items()}
            out["stderr"] = {k: float(v) for k, v in self.stderr.items()}
            # an undetermined parameter has no interval to print, only the reason
            out["ci95"] = {k: (None if k in self.undetermined else [_num(a), _num(b)])
                           for k, (a, b) in self.ci95.items()}
            out["undetermined"] = dict(self.undetermined)
        return out


def flag_undetermined(res: "ParameterFit") -> "ParameterFit":
    """
    Mark the parameters whose 95 % interval is wider than their value (or unbounded): the
    campaign's design does not determine them.  ``cell-injection design`` says which speeds and
    accelerations would.
    """
    for name in res.parameters:
        lo, hi = res.ci95.get(name, (math.nan, math.nan))
        v = res.values.get(name, math.nan)
        half = 0.5 * (hi - lo)
        if not (math.isfinite(half) and math.isfinite(v)) or half > abs(v):
            res.undetermined[name] = (
                f"not determined by this campaign: its 95 % interval ({lo:.3g} to {hi:.3g}) is "
                f"wider than the value {v:.3g}; `cell-injection design` recommends speeds and "
                "accelerations that determine it")
    return res


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _distinct(x, rel=1e-3):
    x = np.sort(np.asarray(x, dtype=float))
    if x.size == 0:
        return 0
    tol = rel * max(float(np.max(np.abs(x))), 1e-12)
    return int(1 + np.count_nonzero(np.diff(x) > tol))


def _quantile(level, scaled, dof):
    p = 0.5 + 0.5 * level
    return float(stats.t.ppf(p, dof)) if scaled else float(stats.norm.ppf(p))


def _intervals(names, values, cov, chi2, dof):
    scaled = dof > 0 and chi2 / dof > 1.0
    cov = cov * (chi2 / dof) if scaled else cov
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))

    def fn(level):
        q = _quantile(level, scaled, dof)
        return {n: (float(v - q * s), float(v + q * s)) for n, v, s in zip(names, values, se)}

    return cov, {n: float(s) for n, s in zip(names, se)}, fn, scaled


def _new_fit(step: str, names, x, units: str) -> ParameterFit:
    """A step's fit before fitting: ill-posed until shown otherwise, with its design's counts."""
    return ParameterFit(step, ILL_POSED, parameters=names, n_points=int(x.size),
                        n_distinct=_distinct(x), units=units)


def fit_c1v(velocity_mm_s, c1_MPa, stderr_MPa) -> ParameterFit:
    """Step 1: k0, k1, k2 (C1 in MPa, v in mm/s)."""
    v = np.asarray(velocity_mm_s, float)
    y = np.asarray(c1_MPa, float)
    se = np.asarray(stderr_MPa, float)
    names = ("k0", "k1", "k2")
    res = _new_fit("k", names, v, "C1v in MPa, v in mm/s")
    if res.n_distinct < 3:
        res.reason = (f"{res.n_distinct} distinct constant speeds for 3 parameters (k0, k1, k2): "
                      "run injections at 3 or more speeds")
        return res
    if np.any(~(se > 0)):
        res.reason = "a run has no positive standard error of C1: weights undefined"
        return res
    X = np.column_stack((np.ones_like(v), v, v * v))
    # The per-run errors are about proportional to C1 (the contact point trades off against C1 as
    # a scale), so weighting by each run's OWN error favours the runs that came out low and biases
    # the polynomial down where the errors are large.  The relative errors are therefore applied
    # to the fitted C1v(v) instead (iteratively reweighted least squares; a few passes settle).
    rel = se / np.where(y > 0, y, np.nan)
    use_rel = bool(np.all(np.isfinite(rel)))
    se_w = se
    for _ in range(5 if use_rel else 1):
        w = 1.0 / se_w**2
        A = X.T @ (w[:, None] * X)
        if np.linalg.cond(A) > _COND_MAX:
            res.reason = "singular normal matrix: the speeds do not determine a quadratic"
            return res
        cov = np.linalg.inv(A)
        beta = cov @ (X.T @ (w * y))
        if use_rel:
            se_w = rel * np.maximum(X @ beta, 0.1 * np.min(y))
    r = y - X @ beta
    chi2 = float(np.sum(w * r * r))
    dof = v.size - 3
    cov, se_p, fn, scaled = _intervals(names, beta, cov, chi2, dof)
    res.status, res.values, res.stderr, res.covariance = OK, dict(zip(names, beta)), se_p, cov
    res.interval_fn, res.ci95 = fn, fn(0.95)
    res.dof, res.chi2_reduced = dof, (chi2 / dof if dof > 0 else float("nan"))
    if dof == 0:
        res.notes.append("as many runs as parameters: no scatter left to check the per-run errors")
    if scaled:
        res.notes.append(
            "intervals scaled by the reduced chi-square (scatter beyond the per-run errors)"
        )
    return flag_undetermined(res)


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


def fit_epsilon(
    acceleration_mm_s2, epsilon, covariance, *, anchor_zero: bool = True
) -> ParameterFit:
    """
    Step 2: g0, g1, g2 of epsilon(a) = g0 + 1 / (g1 + g2 a).

    Fitted in a parameterisation where the problem is better conditioned and the positivity the
    model needs (g1 > 0, g2 > 0: epsilon falls with a, a *reduction* coefficient) holds by
    construction: anchored, ``epsilon = g0 + (1 - g0) / (1 + exp(u) a)`` (so g1 = 1 / (1 - g0),
    g2 = exp(u) g1); free, ``(g0, log g1, log g2)``.  Intervals are computed there from the
    Jacobian and mapped to g (asymmetric where the map is: log g2), which keeps them honest where
    a linearisation in g2 itself is not.

    The steps: check the design (:func:`_epsilon_design_reason`), whiten the residuals with the
    covariance of the epsilons, least squares from several starts (:func:`_epsilon_solve`), the
    covariance in the fitted parameters, scaled by the reduced chi-square when it exceeds 1, and
    its map to g with the intervals (:func:`_epsilon_intervals`).
    """
    a = np.asarray(acceleration_mm_s2, float)
    e = np.asarray(epsilon, float)
    cov = np.atleast_2d(np.asarray(covariance, float))
    names = ("g0", "g1", "g2")
    free = 2 if anchor_zero else 3
    res = _new_fit("g", names, a, "epsilon dimensionless, a in mm/s^2")
    if anchor_zero:
        res.notes.append(
            "epsilon(0) = g0 + 1/g1 = 1 held (the constant-velocity law defines C1 at a = 0)"
        )
    res.reason = _epsilon_design_reason(a, res.n_distinct, free)
    if res.reason:
        return res
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        res.status, res.reason = FAILED, "covariance of epsilon is not positive definite"
        return res
    best = _epsilon_solve(a, e, L, anchor_zero)
    if best is None:
        res.status, res.reason = FAILED, "least squares did not converge from any start"
        return res
    J = best.jac
    JTJ = J.T @ J
    if np.linalg.matrix_rank(J) < J.shape[1] or np.linalg.cond(JTJ) > _COND_MAX:
        res.reason = "singular Jacobian: the accelerations do not determine the parameters"
        return res
    cov_p = np.linalg.inv(JTJ)
    chi2 = float(2.0 * best.cost)
    dof = a.size - free
    scaled = dof > 0 and chi2 / dof > 1.0
    if scaled:
        cov_p = cov_p * (chi2 / dof)
        res.notes.append(
            "intervals scaled by the reduced chi-square (scatter beyond the per-run errors)"
        )
    values, D, fn = _epsilon_intervals(best.x, cov_p, anchor_zero, scaled, dof)
    ci = fn(0.95)
    res.interval_fn = fn
    cov_full = D @ cov_p @ D.T
    res.status, res.covariance = OK, cov_full
    res.values = dict(zip(names, values))
    res.stderr = dict(zip(names, np.sqrt(np.clip(np.diag(cov_full), 0.0, None))))
    res.ci95 = {k: (float(lo_), float(hi_)) for k, (lo_, hi_) in ci.items()}
    res.dof, res.chi2_reduced = dof, (chi2 / dof if dof > 0 else float("nan"))
    if dof == 0:
        res.notes.append(
            "as many accelerations as free parameters: no scatter left to check the errors"
        )
    return flag_undetermined(res)


def _epsilon_design_reason(a, n_distinct, free) -> str:
    """Why the accelerations cannot determine the free parameters of step 2 ("" if they can)."""
    if a.size == 0:
        return "no accelerated runs: g0, g1, g2 cannot be identified"
    if n_distinct < free:
        return (f"{n_distinct} distinct accelerations for {free} free parameters: "
                f"run injections at {free} or more accelerations")
    return ""


def _epsilon_model_of(a, anchor_zero):
    """epsilon(a) in the fitted parameters: (g0, u) anchored, (g0, log g1, log g2) free."""
    def model(p):
        if anchor_zero:
            g0, u = p
            return g0 + (1.0 - g0) / (1.0 + np.exp(u) * a)
        g0, v, w = p
        return g0 + 1.0 / (np.exp(v) + np.exp(w) * a)
    return model


def _epsilon_solve(a, e, L, anchor_zero):
    """
    The best least-squares solution of the whitened residuals (L the Cholesky factor of the
    epsilons' covariance) over several starts, or None: the asymptote g0 below the smallest
    epsilon, the rate from the data.
    """
    model = _epsilon_model_of(a, anchor_zero)

    def resid(p):
        return np.linalg.solve(L, model(p) - e)

    best = None
    for g0s in float(np.min(e)) - np.array([0.02, 0.1, 0.3]) * max(float(np.ptp(e)), 0.05):
        if anchor_zero:
            g0s = min(g0s, 0.99)
            c = ((1.0 - g0s) / np.clip(e - g0s, 1e-6, None) - 1.0) / np.where(a > 0, a, np.inf)
            c = c[c > 0]
            p0 = [g0s, math.log(float(np.median(c))) if c.size else 0.0]
            lo, hi = [-np.inf, -50.0], [1.0 - 1e-9, 50.0]
        else:
            inv = 1.0 / np.clip(e - g0s, 1e-6, None)
            slope, icpt = np.polyfit(a, inv, 1)
            p0 = [g0s, math.log(max(icpt, 1e-3)), math.log(max(slope, 1e-3))]
            lo, hi = [-np.inf, -50.0, -50.0], [np.inf, 50.0, 50.0]
        p0 = np.clip(p0, np.array(lo) + 1e-6, np.array(hi) - 1e-6)
        try:
            sol = optimize.least_squares(resid, p0, bounds=(lo, hi), x_scale="jac", method="trf",
                                         xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=5000)
        except (ValueError, FloatingPointError):
            continue
        if sol.status > 0 and (best is None or sol.cost < best.cost):
            best = sol
    return best


def _epsilon_intervals(p, cov_p, anchor_zero, scaled, dof):
    """
    (g0, g1, g2), d(g) / d(fitted parameters), and the intervals at a level (a function).

    The intervals are those of the fitted parameters mapped to g: anchored, g0 and log g2 as
    linear maps of (g0, u) at the solution (g1 is monotone in g0); free, g0, log g1, log g2.
    """
    if anchor_zero:
        g0, u = p
        g1 = 1.0 / (1.0 - g0)
        g2 = math.exp(u) * g1
        T = np.array([[1.0, 0.0], [g1, 1.0]])
        se0, sl2 = np.sqrt(np.clip(np.diag(T @ cov_p @ T.T), 0.0, None))

        def fn(level):
            q = _quantile(level, scaled, dof)
            top = g0 + q * se0
            return {
                "g0": (g0 - q * se0, top),
                "g1": (
                    1.0 / (1.0 - (g0 - q * se0)),
                    math.inf if top >= 1.0 else 1.0 / (1.0 - top),
                ),
                "g2": (g2 * math.exp(-q * sl2), g2 * math.exp(q * sl2)),
            }
        D = np.array([[1.0, 0.0], [g1 * g1, 0.0], [g2 * g1, g2]])      # d(g0, g1, g2) / d(g0, u)
    else:
        g0, v, w = p
        g1, g2 = math.exp(v), math.exp(w)
        se0, sv, sw = np.sqrt(np.clip(np.diag(cov_p), 0.0, None))

        def fn(level):
            q = _quantile(level, scaled, dof)
            return {
                "g0": (g0 - q * se0, g0 + q * se0),
                "g1": (g1 * math.exp(-q * sv), g1 * math.exp(q * sv)),
                "g2": (g2 * math.exp(-q * sw), g2 * math.exp(q * sw)),
            }
        D = np.diag([1.0, g1, g2])
    return (g0, g1, g2), D, fn
