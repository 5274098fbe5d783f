"""
``cell-injection campaign``: the plan of a campaign, its logs, and their format.

The format test runs the supervisor node on a ROS graph (stage, sensor and model nodes beside it,
no real-time requirement: the run only has to start and log a few messages) and compares its log
with a campaign log: the same topics with the same types and the same metadata records with the
same keys, so that ``analyze`` cannot tell the two apart.
"""

import json
import time

import numpy as np
import pytest

from cell_injection import topics
from cell_injection.errors import ParameterError
from cell_injection.recording.reader import read_log
from cell_injection.supervision.campaign import CampaignSpec, embryo_law, plan_runs
from cell_injection.supervision.cli import spec_from_args
from cell_injection.cli import build_parser


def test_plan_draws_each_embryo_and_never_places_the_prior_at_the_truth():
    spec = CampaignSpec(velocities_mm_s=(0.5, 1.0), accelerations_mm_s2=(2.0,),
                        runs_per_setting=200, cell_radius_std_um=10.0, c1_factor_std=0.1,
                        cell_top_std_m=5e-6, seed=4)
    runs = plan_runs(spec)
    assert len(runs) == spec.n_runs == 600
    assert plan_runs(spec) == runs                            # deterministic for a seed
    assert plan_runs(CampaignSpec(**{**spec.__dict__, "seed": 5})) != runs
    err = np.array([r["expected_cell_top_z_m"] - r["cell_top_z_m"] for r in runs])
    assert np.all(err != 0.0)
    # the microscope's error has the stated spread and no bias (600 draws: 3 standard errors)
    assert err.std() == pytest.approx(5e-6, rel=0.1)
    assert abs(err.mean()) < 3 * 5e-6 / np.sqrt(600)
    radius = np.array([r["cell_radius_um"] for r in runs])
    assert np.all(np.mod(radius, spec.cell_radius_step_um) == 0)
    assert radius.std() == pytest.approx(10.0, rel=0.15)
    # an embryo rests on the slide: a larger one has a higher top (2 r0 above the slide)
    tops = np.array([r["cell_top_z_m"] for r in runs])
    assert np.allclose(tops, 2e-6 * (radius - spec.cell_radius_um))
    log_factor = np.log([r["c1_factor"] for r in runs])
    assert log_factor.std() == pytest.approx(0.1, rel=0.1)
    assert len({r["log_name"] for r in runs}) == 600
    assert len({r["noise_seed"] for r in runs}) > 590


def test_embryo_law_scales_c1_at_every_rate():
    from cell_injection.mechanics.rate_law import ZEBRAFISH, ConstantRateLaw

    law = embryo_law(ZEBRAFISH, 1.3)
    for v, a in ((0.2, 0.0), (2.0, 0.0), (1.0, 8.0)):
        assert law.c1_Pa(v, a) == pytest.approx(1.3 * ZEBRAFISH.c1_Pa(v, a), rel=1e-12)
    assert embryo_law(ConstantRateLaw(1e5), 0.5).c1_Pa(1.0) == pytest.approx(5e4)


@pytest.mark.parametrize("argv, name", [
    (["--velocities-mm-s", "1,-2"], "velocities_mm_s"),
    (["--velocities-mm-s", "none", "--accelerations-mm-s2", "none"], "velocities_mm_s"),
    (["--runs-per-setting", "0"], "runs_per_setting"),
    (["--k", "0.06,0.03,0.09"], "g"),
    (["--k=-0.06,0.03,0.09", "--g", "0.6,2.5,3.3"], "k0"),
    (["--noise-std-mv=-1"], "noise_std_V"),
    (["--velocities-mm-s", "fast"], "velocities_mm_s")])
def test_bad_options_name_the_parameter(argv, name):
    args = build_parser().parse_args(["campaign", "--out", "x", *argv])
    with pytest.raises(ParameterError) as exc:
        spec_from_args(args)
    assert exc.value.name == name


def test_custom_law_from_the_command_line():
    args = build_parser().parse_args(["campaign", "--out", "x", "--k", "0.05,0.04,0.1",
                                      "--g", "0.5,2,3"])
    law = spec_from_args(args).base_law()
    assert (law.k0, law.k1, law.k2, law.g0, law.g1, law.g2) == (0.05, 0.04, 0.1, 0.5, 2, 3)


@pytest.fixture(scope="module")
def small_campaign(tmp_path_factory):
    from cell_injection.cli import main

    out = tmp_path_factory.mktemp("campaign")
    code = main(["campaign", "--out", str(out), "--velocities-mm-s", "1,2",
                 "--accelerations-mm-s2", "5", "--runs-per-setting", "1", "--seed", "3",
                 "--workers", "1", "--quiet"])
    assert code == 0
    return out, json.loads((out / "campaign.json").read_text())


