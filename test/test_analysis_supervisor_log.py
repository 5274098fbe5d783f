"""End to end through the supervisor: a simulated-time injection logged to MCAP, then analysed.

The injection runs in cell_injection.supervision.simulate (stage, cell, PVDF chain, supervisor:
slow approach, contact detection, pierce, puncture, retract) with the supervision tests' stand-in
master curve (test/supervision_fakes.py: Phi = 6 delta^1.5); the analysis is given the same curve.
The contact happens during the slow approach (0.1 mm/s) and the pierce starts only once the
supervisor has seen the force rise, so C1 varies over the run.  A single run cannot identify the
rate law, so here the shape of C1 over the run comes from the known law (``initial_law``); what
is tested is the per-run analysis of a real supervisor log: contact, puncture, C1 at breakage.
"""

import numpy as np
import pytest

from cell_injection.analysis.campaign import AnalysisOptions, analyze
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.loaders import load_mcap
from cell_injection.mechanics.rate_law import ZEBRAFISH
from cell_injection.supervision.simulate import simulate_injection

supervision_fakes = pytest.importorskip("supervision_fakes")


def stand_in_curve(spec):
    return (lambda d: 6.0 * np.asarray(d, float) ** 1.5), 0.8, "supervision stand-in"


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    path = tmp_path_factory.mktemp("sup") / "v1mm_s.mcap"
    sim = simulate_injection(cell=supervision_fakes.fake_cell(), velocity_mm_s=1.0, seed=3, log_path=path)
    return sim, path


def test_supervisor_log_is_analysed_to_the_truth(logged):
    sim, path = logged
    k = sim.true_puncture_index
    assert k is not None
    # the stand-in model's describe() has no tip radius; the fit does not need it but the spec does
    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=1)
    c = analyze([(str(path), lambda: load_mcap(path))], opts, curves=CurveCache(stand_in_curve), progress=None)
    e = c.runs[0]
    assert e.status == "ok", e.error
    f = e.fit
    assert e.kind == "constant-velocity"                         # from the logged pierce mode
    assert abs(f.c1_Pa - sim.c1_Pa[k]) < 4.5 * f.c1_stderr_Pa
    assert abs(f.puncture_deformation_m - sim.true_puncture_deformation_m) < 4.5 * f.puncture_deformation_stderr_m
    z_contact = sim.tip_z_m[sim.true_contact_index]
    assert abs(f.contact_position_m - z_contact) < 4.5 * f.contact_position_stderr_m + 1e-6
    assert abs(f.velocity_mm_s - 1.0) < 0.01
    # the logged relaxation of the force after the puncture was used, and the residual is noise
    assert f.fit_residual_N < 3 * f.noise_N


def _campaign_logs(folder):
    """Constant-velocity and accelerated injections through the supervisor, one log each.

    Seeds are taken from 5 upwards until the supervisor sees a real puncture (the needle moving
    into the cell when the membrane breaks): some seeds stop an accelerated pierce on a noise
    dip at its start, which is the supervisor's business, not what is tested here.
    """
    plan = [("velocity_mm_s", v) for v in (0.8, 1.0, 1.2, 1.5, 2.0)]
    plan += [("acceleration_mm_s2", a) for a in (2.0, 4.0, 8.0, 12.0)]
    out = []
    for i, (key, value) in enumerate(plan):
        for seed in range(5, 40):
            path = folder / f"{key}_{value:g}.mcap"
            sim = simulate_injection(cell=supervision_fakes.fake_cell(), seed=seed, log_path=path, **{key: value})
            k = sim.true_puncture_index
            if k is not None and sim.velocity_m_s[k] < 0:
                break
        out.append((sim, path))
    return out


def test_supervisor_campaign_identifies_the_rate_law(tmp_path):
    from analysis_synthetic import identifiable_truth

    logs = _campaign_logs(tmp_path)
    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=6)
    c = analyze([(str(p), (lambda p=p: load_mcap(p))) for _, p in logs], opts,
                curves=CurveCache(stand_in_curve), progress=None)
    assert [e.status for e in c.runs] == ["ok"] * len(logs)
    assert [e.kind for e in c.runs] == ["constant-velocity"] * 5 + ["accelerated"] * 4
    for e, (sim, _) in zip(c.runs, logs):
        k = sim.true_puncture_index
        assert abs(e.fit.c1_Pa - sim.c1_Pa[k]) < 5 * e.fit.c1_stderr_Pa, e.source
        assert e.fit.fit_residual_N < 2 * e.fit.noise_N, e.source       # the model describes the run
    k_true, g_true = identifiable_truth()
    assert c.k.ok and c.g.ok, (c.k.reason, c.g.reason)
    for fit, truth in ((c.k, k_true), (c.g, g_true)):
        wide = fit.interval(0.997)
        for name, value in truth.items():
            assert wide[name][0] < value < wide[name][1], (fit.name, name, value, wide[name])
