"""
Newton's method on the KKT system of the discrete problem.

    minimise U(y, s)  subject to  V(y) = V0,     Lagrangian  L = U - P (V - V0),

where y are the node coordinates (banded Hessian), s the contact-edge angles and P the pressure.
The bordered system [[A, B], [B^T, C]] is solved by one banded LU of A (LAPACK gbsv through
scipy.linalg.solve_banded) and a small dense Schur complement for (s, P).  Globalised by a
backtracking line search on the squared KKT residual, keeping every iterate geometrically
admissible (positive stretches, ordered contact edges).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cholesky_banded, solve_banded

from .variational_mesh import assemble

#: a run of STALL_WINDOW iterations that reduces the squared residual by less than this factor
STALL_WINDOW = 20
STALL_FACTOR = 0.8
#: a residual within this factor of the tolerance that stops decreasing is the round-off floor
ROUND_OFF = 100.0


@dataclass
class NewtonOutcome:
    y: np.ndarray
    s: np.ndarray
    pressure: float
    assembly: object
    iterations: int
    residual: float
    converged: bool
    singular: bool
    message: str
    stopped_at: float = float("nan")      # set when a continuation gave up before its target
    last_state: object = None             # and the last state it had converged (its _State)


def kkt_residual(asm, pressure):
    """Gradient of L = U - P (V(y) - V_T(s)) in (y, s), and the volume constraint V_T - V."""
    r_y = asm.grad_u_y - pressure * asm.grad_v_y
    r_s = asm.grad_u_s + pressure * asm.grad_vt_s
    return r_y, r_s, asm.v_target - asm.volume


def residual_norms(asm, pressure):
    r_y, r_s, r_v = kkt_residual(asm, pressure)
    force = max(np.max(np.abs(r_y), initial=0.0), np.max(np.abs(r_s), initial=0.0))
    return force, abs(r_v) / asm.v_target


def _band_add_diagonal(mesh, band, tau):
    out = band.copy()
    out[mesh.bw] += tau
    return out


def positive_definite_band(mesh, band):
    """Banded Cholesky of the symmetric matrix (upper band rows of the LAPACK storage)."""
    try:
        cholesky_banded(band[: mesh.bw + 1], lower=False, check_finite=False)
        return True
    except LinAlgError:
        return False


def newton_step(mesh, asm, pressure, tau=0.0, rhs=None):
    """
    Solve the bordered KKT system K (dy, ds, dP) = -r for the residual r of ``asm`` (or the
    given ``rhs`` = (r_y, r_s, r_v)), with ``tau`` added to the Hessian's diagonal when it is
    positive.  Also returns whether K has the inertia of a minimum.
    """
    r_y, r_s, r_v = kkt_residual(asm, pressure) if rhs is None else rhs
    ns = mesh.ns
    band = _band_add_diagonal(mesh, asm.band, tau) if tau > 0.0 else asm.band
    border = np.column_stack([asm.h_ys, -asm.grad_v_y])            # (ny, ns + 1)
    c = np.zeros((ns + 1, ns + 1))
    c[:ns, :ns] = asm.h_ss + pressure * asm.hess_vt_s + tau * np.eye(ns)
    c[:ns, ns] = c[ns, :ns] = asm.grad_vt_s
    rhs = np.column_stack([r_y, border])
    sol = solve_banded((mesh.bw, mesh.bw), band, rhs, check_finite=False)
    x0, xb = sol[:, 0], sol[:, 1:]
    schur = c - border.T @ xb
    r_w = np.r_[r_s, r_v]
    dw = np.linalg.solve(schur, -r_w + border.T @ x0)
    dy = -x0 - xb @ dw
    if not (np.all(np.isfinite(dy)) and np.all(np.isfinite(dw))):
        raise LinAlgError("non-finite Newton step")
    # inertia of the KKT matrix = inertia(A) + inertia(Schur): a minimum needs A > 0 (checked
    # by the caller) and a Schur complement with ns positive and one negative eigenvalue
    ev = np.linalg.eigvalsh(0.5 * (schur + schur.T))
    good = int(np.sum(ev > 0.0)) == ns and int(np.sum(ev < 0.0)) == 1
    return dy, dw[:ns], dw[ns], good


def augmented_lagrangian(asm, pressure, penalty):
    """U - P (V - V_T) + penalty / 2 (V - V_T)^2: the merit of the ``lagrangian`` search."""
    gap = asm.volume - asm.v_target
    return asm.energy - pressure * gap + 0.5 * penalty * gap**2


def _lagrangian_slope(asm, pressure, penalty, dy, ds, dp):
    """Derivative of :func:`augmented_lagrangian` along the step (dy, ds, dP)."""
    r_y, r_s, r_v = kkt_residual(asm, pressure)
    g_y = r_y - penalty * r_v * asm.grad_v_y
    g_s = r_s + penalty * r_v * asm.grad_vt_s
    return float(g_y @ dy + g_s @ ds + r_v * dp)


def newton(mesh, law, y, s, pressure, eta_needle, *, admissible, tension_field=False,
           slack_stiffness=1e-6, tol=1e-10, max_iter=60, volume_ratio=1.0,
           reference_volume_target=True, merit="residual", debug=None):
    """
    Newton iteration from (y, s, P) until the KKT residual is below ``tol``.

    Globalised by backtracking on the squared KKT residual (``merit="residual"``) or, with
    ``merit="lagrangian"``, on the augmented Lagrangian U - P (V - V_T) + c/2 (V - V_T)^2 (an
    energy: where the meridional tension is near zero the gradient is far from linear over a
    Newton step while the energy still falls; c is raised until the step descends, and a step
    that lowers either merit is taken).  Trial points must pass ``admissible(y, s)`` (positive
    stretches, no penetration).  ``tol`` bounds the nodal force residual (absolute, in units of
    C1 h r0) and the relative volume error.  Whether the result is a minimum (not a saddle) is
    checked afterwards (``positive_definite_band`` and the inertia returned by
    :func:`newton_step`).
    """
    y = np.array(y, dtype=float)
    s = np.array(s, dtype=float)
    kw = dict(tension_field=tension_field, slack_stiffness=slack_stiffness,
              volume_ratio=volume_ratio, reference_volume_target=reference_volume_target)
    asm = assemble(mesh, law, y, s, pressure, eta_needle, **kw)

    def res2(a, p):
        r_y, r_s, r_v = kkt_residual(a, p)
        return float(r_y @ r_y + r_s @ r_s + (r_v / a.v_target) ** 2)

    phi = res2(asm, pressure)
    history = []
    # the energy search may raise the residual on its way down: judge progress over longer
    window = STALL_WINDOW if merit == "residual" else 3 * STALL_WINDOW
    for it in range(max_iter + 1):
        f_res, v_res = residual_norms(asm, pressure)
        if f_res <= tol and v_res <= tol:
            return NewtonOutcome(y, s, pressure, asm, it, max(f_res, v_res), True, False,
                                 "converged")
        if it == max_iter:
            break
        history.append(phi)
        floor = max(f_res, v_res) <= ROUND_OFF * tol
        if floor and it >= 3 and phi > 0.25 * history[it - 1]:
            # no more quadratic progress within ROUND_OFF of the tolerance: the residual has
            # reached the round-off floor of the assembled gradient (it grows with the mesh)
            return NewtonOutcome(y, s, pressure, asm, it, max(f_res, v_res), True, False,
                                 "converged to round-off")
        if it >= window and phi > STALL_FACTOR * history[it - window]:
            # the damped iteration has stopped making progress (no nearby stationary state)
            res = max(f_res, v_res)
            return NewtonOutcome(y, s, pressure, asm, it, res, False, False,
                                 f"Newton stalled at iteration {it} (residual {res:.3e})")
        tau = 0.0
        if merit == "lagrangian":
            # a minimisation: where the Hessian is not positive definite (a node next to an
            # element without meridional tension), shift it until it is, so that the step
            # goes downhill in energy
            scale = float(np.max(np.abs(asm.band[mesh.bw])))
            for _ in range(40):
                band = _band_add_diagonal(mesh, asm.band, tau) if tau > 0.0 else asm.band
                if positive_definite_band(mesh, band):
                    break
                tau = max(4.0 * tau, 1e-10 * scale)
        try:
            dy, ds, dp, _ = newton_step(mesh, asm, pressure, tau=tau)
        except (LinAlgError, ValueError) as exc:
            return NewtonOutcome(y, s, pressure, asm, it, max(f_res, v_res), False, True,
                                 f"singular KKT matrix: {exc}")
        alpha = 1.0
        accepted = False
        if merit == "lagrangian":
            penalty = 1.0
            slope = _lagrangian_slope(asm, pressure, penalty, dy, ds, dp)
            for _ in range(12):
                if slope < 0.0:
                    break
                penalty *= 10.0
                slope = _lagrangian_slope(asm, pressure, penalty, dy, ds, dp)
            m0 = augmented_lagrangian(asm, pressure, penalty)
        for _ in range(30):
            yt, st, pt = y + alpha * dy, s + alpha * ds, pressure + alpha * dp
            if admissible(yt, st):
                # the full step is usually accepted: assemble its Hessian at once
                at = assemble(mesh, law, yt, st, pt, eta_needle, hessian=alpha == 1.0, **kw)
                phit = res2(at, pt)
                if np.isfinite(phit) and phit <= (1.0 - 1e-4 * alpha) * phi:
                    accepted = True
                    break
                if (merit == "lagrangian" and slope < 0.0 and np.isfinite(phit)
                        and augmented_lagrangian(at, pt, penalty) <= m0 + 1e-4 * alpha * slope):
                    accepted = True
                    break
            alpha *= 0.5
        if debug is not None:
            debug.append((it, f_res, v_res, alpha, accepted, float(pressure), s.copy()))
        if not accepted and max(f_res, v_res) <= ROUND_OFF * tol:
            return NewtonOutcome(y, s, pressure, asm, it, max(f_res, v_res), True, False,
                                 "converged to round-off")
        if not accepted:
            msg = f"line search failed at iteration {it} (residual {max(f_res, v_res):.3e})"
            return NewtonOutcome(y, s, pressure, asm, it, max(f_res, v_res), False, False, msg)
        y, s, pressure, phi = yt, st, pt, phit
        asm = at if at.band is not None else assemble(mesh, law, y, s, pressure, eta_needle, **kw)
    f_res, v_res = residual_norms(asm, pressure)
    return NewtonOutcome(y, s, pressure, asm, max_iter, max(f_res, v_res), False, False,
                         f"no convergence in {max_iter} Newton iterations")
