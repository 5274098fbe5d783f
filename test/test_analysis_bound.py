"""
Per-run C1: the Cramer-Rao bound, and the 95 % intervals over many simulated runs.

The runs are the synthetic injections of ``analysis_synthetic`` (an independent generator: the
rate law, a cubic master curve, a stress criterion, the real PVDF chain).  Over 40 noise seeds a
correct estimator has a median error near 0, a scatter at its bound, and 95 % intervals that hold
the truth in about 38 runs, with the errors at a median of about 0.34 of the interval's
half-width (|z| has median 0.674; 0.674 / 1.96).  The tolerances fail a biased estimator, an
interval twice too narrow (median 0.69, coverage ~68 %) or twice too wide (median 0.17).
"""

import math

import numpy as np
import pytest

from analysis_synthetic import (ALPHA, RADIUS_M, THICKNESS_M, TIP_M, Z_CONTACT_M,
                                fake_curve_factory, make_run)
from cell_injection.analysis.bound import c1_bound
from cell_injection.analysis.chain import ChainSpec, ForwardChain
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.fit import fit_run
from cell_injection.analysis.specs import CellSpec

N_RUNS = 40


@pytest.fixture(scope="module")
def curve():
    return CurveCache(fake_curve_factory)(CellSpec(RADIUS_M, THICKNESS_M, TIP_M, ALPHA))


def chain():
    return ForwardChain(ChainSpec(1000.0, 20.0, 2, 10.0))


def test_bound_of_a_linear_model_is_the_least_squares_variance():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(200, 3))
    a = np.array([1.0, 0.0, 0.0])
    sigma = 0.7
    b = c1_bound(J, a, sigma, contact_column=1, c1_Pa=2.0)
    cov = sigma ** 2 * np.linalg.inv(J.T @ J)
    assert b.bound_Pa == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-10)
    # contact known: the column is removed
    J2 = J[:, [0, 2]]
    assert b.contact_known_Pa == pytest.approx(sigma * math.sqrt(np.linalg.inv(J2.T @ J2)[0, 0]),
                                               rel=1e-10)
    # a prior sigma_p on the contact: the information 1 / sigma_p^2 added (independently: the
    # prior as one more observation row)
    sp = 0.05
    J3 = np.vstack((J, [0.0, sigma / sp, 0.0]))
    ref = sigma * math.sqrt(np.linalg.inv(J3.T @ J3)[0, 0])
    assert c1_bound(J, a, sigma, contact_column=1, prior_sigma_m=sp).bound_Pa == \
        pytest.approx(ref, rel=1e-10)
    assert b.half_noise_Pa == pytest.approx(0.5 * b.bound_Pa, rel=1e-10)
    assert b.contact_known_Pa < b.bound_Pa


def _monte_carlo(curve, prior_sigma_m=None, **kw):
    rng = np.random.default_rng(11)
    rows = []
    for seed in range(N_RUNS):
        run, info = make_run(seed=seed, **kw)
        prior = None
        if prior_sigma_m is not None:
            # the microscope's estimate: drawn from its spread around the true top, never at it
            prior = (Z_CONTACT_M + prior_sigma_m * rng.standard_normal(), prior_sigma_m)
        f = fit_run(run, curve, chain(), contact_prior=prior)
        c = info["c1_Pa"]
        lo, hi = f.c1_ci95_Pa
        err = f.c1_Pa - c
        half = (f.c1_Pa - lo) if err > 0 else (hi - f.c1_Pa)
        rows.append((err / c, lo <= c <= hi, abs(err) / half, f.bound.rel))
    e, cov, tail, bound = (np.array(x) for x in zip(*rows))
    return e, cov, tail, bound


@pytest.mark.parametrize("kw", [{"velocity_mm_s": 1.0},
                                {"velocity_mm_s": 1.0, "prior_sigma_m": 3e-6}])
