"""
Campaign design from the Fisher information: which velocities and accelerations determine k and g.

Per run, the Cramer-Rao bound on C1 (:mod:`.bound`) of the paper's protocol (one constant
velocity, or one constant acceleration from rest at the standoff, through contact to a puncture
at ``deformation_m``) from the master curve, the noise level and the prior on the cell top.  The
low-pass does not enter: it is invertible, so the bound on the filtered record is the bound on
the raw force.  Over a campaign, the two steps of :mod:`.identify`:

- step 1, constant-velocity runs: ``C1 = k0 + k1 v + k2 v^2`` (MPa, mm/s), each run with its
  bound and the population's spread of C1 (``c1_factor_std``, relative): Fisher information
  ``sum x x^T / var``;
- step 2, accelerated runs: ``epsilon = C1 / C1v(v_C)`` at the breakage velocity
  ``v_C = sqrt(2 a (standoff + d_C))``, ``epsilon = g0 + 1 / (g1 + g2 a)`` with ``epsilon(0) = 1``
  held (g1 = 1 / (1 - g0); two free parameters), the epsilons correlated through step 1's
  covariance (as :func:`.identify.reduction_coefficients` has it).

:func:`recommend` adds runs one at a time, each where it shrinks the worst ratio of a
parameter's predicted 95 % half-width to the precision asked for, until all six meet it or the
run budget is spent (then it says which parameter falls short and by how much).  Everything
here is a pure function of the inputs: no simulation, no truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from ..errors import ParameterError
from .bound import c1_bound

NAMES = ("k0", "k1", "k2", "g0", "g1", "g2")
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Protocol:
    """What one run looks like (SI units)."""

    deformation_m: float = 200e-6          # deformation at the puncture
    standoff_m: float = 100e-6             # where an accelerated pierce starts from rest
    noise_white_N: float = 0.0102 * 1e-3   # white force noise before the low-pass (1 mV rms)
    prior_sigma_m: Optional[float] = 5e-6  # prior on the cell top (None: the force alone)
    sample_rate_Hz: float = 1000.0
    lead_s: float = 0.05                   # record before the contact in the fit window


def run_c1_bound_rel(cell, law, *, velocity_mm_s=None, acceleration_mm_s2=None,
                     protocol: Protocol = Protocol(),
                     deformation_m: Optional[float] = None) -> float:
    """
    Relative Cramer-Rao bound on C1 at the breakage of one run of the paper's protocol.

    ``cell``: a :class:`.fit.CellCurve` (geometry and master curve); ``law``: the rate law
    expected (a :class:`cell_injection.mechanics.rate_law.RateLaw`; it shapes C1 over an
    accelerated run).  Parameters: C1 scale, contact position, post-puncture level, baseline.
    """
    if (velocity_mm_s is None) == (acceleration_mm_s2 is None):
        raise ParameterError("velocity_mm_s", velocity_mm_s, "mm/s",
                             "give exactly one of velocity_mm_s, acceleration_mm_s2")
    p = protocol
    fs = p.sample_rate_Hz
    d_c = p.deformation_m if deformation_m is None else float(deformation_m)
    if not d_c > 0:
        raise ParameterError("deformation_m", d_c, "m", "must be > 0")
    if velocity_mm_s is not None:
        v = 1e-3 * float(velocity_mm_s)
        if not v > 0:
            raise ParameterError("velocity_mm_s", velocity_mm_s, "mm/s", "must be > 0")
        t_c = d_c / v
        t = np.arange(-p.lead_s, t_c + 0.5 / fs, 1.0 / fs)
        d = np.clip(v * t, 0.0, None)
        speed = np.full_like(t, v)
        acc = np.zeros_like(t)
    else:
        a = 1e-3 * float(acceleration_mm_s2)
        if not a > 0:
            raise ParameterError("acceleration_mm_s2", acceleration_mm_s2, "mm/s^2", "must be > 0")
        t0 = math.sqrt(2.0 * p.standoff_m / a)                 # from rest at the standoff
        t1 = math.sqrt(2.0 * (p.standoff_m + d_c) / a)
        t = np.arange(max(t0 - p.lead_s, 0.0), t1 + 0.5 / fs, 1.0 / fs)
        d = np.clip(0.5 * a * t * t - p.standoff_m, 0.0, None)
        speed = a * t
        acc = np.full_like(t, a)
    c1 = 1e6 * _c1v(law, 1e3 * speed) * (law.g0 + 1.0 / (law.g1 + law.g2 * 1e3 * acc))
    r0, h = cell.cell_radius_m, cell.membrane_thickness_m
    delta = d / r0
    eps = 1e-6
    lo = np.clip(delta - eps, 0.0, None)
    phi = np.asarray(cell.phi(delta), float)
    dphi = (np.asarray(cell.phi(delta + eps), float) - np.asarray(cell.phi(lo), float)) \
        / (delta + eps - lo)
    touch = d > 0
    f = np.where(touch, c1 * h * r0 * phi, 0.0)
    dz = np.where(touch, c1 * h * dphi, 0.0)
    # a short record after the breakage: the force relaxes to a free level (5 ms)
    n_post = int(0.03 * fs)
    e = np.exp(-np.arange(1, n_post + 1) / (0.005 * fs))
    col_s = np.concatenate((f, f[-1] * e))
    col_z = np.concatenate((dz, dz[-1] * e))
    col_p = np.concatenate((np.zeros_like(f), 1.0 - e))
    J = np.column_stack((col_s, col_z, col_p, np.ones_like(col_s)))
    b = c1_bound(J, np.array([1.0, 0.0, 0.0, 0.0]), p.noise_white_N, contact_column=1,
                 prior_sigma_m=p.prior_sigma_m, c1_Pa=1.0)
    return b.bound_Pa


def _c1v(law, v_mm_s):
    v = np.asarray(v_mm_s, float)
    return law.k0 + law.k1 * v + law.k2 * v * v


def breakage_velocity_mm_s(acceleration_mm_s2, protocol: Protocol = Protocol()) -> float:
    """The velocity at the puncture of a constant-acceleration run from rest at the standoff."""
    a = 1e-3 * float(acceleration_mm_s2)
    return 1e3 * math.sqrt(2.0 * a * (protocol.standoff_m + protocol.deformation_m))


@dataclass
class Precision:
    """Predicted standard deviations and relative 95 % half-widths of k and g for a design."""

    design: list                         # [(kind, value, n)], kind "v" (mm/s) or "a" (mm/s^2)
    values: dict
    stderr: dict
    rel_halfwidth: dict                  # 1.96 sd / |value|
    determined: dict = field(default_factory=dict)   # name -> bool (half-width below the value)

    def as_dict(self) -> dict:
        return {"design": [{"kind": "velocity" if k == "v" else "acceleration",
                            "value": x, "unit": "mm/s" if k == "v" else "mm/s^2", "runs": n}
                           for k, x, n in self.design],
                "values": self.values, "stderr": self.stderr,
                "rel_halfwidth_95": self.rel_halfwidth, "determined": self.determined}


def campaign_precision(law, design: Sequence, rel_bound: Callable, *,
                       c1_factor_std: float = 0.0, protocol: Protocol = Protocol()) -> Precision:
    """
    Predicted precision of the six parameters for ``design`` = [(kind, value, n), ...].

    ``rel_bound(kind, value)``: one run's relative error of C1 (e.g. :func:`run_c1_bound_rel`);
    ``c1_factor_std``: relative spread of C1 between embryos, added in quadrature.
    """
    vals = {"k0": law.k0, "k1": law.k1, "k2": law.k2, "g0": law.g0, "g1": law.g1, "g2": law.g2}
    inf = {n: math.inf for n in NAMES}
    rows_v = [(x, n) for k, x, n in design if k == "v" and n > 0]
    rows_a = [(x, n) for k, x, n in design if k == "a" and n > 0]
    sd = dict(inf)
    A = np.zeros((3, 3))
    for v, n in rows_v:
        c = _c1v(law, v)
        var = (c * rel_bound("v", v)) ** 2 + (c * c1_factor_std) ** 2
        x = np.array([1.0, v, v * v])
        A += n * np.outer(x, x) / var
    cov_k = None
    if np.linalg.matrix_rank(A) == 3 and np.linalg.cond(A) < 1e14:
        cov_k = np.linalg.inv(A)
        for i, name in enumerate(("k0", "k1", "k2")):
            sd[name] = math.sqrt(cov_k[i, i])
    if cov_k is not None and rows_a:
        g0, g1, g2 = law.g0, 1.0 / (1.0 - law.g0), law.g2      # anchored: epsilon(0) = 1
        a = np.array([x for x, _ in rows_a])
        n = np.array([m for _, m in rows_a], float)
        v = np.array([breakage_velocity_mm_s(x, protocol) for x in a])
        den = g1 + g2 * a
        eps = g0 + 1.0 / den
        base = _c1v(law, v)
        rel = np.array([rel_bound("a", x) for x in a])
        # per setting: the mean of n runs; the step-1 error is shared by all (not averaged)
        run_var = eps ** 2 * (rel ** 2 + c1_factor_std ** 2) / n
        X = np.column_stack((np.ones_like(v), v, v * v))
        G = -(eps / base)[:, None] * X
        C = np.diag(run_var) + G @ cov_k @ G.T
        D = np.column_stack((1.0 - g1 * g1 / den ** 2, -a / den ** 2))   # d eps / d(g0, g2)
        F = D.T @ np.linalg.solve(C, D)
        if np.linalg.matrix_rank(F) == 2 and np.linalg.cond(F) < 1e14:
            cg = np.linalg.inv(F)
            sd["g0"] = math.sqrt(cg[0, 0])
            sd["g1"] = g1 * g1 * sd["g0"]
            sd["g2"] = math.sqrt(cg[1, 1])
    rel_hw = {k: (Z95 * sd[k] / abs(vals[k]) if vals[k] else math.inf) for k in NAMES}
    return Precision(list(design), vals, sd, rel_hw, {k: rel_hw[k] < 1.0 for k in NAMES})


@dataclass
class Recommendation:
    target: dict
    precision: Precision
    met: bool
    runs: int
    notes: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"target_rel_halfwidth_95": self.target, "met": self.met, "runs": self.runs,
                "notes": list(self.notes), **self.precision.as_dict()}


def recommend(law, target_rel, rel_bound: Callable, *, velocities_mm_s: Sequence[float],
              accelerations_mm_s2: Sequence[float], max_runs: int = 400,
              c1_factor_std: float = 0.0, protocol: Protocol = Protocol()) -> Recommendation:
    """
    The design that reaches ``target_rel`` (relative 95 % half-width, one number for all six
    parameters or a dict per name) with the fewest runs, among designs of the form: the slowest,
    middle and fastest of ``velocities_mm_s`` (equal shares: the D-optimal support of a quadratic)
    and two of ``accelerations_mm_s2``, with the share of accelerated runs and the split between
    the two accelerations searched on a grid.

    Every information matrix grows in proportion to the number of runs when all shares are kept,
    so a design's run count follows from one evaluation: ``N = N0 max_i (w_i / t_i)^2`` for the
    predicted half-widths ``w_i`` at ``N0`` runs and the targets ``t_i``; then rounded up per
    setting (and checked).
    """
    if isinstance(target_rel, (int, float)):
        target = {k: float(target_rel) for k in NAMES}
    else:
        target = {k: float(target_rel[k]) for k in NAMES}
    for k, t in target.items():
        if not t > 0:
            raise ParameterError(f"precision[{k}]", t, "1", "must be > 0")
    velocities = sorted({float(x) for x in velocities_mm_s})
    accels = sorted({float(x) for x in accelerations_mm_s2})
    if len(velocities) < 3 or len(accels) < 2:
        raise ParameterError("velocities_mm_s", velocities, "mm/s",
                             "need at least 3 candidate velocities and 2 accelerations")
    cache = {}

    def rb(kind, value):
        if (kind, value) not in cache:
            cache[(kind, value)] = rel_bound(kind, value)
        return cache[(kind, value)]

    vs = (velocities[0], velocities[len(velocities) // 2], velocities[-1])

    def design_of(n_total, share_a, split, a_lo, a_hi):
        n_v = n_total * (1.0 - share_a) / 3.0
        return [("v", v, n_v) for v in vs] + [("a", a_lo, n_total * share_a * split),
                                              ("a", a_hi, n_total * share_a * (1.0 - split))]

    def need(des):
        pr = campaign_precision(law, des, rb, c1_factor_std=c1_factor_std, protocol=protocol)
        return max((pr.rel_halfwidth[k] / target[k]) ** 2 for k in NAMES), pr

    n0 = 100.0
    best = None
    grid = np.linspace(0.1, 0.9, 9)
    for i, a_lo in enumerate(accels):
        for a_hi in accels[i + 1:]:
            for share_a in grid:
                for split in grid:
                    factor, _ = need(design_of(n0, share_a, split, a_lo, a_hi))
                    if math.isfinite(factor) and (best is None or factor < best[0]):
                        best = (factor, share_a, split, a_lo, a_hi)
    if best is None:
        raise ParameterError("accelerations_mm_s2", accels, "mm/s^2",
                             "no candidate design poses both identification steps")
    factor, share_a, split, a_lo, a_hi = best

    def rounded(n):
        return [(k, x, max(int(math.ceil(m)), 1)) for k, x, m in
                design_of(n, share_a, split, a_lo, a_hi)]

    n = max(n0 * factor, 5.0)
    f = math.inf
    for _ in range(50):
        des = rounded(min(n, max_runs))
        f, prec = need(des)
        if f <= 1.0 or n >= max_runs:
            break
        n *= max(f, 1.02)
    runs = int(sum(m for _, _, m in des))
    met = f <= 1.0
    notes = []
    if not met:
        short = [f"{k}: {100 * prec.rel_halfwidth[k]:.3g} % against {100 * target[k]:.3g} %"
                 for k in NAMES if prec.rel_halfwidth[k] > target[k]]
        notes.append(f"not reached within {max_runs} runs ({'; '.join(short)}); this design "
                     f"would need about {int(math.ceil(n0 * factor))} runs. A better prior on the "
                     "cell top, less noise, or a wider range of velocities and accelerations "
                     "helps.")
    return Recommendation(target, prec, met, runs, notes)
