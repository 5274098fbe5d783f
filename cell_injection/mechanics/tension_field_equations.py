"""
Tension-field equations of the axisymmetric membrane, region by region (dimensionless: r0 = 1,
C1 h = 1, material angle psi on the reference unit sphere).

Tension-field theory replaces the strain energy w(lm, lc) by its relaxation: where the hoop
stretch lc falls below the natural width nw(lm) (the width at which the hoop tension of a strip
pulled to lm vanishes) the membrane wrinkles, the hoop tension is zero and the energy is that of
the strip, w(lm, nw(lm)).  Along a meridian the relaxed membrane is therefore a sequence of
regions, each smooth, with these equations (phi is the tangent angle from the +rho axis):

taut (T_m > 0, T_c > 0), the plain membrane (:func:`ode_equations.free_rhs` without eta, V):

    rho' = lm cos phi,   phi' = lm (P - T_c sin phi / rho) / T_m,   (rho T_m)' = T_c rho'

hoop-wrinkled (T_c = 0, lc < nw(lm)): meridional equilibrium leaves rho T_m constant, and with
T_m = g(lm) sin(psi) / rho, g(lm) = dw/dlm(lm, nw(lm)), this is an equation for lm alone:

    rho' = lm cos phi,   phi' = lm P / T_m,   (sin psi g(lm))' = 0
    =>  lm' = -cot(psi) g / g',   g' = w11 - w12^2 / w22  at (lm, nw(lm))

(meridional wrinkling, T_m = 0 < T_c, would need rho' = 0 in a free region and cannot hold in a
flat disc, where (rho T_m)' = T_c rho' with rho' = lm > 0.)

flat contact discs: :func:`ode_equations.flat_rhs` (taut).  A disc may have a slack core (both
stretches below 1: no tension, no energy, any shape that fits, e.g. the cap projected flat,
rho = sin psi).  The taut annulus around it starts from the natural state: T_m must vanish at
its inner edge, and with T_m = 0 the hoop tension is positive only for lc > 1 while the core
needs lc <= 1, so lc = 1 and then lm = 1 there.

At the boundary between a taut and a wrinkled region rho, phi and lm are continuous and the
plain hoop tension vanishes, w2(lm, lc) = 0; the boundary's material angle is an unknown.
"""

from __future__ import annotations

import numpy as np


def taut_terms(law, psi, rho, phi, lm, pressure):
    """
    (rho', T_m phi', lm', T_m) on a taut free region: the normal balance times T_m, which
    stays a smooth function of the state where T_m is small (near B at small delta).
    """
    s = np.sin(psi)
    lc = rho / s
    tm, tc, tm1, tm2 = law.tensions_and_derivatives(lm, lc)
    drho = lm * np.cos(phi)
    normal = lm * (pressure - tc * np.sin(phi) / rho)
    dtm = (tc - tm) * drho / rho
    dlc = (drho - lc * np.cos(psi)) / s
    dlm = (dtm - tm2 * dlc) / tm1
    return drho, normal, dlm, tm


def taut_rhs(law, psi, rho, phi, lm, pressure):
    """d(rho, phi, lm)/dpsi on a taut free region."""
    drho, normal, dlm, tm = taut_terms(law, psi, rho, phi, lm, pressure)
    return drho, normal / tm, dlm


def strip_tension(law, lm):
    """g(lm) = dw/dlm at the natural width, and its derivative g'(lm) (the strip's stiffness)."""
    nw = law.natural_width(lm)
    g, _ = law.dw(lm, nw)
    w11, w12, w22 = law.d2w(lm, nw)
    return g, w11 - w12**2 / w22


def wrinkled_terms(law, psi, rho, phi, lm, pressure):
    """(rho', T_m phi', lm', T_m) on a hoop-wrinkled free region (T_c = 0)."""
    s = np.sin(psi)
    g, gp = strip_tension(law, lm)
    tm = g * s / rho
    drho = lm * np.cos(phi)
    dlm = -np.cos(psi) * g / (s * gp)
    return drho, lm * pressure, dlm, tm


def wrinkled_rhs(law, psi, rho, phi, lm, pressure):
    """d(rho, phi, lm)/dpsi on a hoop-wrinkled free region (T_c = 0)."""
    drho, normal, dlm, tm = wrinkled_terms(law, psi, rho, phi, lm, pressure)
    return drho, normal / tm, dlm


def meridional_tension(law, kind, psi, rho, lm):
    """T_m / (C1 h) on a free region of the given kind ('taut' or 'wrinkled')."""
    if kind == "wrinkled":
        g, _ = strip_tension(law, lm)
        return g * np.sin(psi) / rho
    return law.tensions(lm, rho / np.sin(psi))[0]


def relaxed_energy_density(law, kind, lm, lc):
    """w on a region of the given kind: the plain law where taut, the strip where wrinkled."""
    if kind == "wrinkled":
        return law.w(lm, law.natural_width(lm))
    return law.w(lm, lc)
