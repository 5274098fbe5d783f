"""End to end: a synthetic campaign with the zebrafish rate law through the real sensor chain.

Tolerances come from the analysis' own standard errors, whose calibration is checked separately
(test_analysis_fit.py, Monte Carlo): per-run C1 within 4.5 standard errors of the truth (12 runs:
a 4.5-sigma miss has odds ~1e-4), the identified k and g inside their 99.7 % intervals around
what the runs can identify (C1 at a = 0 is C1v(v) * epsilon(0): the identifiable coefficients are
k * epsilon(0) and g rescaled so that epsilon(0) = 1, see analysis_synthetic.identifiable_truth).
The raised-noise campaign doubles the sensor noise.
"""

import numpy as np
import pytest

from analysis_synthetic import fake_curve_factory, identifiable_truth, make_campaign
from cell_injection.analysis.campaign import ACCELERATED, CONSTANT, analyze
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.report import report


def _campaign(noise_std_V, seed):
    runs = make_campaign(seed=seed, noise_std_V=noise_std_V)
    loaders = [(r.source, (lambda r=r: r)) for r, _ in runs]
    return runs, analyze(loaders, curves=CurveCache(fake_curve_factory), progress=None)


@pytest.fixture(scope="module")
def nominal():
    return _campaign(1e-3, seed=1)


@pytest.fixture(scope="module")
def noisy():
    return _campaign(2e-3, seed=1)


def test_every_run_is_analysed_and_classified(nominal):
    runs, c = nominal
    assert [e.status for e in c.runs] == ["ok"] * len(runs)
    kinds = [e.kind for e in c.runs]
    assert kinds.count(CONSTANT) == 7 and kinds.count(ACCELERATED) == 7


@pytest.mark.parametrize("which", ["nominal", "noisy"])
def test_per_run_c1_within_its_error(which, request):
    runs, c = request.getfixturevalue(which)
    for e, (_, info) in zip(c.runs, runs):
        f = e.fit
        assert abs(f.c1_Pa - info["c1_Pa"]) < 4.5 * f.c1_stderr_Pa, e.source
        # breakage speed: exact, or a few samples off where the noise blurs the drop (1 ms each)
        assert abs(f.velocity_mm_s - info["speed_mm_s"]) <= 3e-3 * f.acceleration_mm_s2 * 1.001 + 1e-9
        # the standard error is a few percent, not a vacuous 100 %
        assert f.c1_stderr_Pa < 0.25 * f.c1_Pa


def test_per_run_deformation_and_puncture_at_nominal_noise(nominal):
    runs, c = nominal
    for e, (_, info) in zip(c.runs, runs):
        f = e.fit
        assert abs(f.puncture_index - info["puncture_index"]) <= 1, e.source
        assert abs(f.puncture_deformation_m - info["deformation_m"]) < 4.5 * f.puncture_deformation_stderr_m
        assert abs(f.puncture_force_N - info["force_N"]) < 4.5 * f.puncture_force_stderr_N
        # the deformation is known to a few um, against ~150-250 um
        assert f.puncture_deformation_stderr_m < 0.05 * info["deformation_m"]


@pytest.mark.parametrize("which", ["nominal", "noisy"])
def test_rate_law_recovered_within_intervals(which, request):
    _, c = request.getfixturevalue(which)
    k_true, g_true = identifiable_truth()
    assert c.k.ok and c.g.ok, (c.k.reason, c.g.reason)
    for fit, truth in ((c.k, k_true), (c.g, g_true)):
        wide = fit.interval(0.997)
        for name, value in truth.items():
            lo, hi = wide[name]
            assert lo < value < hi, (fit.name, name, value, wide[name])
            assert fit.ci95[name][0] > lo and fit.ci95[name][1] <= hi     # 95 % inside 99.7 %


def test_more_noise_widens_the_intervals(nominal, noisy):
    _, lo = nominal
    _, hi = noisy

    def width(fit, name):
        a, b = fit.ci95[name]
        return b - a

    for name in ("k0", "k1", "k2"):
        assert width(hi.k, name) > 1.3 * width(lo.k, name)
    for name in ("g0", "g2"):
        assert width(hi.g, name) > 1.3 * width(lo.g, name)
    c1_lo = np.array([e.fit.c1_stderr_Pa / e.fit.c1_Pa for e in lo.runs])
    c1_hi = np.array([e.fit.c1_stderr_Pa / e.fit.c1_Pa for e in hi.runs])
    # twice the noise, about twice the relative error of every run
    assert np.all(c1_hi > 1.4 * c1_lo) and np.median(c1_hi / c1_lo) < 3.0


def test_report_is_strict_json_with_units_in_keys(nominal):
    import json

    _, c = nominal
    rep = report(c)
    text = json.dumps(rep, allow_nan=False)
    back = json.loads(text)
    run0 = back["runs"][0]
    for key in ("file", "c1_Pa", "c1_stderr_Pa", "fit_residual_N", "puncture_force_N", "puncture_deformation_m",
                "velocity_mm_s", "acceleration_mm_s2", "contact_time_s", "puncture_time_s", "warnings"):
        assert key in run0
    camp = back["campaign"]
    assert camp["k"]["status"] == "ok" and set(camp["k"]["ci95"]) == {"k0", "k1", "k2"}
    assert camp["g"]["status"] == "ok" and set(camp["g"]["values"]) == {"g0", "g1", "g2"}
    assert camp["n_analysed"] == 14 and camp["n_failed"] == 0
