"""Constitutive law, rate law and geometry: analytic checks and input validation."""

import math

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.mechanics import (SIMULATION, ZEBRAFISH, CellGeometry, ConstantRateLaw,
                                      MooneyRivlin, NeoHookean, RateLaw)
from cell_injection.mechanics.constitutive import MembraneLaw


@pytest.mark.parametrize("alpha", [0.0, 0.2, 1.0])
def test_inflated_sphere_law(alpha):
    # P r0 / (C1 h) = 4 (1/L - 1/L^7)(1 + alpha L^2): Laplace on a sphere of radius L r0 with
    # the Mooney-Rivlin tension; the law's tensions must reproduce the closed form.
    law = MooneyRivlin(alpha)
    L = np.linspace(1.0, 3.0, 41)
    expected = 4.0 * (1 / L - 1 / L**7) * (1 + alpha * L**2)
    np.testing.assert_allclose(law.equibiaxial_pressure(L), expected, rtol=1e-13, atol=1e-15)


def test_derivatives_match_finite_differences():
    law = MooneyRivlin(0.3)
    rng = np.random.default_rng(1)
    l1, l2 = rng.uniform(0.7, 2.0, 50), rng.uniform(0.7, 2.0, 50)
    h = 1e-6
    w1, w2 = law.dw(l1, l2)
    np.testing.assert_allclose(w1, (law.w(l1 + h, l2) - law.w(l1 - h, l2)) / (2 * h), rtol=1e-7)
    np.testing.assert_allclose(w2, (law.w(l1, l2 + h) - law.w(l1, l2 - h)) / (2 * h), rtol=1e-7)
    w11, w12, w22 = law.d2w(l1, l2)
    np.testing.assert_allclose(
        w11, (law.dw(l1 + h, l2)[0] - law.dw(l1 - h, l2)[0]) / (2 * h), rtol=1e-6
    )
    np.testing.assert_allclose(
        w12, (law.dw(l1, l2 + h)[0] - law.dw(l1, l2 - h)[0]) / (2 * h), rtol=1e-6
    )
    np.testing.assert_allclose(
        w22, (law.dw(l1, l2 + h)[1] - law.dw(l1, l2 - h)[1]) / (2 * h), rtol=1e-6
    )
    tm1, tm2, tc1, tc2 = law.tension_derivatives(l1, l2)
    tm = lambda a, b: law.tensions(a, b)[0]  # noqa: E731
    tc = lambda a, b: law.tensions(a, b)[1]  # noqa: E731
    np.testing.assert_allclose(tm1, (tm(l1 + h, l2) - tm(l1 - h, l2)) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(tm2, (tm(l1, l2 + h) - tm(l1, l2 - h)) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(tc1, (tc(l1 + h, l2) - tc(l1 - h, l2)) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(tc2, (tc(l1, l2 + h) - tc(l1, l2 - h)) / (2 * h), rtol=1e-6)


def test_unstretched_membrane_is_stress_free_and_energy_zero():
    law = MooneyRivlin(0.2)
    assert law.w(1.0, 1.0) == pytest.approx(0.0, abs=1e-15)
    assert law.tensions(1.0, 1.0) == pytest.approx((0.0, 0.0), abs=1e-15)


def test_small_strain_modulus_is_2c1_times_1_plus_alpha():
    # Linearised, an incompressible MR membrane has shear modulus mu = 2 C1 (1 + alpha): the
    # equibiaxial tension at stretch 1 + e is T = 6 mu h e + O(e^2) (plane stress, E = 3 mu).
    e = 1e-6
    for alpha in (0.0, 0.2, 0.7):
        t, _ = MooneyRivlin(alpha).tensions(1 + e, 1 + e)
        mu = 2 * (1 + alpha)
        assert t / e == pytest.approx(6 * mu, rel=1e-5)


def test_natural_width_generic_newton_agrees_with_closed_form():
    law = MooneyRivlin(0.4)
    lo = np.linspace(0.8, 2.5, 20)
    generic = MembraneLaw.natural_width(law, lo)
    np.testing.assert_allclose(generic, law.natural_width(lo), rtol=1e-10)
    # at the natural width the transverse tension vanishes
    _, t2 = law.tensions(lo, law.natural_width(lo))
    np.testing.assert_allclose(t2, 0.0, atol=1e-12)


def test_neo_hookean_is_alpha_zero():
    a, b = np.array([1.1, 1.3]), np.array([0.95, 1.2])
    np.testing.assert_allclose(NeoHookean().w(a, b), MooneyRivlin(0.0).w(a, b))


def test_rate_law_eq27_presets():
    # Eq. (27) evaluated by hand for the zebrafish set at v = 1 mm/s, a = 2 mm/s^2
    c1v = 0.0917 + 0.0359 + 0.0624
    eps = 0.6068 + 1.0 / (2.5358 + 3.3214 * 2.0)
    assert ZEBRAFISH.c1_MPa(1.0, 2.0) == pytest.approx(c1v * eps, rel=1e-14)
    assert SIMULATION.c1_Pa(0.0, 0.0) == pytest.approx(1e6 * 0.057 * (0.6066 + 1 / 2.5333))
    # C1 grows with v and falls with a (the paper's speed effect)
    assert SIMULATION.c1_MPa(1.0) > SIMULATION.c1_MPa(0.6) > SIMULATION.c1_MPa(0.2)
    assert ZEBRAFISH.c1_MPa(1.0, 5.0) < ZEBRAFISH.c1_MPa(1.0, 1.0) < ZEBRAFISH.c1_MPa(1.0, 0.0)
    assert ConstantRateLaw(2e5).c1_Pa(3.0, 4.0) == 2e5


@pytest.mark.parametrize("call, name", [
    (lambda: ZEBRAFISH.c1_MPa(-1.0), "velocity_mm_s"),
    (lambda: ZEBRAFISH.c1_MPa(float("nan")), "velocity_mm_s"),
    (lambda: ZEBRAFISH.c1_MPa(1.0, -2.0), "acceleration_mm_s2"),
    (lambda: ZEBRAFISH.c1_MPa(1.0, float("inf")), "acceleration_mm_s2"),
    (lambda: ConstantRateLaw(0.0), "c1_Pa"),
    (lambda: ConstantRateLaw(-3.0), "c1_Pa"),
    (lambda: RateLaw(-0.1, 0, 0, 1, 1, 1), "k0"),
    (lambda: MooneyRivlin(-0.1), "alpha"),
    (lambda: CellGeometry(-1e-4, 3e-6, 4e-5), "cell_radius_m"),
    (lambda: CellGeometry(0.0, 3e-6, 4e-5), "cell_radius_m"),
    (lambda: CellGeometry(5e-4, 6e-4, 4e-5), "membrane_thickness_m"),
    (lambda: CellGeometry(5e-4, 3e-6, 5e-4), "tip_radius_m"),
    (lambda: CellGeometry(5e-4, float("nan"), 4e-5), "membrane_thickness_m"),
])
def test_bad_input_names_parameter_and_unit(call, name):
    with pytest.raises(ParameterError) as err:
        call()
    assert err.value.name == name
    assert name in str(err.value)
    assert "[" in str(err.value)           # the unit is printed


def test_geometry_scales():
    g = CellGeometry(500e-6, 3e-6, 50e-6)
    assert g.tip_ratio == pytest.approx(0.1)
    assert g.force_scale_N(1e5) == pytest.approx(1e5 * 3e-6 * 500e-6)
    assert g.volume_m3 == pytest.approx(4 / 3 * math.pi * (500e-6) ** 3)
