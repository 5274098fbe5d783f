"""
Constitutive laws of an incompressible hyperelastic membrane.

A law is written in dimensionless form: ``w = W / C1`` as a function of the two in-plane
principal stretches (meridional ``l1``, circumferential ``l2``); the thickness stretch is
``1 / (l1 l2)`` by incompressibility.  From ``w`` follow (paper Eqs. (28)-(29)):

- Cauchy stresses   ``sigma_i / C1 = l_i * dw/dl_i``
- membrane tensions ``T_i / (C1 h) = sigma_i / (C1 l1 l2) = (dw/dl_i) / l_j``  (j != i)

To add a law, subclass :class:`MembraneLaw` and implement ``w``, ``dw`` and ``d2w``; nothing in
the solvers changes.  All methods are vectorised over numpy arrays.
"""

from __future__ import annotations

import numpy as np

from ..validation import non_negative


class MembraneLaw:
    """Base class: a strain-energy density ``w(l1, l2) = W / C1``."""

    name = "abstract"

    # --- to implement -------------------------------------------------------------------
    def w(self, l1, l2):
        raise NotImplementedError

    def dw(self, l1, l2):
        """(dw/dl1, dw/dl2)."""
        raise NotImplementedError

    def d2w(self, l1, l2):
        """(d2w/dl1^2, d2w/dl1dl2, d2w/dl2^2)."""
        raise NotImplementedError

    # --- derived ------------------------------------------------------------------------
    def tensions(self, l1, l2):
        """Dimensionless tensions (T_m, T_c) / (C1 h)."""
        w1, w2 = self.dw(l1, l2)
        return w1 / l2, w2 / l1

    def tension_derivatives(self, l1, l2):
        """d(T_m)/dl1, d(T_m)/dl2, d(T_c)/dl1, d(T_c)/dl2 of the dimensionless tensions."""
        w1, w2 = self.dw(l1, l2)
        w11, w12, w22 = self.d2w(l1, l2)
        tm1 = w11 / l2
        tm2 = w12 / l2 - w1 / l2**2
        tc1 = w12 / l1 - w2 / l1**2
        tc2 = w22 / l1
        return tm1, tm2, tc1, tc2

    def tensions_and_derivatives(self, l1, l2):
        """(T_m, T_c, dT_m/dl1, dT_m/dl2): what the meridional balance needs, in one pass."""
        w1, w2 = self.dw(l1, l2)
        w11, w12, _ = self.d2w(l1, l2)
        return w1 / l2, w2 / l1, w11 / l2, w12 / l2 - w1 / l2**2

    def stresses(self, l1, l2):
        """Dimensionless Cauchy stresses (sigma_m, sigma_c) / C1."""
        w1, w2 = self.dw(l1, l2)
        return l1 * w1, l2 * w2

    def natural_width(self, l_other, tol=1e-13, max_iter=60):
        """
        Stretch ``l`` at which the tension across the other direction vanishes.

        ``dw/dl(l, l_other) = 0``: the uniaxial (wrinkled) state of tension-field theory.  The
        law is symmetric in its two arguments, so one function serves both directions.
        Generic Newton iteration; laws with a closed form override it.
        """
        l_other = np.asarray(l_other, dtype=float)
        x = 1.0 / np.sqrt(l_other)
        for _ in range(max_iter):
            g, _ = self.dw(x, l_other)
            gx, _, _ = self.d2w(x, l_other)
            step = g / gx
            x = np.maximum(x - step, 0.5 * x)
            if np.all(np.abs(step) < tol * x):
                break
        return x

    def equibiaxial_pressure(self, stretch):
        """
        Dimensionless pressure P r0 / (C1 h) of a sphere inflated to the given stretch.

        Laplace's law on a sphere of radius ``stretch * r0``: ``P = 2 T / (stretch r0)``.
        """
        t, _ = self.tensions(stretch, stretch)
        return 2.0 * t / stretch


class MooneyRivlin(MembraneLaw):
    """
    Mooney-Rivlin, paper Eq. (24): ``W = C1 [(I1 - 3) + alpha (I2 - 3)]``.

    ``alpha = C2 / C1``; ``alpha = 0`` is neo-Hookean.  With Eqs. (25)-(26),
    ``dw/dl1 = 2 (1 + alpha l2^2)(l1 - l1^-3 l2^-2)``.
    """

    name = "mooney-rivlin"

    def __init__(self, alpha: float = 0.2):
        self.alpha = non_negative("alpha", alpha, "1")

    def __repr__(self):
        return f"MooneyRivlin(alpha={self.alpha!r})"

    def w(self, l1, l2):
        a = self.alpha
        i1 = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2)
        i2 = l1**2 * l2**2 + 1.0 / l1**2 + 1.0 / l2**2
        return (i1 - 3.0) + a * (i2 - 3.0)

    def dw(self, l1, l2):
        a = self.alpha
        s1, s2 = l1 * l1, l2 * l2
        q = 1.0 / (s1 * s2)                   # the thickness stretch squared
        w1 = 2.0 * (1.0 + a * s2) * (l1 - q / l1)
        w2 = 2.0 * (1.0 + a * s1) * (l2 - q / l2)
        return w1, w2

    def d2w(self, l1, l2):
        a = self.alpha
        s1, s2 = l1 * l1, l2 * l2
        q = 1.0 / (s1 * s2)
        w11 = 2.0 + 6.0 * q / s1 + a * (2.0 * s2 + 6.0 / (s1 * s1))
        w12 = 4.0 * q / (l1 * l2) + 4.0 * a * l1 * l2
        w22 = 2.0 + 6.0 * q / s2 + a * (2.0 * s1 + 6.0 / (s2 * s2))
        return w11, w12, w22

    def natural_width(self, l_other, tol=None, max_iter=None):
        # dw/dl = 0  <=>  l^4 l_other^2 = 1 (complex input kept: complex-step derivatives)
        l_other = np.asarray(l_other)
        return 1.0 / np.sqrt(l_other if np.iscomplexobj(l_other) else l_other.astype(float))


class NeoHookean(MooneyRivlin):
    """Neo-Hookean membrane: Mooney-Rivlin with alpha = 0."""

    name = "neo-hookean"

    def __init__(self):
        super().__init__(alpha=0.0)

    def __repr__(self):
        return "NeoHookean()"
