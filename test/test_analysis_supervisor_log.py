"""
End to end through the supervisor: a simulated-time injection logged to MCAP, then analysed.

The injection runs in cell_injection.supervision.simulate (stage, cell, PVDF chain, supervisor:
fast approach to the standoff, one constant velocity through contact and puncture, retract) with
the supervision tests' stand-in master curve (test/supervision_fakes.py: Phi = 6 delta^1.5); the
analysis is given the same curve.  A single run cannot identify the rate law, so here the shape
of C1 over the run comes from the known law (``initial_law``); what is tested is the per-run
analysis of a real supervisor log: contact, puncture, C1 at breakage.
The campaign through the supervisor with the real model is test_analysis_campaign.py.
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
    path = tmp_path_factory.mktemp("sup") / "v1mm_s"
    sim = simulate_injection(
        cell=supervision_fakes.fake_cell(), pierce_velocity_m_s=1e-3, seed=3, log_path=path
    )
    return sim, path


def test_supervisor_log_is_analysed_to_the_truth(logged):
    sim, path = logged
    k = sim.true_puncture_index
    assert k is not None
    # the stand-in model's describe() has no tip radius; the fit does not need it but the spec does
    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=1)
    c = analyze(
        [(str(path), lambda: load_mcap(path))],
        opts,
        curves=CurveCache(stand_in_curve),
        progress=None,
    )
    e = c.runs[0]
    assert e.status == "ok", e.error
    f = e.fit
    assert e.kind == "constant-velocity"                         # from the logged pierce mode
    assert abs(f.c1_Pa - sim.c1_Pa[k]) < 4.5 * f.c1_stderr_Pa
    assert (
        abs(f.puncture_deformation_m - sim.true_puncture_deformation_m)
        < 4.5 * f.puncture_deformation_stderr_m
    )
    z_contact = sim.tip_z_m[sim.true_contact_index]
    assert abs(f.contact_position_m - z_contact) < 4.5 * f.contact_position_stderr_m + 1e-6
    assert abs(f.velocity_mm_s - 1.0) < 0.01
    # the logged relaxation of the force after the puncture was used, and the residual is noise
    assert f.fit_residual_N < 3 * f.noise_N


def test_aborted_pierce_is_no_puncture(tmp_path):
    """
    A pierce the supervisor aborts before the membrane breaks (here: a short overrun limit) on
    the real model: the force falls because the needle stops (C1 follows the speed), not because
    the
    membrane broke.  The analysis says so, naming the file, and analyses the good run beside it.
    """
    bad = tmp_path / "aborted"
    sim = simulate_injection(pierce_velocity_m_s=1e-3, seed=0,
                             supervisor={"max_pierce_depth_m": 30e-6},
                             log_path=bad)
    assert sim.true_puncture_index is None and sim.final_phase.label == "aborted"
    good = tmp_path / "good"
    ok = simulate_injection(pierce_velocity_m_s=1e-3, seed=0, log_path=good)
    assert ok.true_puncture_index is not None
    c = analyze([(str(p), (lambda p=p: load_mcap(p))) for p in (bad, good)], progress=None)
    a, b = c.runs
    assert a.status == "error" and str(bad) in a.error and "no puncture" in a.error, a.error
    assert "slows down or is withdrawn" in a.error
    assert b.status == "ok", b.error


def test_a_log_without_the_truth_topic_is_analysed_the_same(logged, tmp_path):
    """
    A rig logs needle_state and injection_force (WrenchStamped) only: the analysis gives the
    same numbers as with the simulation's truth beside them, which it uses only for reporting.
    """
    from mcap.reader import make_reader

    from cell_injection.recording.bag import bag_paths
    from cell_injection.recording.reader import read_log
    from cell_injection.recording.writer import McapLogWriter

    sim, path = logged
    source = read_log(path)
    rig = tmp_path / "rig.mcap"
    metadata = {name: {k: source.metadata_value(name, k) for k in rec}
                for name, rec in source.metadata.items()}
    with open(bag_paths(path)[0], "rb") as f, McapLogWriter(rig, metadata) as w:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic != "/simulation_truth":
                w.write(channel.topic, schema.name, message.data, message.log_time)
    rig_log = read_log(rig)
    assert rig_log.truth is None and "/simulation_truth" not in rig_log.topics
    assert len(rig_log.force) == len(source.force)

    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=1)
    runs = {}
    for name, p in (("sim", path), ("rig", rig)):
        c = analyze([(str(p), lambda p=p: load_mcap(p))], opts, curves=CurveCache(stand_in_curve),
                    progress=None)
        runs[name] = c.runs[0]
        assert runs[name].status == "ok", runs[name].error
    assert load_mcap(rig).truth == {} and load_mcap(path).truth
    a, b = runs["sim"].fit, runs["rig"].fit
    assert b.c1_Pa == a.c1_Pa and b.puncture_deformation_m == a.puncture_deformation_m
    assert b.contact_position_m == a.contact_position_m
