"""
Campaign design: the predicted precision of k and g against the identification's own scatter.

``design.campaign_precision`` predicts the covariance of the two steps from the Fisher
information; here it is checked against Monte Carlo of the identification code itself
(``identify.fit_c1v`` and ``fit_epsilon`` on per-run C1 drawn with the stated relative errors),
an independent computation.  ``recommend`` must meet the precision it reports, and say so when it
cannot.  An undetermined parameter is flagged instead of given a meaningless interval.
"""

import math

import numpy as np
import pytest

from cell_injection.analysis import identify
from cell_injection.analysis.design import breakage_velocity_mm_s, campaign_precision, recommend
from cell_injection.mechanics.rate_law import RateLaw

LAW = RateLaw(0.0624, 0.0359, 0.0917, 0.6, 2.5, 3.3, name="test")    # g0 + 1/g1 = 1 exactly
REL = 0.06


def rel_bound(kind, value):
    return REL * (1.0 + 0.1 * value) if kind == "v" else REL


DESIGN = [("v", 0.2, 6), ("v", 1.1, 6), ("v", 2.0, 6), ("a", 1.0, 8), ("a", 10.0, 8)]


def _c1v(v):
    return LAW.k0 + LAW.k1 * v + LAW.k2 * v * v


def test_predicted_precision_matches_the_identification_scatter():
    pred = campaign_precision(LAW, DESIGN, rel_bound)
    rng = np.random.default_rng(0)
    ks, gs = [], []
    v = np.repeat([0.2, 1.1, 2.0], 6)
    a = np.repeat([1.0, 10.0], 8)
    va = np.array([breakage_velocity_mm_s(x) for x in a])
    for _ in range(300):
        c = _c1v(v) * (1 + np.array([rel_bound("v", x) for x in v]) * rng.standard_normal(v.size))
        kfit = identify.fit_c1v(v, c, np.array([rel_bound("v", x) for x in v]) * _c1v(v))
        eps_true = LAW.g0 + 1.0 / (LAW.g1 + LAW.g2 * a)
        ca = _c1v(va) * eps_true * (1 + REL * rng.standard_normal(a.size))
        eps, cov = identify.reduction_coefficients(kfit, va, ca, REL * _c1v(va) * eps_true)
        gfit = identify.fit_epsilon(a, eps, cov)
        ks.append([kfit.values[n] for n in ("k0", "k1", "k2")])
        if gfit.ok:
            gs.append([gfit.values["g0"], math.log(gfit.values["g2"])])
    ks, gs = np.array(ks), np.array(gs)
    assert len(gs) >= 290                      # step 2 is posed in (nearly) every draw
    # 300 draws: a standard deviation to about +-4 %; the chi-square scaling of the intervals
    # and the nonlinearity of step 2 leave the rest
    for i, n in enumerate(("k0", "k1", "k2")):
        assert np.std(ks[:, i]) == pytest.approx(pred.stderr[n], rel=0.15), n
    assert np.std(gs[:, 0]) == pytest.approx(pred.stderr["g0"], rel=0.2)
    # g2 is skewed (fitted on a log scale): its spread in log against the relative prediction
    assert np.std(gs[:, 1]) == pytest.approx(pred.stderr["g2"] / LAW.g2, rel=0.3)


def test_recommendation_meets_its_target_and_says_when_it_cannot():
    kw = dict(velocities_mm_s=np.linspace(0.2, 2.0, 10), accelerations_mm_s2=(1, 2, 5, 10))
    loose = recommend(LAW, 0.5, rel_bound, **kw, max_runs=1000)
    tight = recommend(LAW, 0.25, rel_bound, **kw, max_runs=5000)
    assert loose.met and tight.met
    for rec, target in ((loose, 0.5), (tight, 0.25)):
        assert max(rec.precision.rel_halfwidth.values()) <= target
        assert rec.runs == sum(n for _, _, n in rec.precision.design)
    assert tight.runs > 2 * loose.runs          # half the half-width: about four times the runs
    short = recommend(LAW, 0.05, rel_bound, **kw, max_runs=100)
    assert not short.met and "k1" in short.notes[0]


def test_an_undetermined_parameter_is_flagged_not_printed():
    # only large accelerations: epsilon has reached its asymptote g0, the rate g2 is not seen
    a = np.linspace(8.0, 15.0, 6)
    rng = np.random.default_rng(0)
    eps = LAW.g0 + 1.0 / (LAW.g1 + LAW.g2 * a) + 0.03 * rng.standard_normal(a.size)
    fit = identify.fit_epsilon(a, eps, np.diag(np.full(a.size, 0.03 ** 2)))
    assert fit.ok
    assert "g2" in fit.undetermined and "cell-injection design" in fit.undetermined["g2"]
    assert fit.as_dict()["ci95"]["g2"] is None
    assert "g0" not in fit.undetermined


def test_campaign_design_option_recommends_without_simulating(tmp_path, capsys):
    from cell_injection import cli

    assert cli.main(["campaign", "--design", "60", "--c1-factor-std", "0"]) == 0
    out = capsys.readouterr().out
    assert "predicted 95 % half-widths" in out and "g2" in out
    # the runs it recommends are printed per setting, and no log was written
    assert "v = 0.2 mm/s" in out and not list(tmp_path.iterdir())
    assert cli.main(["campaign"]) == 2               # neither --out nor --design
    assert "--out" in capsys.readouterr().err