def test_campaign_writes_one_analysable_log_per_run(small_campaign):
    from cell_injection.analysis.loaders import load_mcap

    out, summary = small_campaign
    runs = summary["runs"]
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == sorted(
        r["log_name"] for r in runs
    )
    assert [r["final_phase"] for r in runs] == ["done"] * 3
    for r in runs:
        log = read_log(out / r["log_name"])
        assert not log.recovered
        sup = log.metadata["supervisor"]
        # what the lab knows: the microscope's estimate and its spread, not the truth
        assert json.loads(sup["expected_cell_top_z_m"]) == r["expected_cell_top_z_m"]
        assert json.loads(sup["cell_top_std_m"]) == pytest.approx(5e-6, rel=1e-12)
        assert json.loads(log.metadata["sensor"]["cell_top_z_m"]) == r["cell_top_z_m"]
        # the lab's model runs the nominal law; the simulated embryo carries its own factor
        assert log.metadata["model"]["rate_law"] == "zebrafish"
        assert json.loads(log.metadata["sensor"]["k0"]) == pytest.approx(
            0.0624 * r["c1_factor"], rel=1e-12)
        run = load_mcap(out / r["log_name"])
        assert run.force_N.size > 500
    v1, v2, a5 = runs
    assert v1["velocity_at_puncture_mm_s"] == pytest.approx(1.0, rel=1e-9)
    assert a5["acceleration_at_puncture_mm_s2"] == pytest.approx(5.0, rel=1e-9)


def test_campaign_log_has_the_supervisor_log_format(small_campaign, ros_context, spin, tmp_path):
    """Topics, types and metadata keys of a supervisor-node log and of a campaign log agree."""
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from cell_injection.nodes.model_node import ModelNode
    from cell_injection.nodes.sensor_node import SensorNode
    from cell_injection.nodes.stage_node import StageNode
    from cell_injection.nodes.supervisor_node import SupervisorNode
    from fake_cell_model import fake_model_factory
    from rosutil import wait_until
    from supervision_fakes import FakeModel

    spin(StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=200.0)]))
    spin(SensorNode(model_factory=lambda values: FakeModel(), context=ros_context,
                    parameter_overrides=[Parameter("sample_rate_Hz", value=200.0)]))
    spin(ModelNode(model_factory=fake_model_factory, context=ros_context))
    sv = spin(SupervisorNode(context=ros_context, parameter_overrides=[
        Parameter("log_dir", value=str(tmp_path)), Parameter("log_name", value="graph"),
        Parameter("force_timeout_s", value=5.0),
        # a long approach (2 mm at 0.2 mm/s): the run is still on its way while the test reads
        Parameter("approach_velocity_m_s", value=0.2e-3)]))
    deadline = time.monotonic() + 20.0
    ok, message = False, ""
    while not ok and time.monotonic() < deadline:
        ok, message = sv.start_run()
        time.sleep(0.05)
    assert ok, message
    # a few hundred messages and every peer's parameters (fetched within peer_timeout_s); the
    # run need not finish
    writer = sv._writer
    assert wait_until(lambda: writer.message_count > 300, 20.0)
    time.sleep(sv.parameters_dict()["peer_timeout_s"])
    sv.close()
    graph = read_log(tmp_path / "graph")

    out, summary = small_campaign
    sim = read_log(out / summary["runs"][0]["log_name"])
    assert set(graph.metadata) == set(sim.metadata) == {"supervisor", "stage", "sensor", "model"}
    for record in graph.metadata:
        assert set(graph.metadata[record]) == set(sim.metadata[record]), record

    def types(log):
        return {t.topic: t.type_name for t in log.topics.values()}

    assert types(graph) == types(sim)
    assert types(sim) == {t.log_name: t.type_name for t in topics.RECORDED}


def test_analyze_reads_a_campaign_as_strict_json(small_campaign, capsys):
    """
    `cell-injection analyze DIR/run*` on campaign logs: every run analysed, a strict JSON
    report (an accelerated run's C1 shape that vanishes in contact once made it singular / inf).
    """
    from cell_injection.cli import main

    out, summary = small_campaign
    logs = [str(out / r["log_name"]) for r in summary["runs"]]
    capsys.readouterr()
    assert main(["analyze", *logs, "--json", "--quiet"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in report["runs"]] == ["ok"] * 3