def test_c1_is_unbiased_at_its_bound_with_calibrated_95_percent_intervals(curve, kw):
    e, covered, tail, bound = _monte_carlo(curve, **kw)
    med = float(np.median(e))
    scatter = 1.4826 * float(np.median(np.abs(e - med)))
    # the median of 40 draws is known to about 1.25 scatter / sqrt(40) = 0.2 scatter
    assert abs(med) < 3.0 * 1.2533 * scatter / math.sqrt(N_RUNS), (med, scatter)
    # efficient: the robust scatter at the bound (a 40-draw MAD is known to about +-18 %)
    ratio = scatter / float(np.median(bound))
    assert 0.65 < ratio < 1.45, ratio
    # the intervals: coverage and width
    assert covered.sum() >= 34, covered.sum()
    assert 0.22 < float(np.median(tail)) < 0.52, np.median(tail)
    assert tail.max() < 5.0


def test_a_prior_on_the_cell_top_shrinks_the_bound_as_it_says(curve):
    run, info = make_run(velocity_mm_s=2.0, seed=5)
    alone = fit_run(run, curve, chain())
    prior = fit_run(run, curve, chain(), contact_prior=(Z_CONTACT_M + 1e-6, 2e-6))
    # the force-alone report says what a 2 um prior would give; the fit with it gets that bound
    promised = alone.bound.with_prior_Pa[2.0] / alone.c1_Pa
    assert prior.bound.rel == pytest.approx(promised, rel=0.2)
    assert prior.bound.rel < alone.bound.rel
    lo, hi = prior.c1_ci95_Pa
    lo0, hi0 = alone.c1_ci95_Pa
    assert hi - lo < hi0 - lo0


@pytest.mark.parametrize("velocity_mm_s, seed", [(0.5, 1), (0.2, 3)])
def test_a_prior_and_the_force_combine_as_independent_gaussian_information(curve, velocity_mm_s,
                                                                           seed):
    # Two independent Gaussian estimates of the contact point combine by their precisions: a
    # prior of the force-alone standard error sigma_d, centred 2 sigma_d from the force-alone
    # estimate, pulls the contact half-way (weight sigma_d^2 / (sigma_d^2 + s^2) = 0.5) and leaves
    # an error of sigma_d / sqrt(2).  A prior weighed in another noise unit than the force's (e.g.
    # the noise before the contact instead of the fit's residual) moves it by 0.29 or 0.59.
    run, _ = make_run(velocity_mm_s=velocity_mm_s, seed=seed)
    alone = fit_run(run, curve, chain())
    z_d, s_d = alone.contact_position_m, alone.contact_position_stderr_m
    both = fit_run(run, curve, chain(), contact_prior=(z_d + 2.0 * s_d, s_d))
    pull = (both.contact_position_m - z_d) / (2.0 * s_d)
    assert pull == pytest.approx(0.5, abs=0.05)
    assert both.contact_position_stderr_m == pytest.approx(s_d / math.sqrt(2.0), rel=0.05)


def test_accelerated_pierce_from_rest_has_a_finite_interval(curve):
    # the paper's protocol: one constant acceleration from rest at the standoff, so the C1 column
    # of the approach (before the accelerated pierce) has no contact in it: it must not make the
    # interval infinite
    from cell_injection.mechanics.rate_law import ZEBRAFISH as L

    run, info = make_run(acceleration_mm_s2=3.0, seed=2)
    run.motion = np.where(run.acceleration_m_s2 != 0.0, 2, 0)

    def shape(speed, accel):
        v, a = 1e3 * np.asarray(speed), 1e3 * np.asarray(accel)
        return (L.k0 + L.k1 * v + L.k2 * v * v) * (L.g0 + 1.0 / (L.g1 + L.g2 * a))

    f = fit_run(run, curve, chain(), shape)
    lo, hi = f.c1_ci95_Pa
    assert math.isfinite(lo) and math.isfinite(hi)
    assert lo < info["c1_Pa"] < hi
    assert hi - lo < 6.0 * f.bound.bound_Pa          # about 2 x 1.96 bounds wide
