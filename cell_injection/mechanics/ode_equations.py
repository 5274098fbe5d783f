"""
The paper's governing equations in first-order form (dimensionless: r0 = 1, C1 h = 1).

Derived from the equilibrium of an axisymmetric membrane rather than copied: with the meridian
angle phi (tangent direction measured from the +rho axis, counter-clockwise; phi = psi on the
undeformed sphere) the free membrane obeys, per unit material angle psi,

    rho' = lm cos(phi),   eta' = lm sin(phi)                      (Eqs. 13-15)
    phi' = lm (P - Tc sin(phi) / rho) / Tm                          (normal balance, Eq. 12)
    (rho Tm)' = Tc rho'                                             (meridional balance, Eq. 11)

and the last one, with Tm = Tm(lm, lc), lc = rho / sin(psi), gives lm' (the paper's Eq. 18).
The paper's Eqs. (22)-(23) are the same system written for omega = (lc sin psi)' = rho'; the
phi form avoids the square root sqrt(lm^2 - omega^2) whose sign the paper has to choose by hand
(the "+/-" of Eqs. 20-23), so one set of equations covers B-C, C-D and D-E.

In a flat contact region (phi = 0 on the substrate, phi = pi under the needle) only the
meridional balance is left.  Written for the hoop stretch u = lc in the angle chi from the
nearest pole (chi = psi on the substrate, chi = pi - psi under the needle), rho = u sin(chi) and
rho_chi = lm, so both discs obey the same two equations; their limit at the pole is regular
(u' -> 0, lm' -> 0 when lm = u there, which is the pole condition of Eqs. (32), (40)).
"""

from __future__ import annotations

import numpy as np

_POLE = 1e-9


def flat_rhs(law, chi, u, lm):
    """d(u, lm)/dchi in a flat contact disc; chi is the angle from that disc's pole."""
    s = np.sin(chi)
    c = np.cos(chi)
    at_pole = np.real(chi) < _POLE           # real part: complex-step derivatives pass through
    s_safe = np.where(at_pole, 1.0, s)
    du = np.where(at_pole, 0.0, (lm - u * c) / s_safe)
    tm, tc, tm1, tm2 = law.tensions_and_derivatives(lm, u)
    # (rho Tm)' = Tc rho'  ->  Tm' = (Tc - Tm) lm / rho,  rho = u sin(chi)
    dtm = np.where(at_pole, 0.0, (tc - tm) * lm / (u * s_safe))
    dlm = (dtm - tm2 * du) / tm1
    return du, dlm


def free_rhs(law, psi, rho, eta, phi, lm, pressure):
    """d(rho, eta, phi, lm, V)/dpsi on the free membrane; V is the enclosed volume so far."""
    s = np.sin(psi)
    lc = rho / s
    tm, tc = law.tensions(lm, lc)
    tm1, tm2, _, _ = law.tension_derivatives(lm, lc)
    cphi, sphi = np.cos(phi), np.sin(phi)
    drho = lm * cphi
    deta = lm * sphi
    dphi = lm * (pressure - tc * sphi / rho) / tm
    dtm = (tc - tm) * drho / rho
    dlc = (drho - lc * np.cos(psi)) / s
    dlm = (dtm - tm2 * dlc) / tm1
    dvol = np.pi * rho**2 * deta
    return drho, deta, dphi, dlm, dvol
