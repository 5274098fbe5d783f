"""
Three quantities from where a user gives them to where the analysis reads them back.

The pierce velocity, the needle's tip radius and the sensor's low-pass cut-off, given on the
command line (``cell-injection demo``: ``--pierce-velocity-mm-s``, ``--node-param``) or in a ROS
parameter file, become the nodes' parameters (the demo passes the same ``name:=value`` strings to
its node processes), the nodes' values drive an injection in simulated time (the simulated run
shares the rig's step logic), its log records them under the tables' names, and the analysis
reads them back by the same names.  At every edge one name, and at most one unit conversion:
mm/s -> m/s at the command line, um -> m where a model is built and where the analysis reads the
log; the cut-off is in Hz throughout.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_cell_model import fake_model_factory  # noqa: E402

VELOCITY_MM_S, TIP_RADIUS_UM, CUTOFF_HZ = 0.8, 45.0, 25.0
#: the strength of the stand-in model's cell: it breaks at about d / r0 = 0.2 (the default comes
#: from the real model's stress, which the stand-in's made-up stress exceeds at contact)
CRITICAL_STRESS_PA = 3e5


def _model_factory(values):
    """The nodes' stand-in model (no solves), with the law the model record names."""
    from cell_injection.mechanics.constitutive import MooneyRivlin

    model = fake_model_factory(values)
    model.law = MooneyRivlin(alpha=values["alpha"])
    return model


PARAMS_FILE = f"""\
model_node:
  ros__parameters:
    tip_radius_um: {TIP_RADIUS_UM}
sensor_node:
  ros__parameters:
    tip_radius_um: {TIP_RADIUS_UM}
    lowpass_cutoff_Hz: {CUTOFF_HZ}
    critical_stress_Pa: {CRITICAL_STRESS_PA}
supervisor_node:
  ros__parameters:
    pierce_mode: velocity
    pierce_velocity_m_s: {VELOCITY_MM_S * 1e-3!r}
"""


def _ros_args(how, tmp_path):
    """Per node: the arguments that node's process would get from the demo or the file."""
    if how == "yaml":
        path = tmp_path / "rig.yaml"
        path.write_text(PARAMS_FILE)
        return {name: ["--ros-args", "--params-file", str(path)]
                for name in ("model_node", "sensor_node", "supervisor_node")}
    from cell_injection.cli import build_parser
    from cell_injection.demo import _scenario

    args = build_parser().parse_args([
        "demo", "--pierce-velocity-mm-s", str(VELOCITY_MM_S), "--log-dir", str(tmp_path),
        "--node-param", f"model_node:tip_radius_um:={TIP_RADIUS_UM}",
        "--node-param", f"sensor_node:tip_radius_um:={TIP_RADIUS_UM}",
        "--node-param", f"sensor_node:lowpass_cutoff_Hz:={CUTOFF_HZ}",
        "--node-param", f"sensor_node:critical_stress_Pa:={CRITICAL_STRESS_PA}"])
    params = _scenario(args)["params"]
    return {name: ["--ros-args"] + [arg for k, v in params[name].items()
                                    for arg in ("-p", f"{k}:={v}")]
            for name in ("model_node", "sensor_node", "supervisor_node")}


@pytest.mark.parametrize("how", ["cli", "yaml"])
def test_velocity_tip_radius_and_cutoff_from_the_user_to_the_analysis(ros_context, spin,
                                                                      tmp_path, how):
    from cell_injection.analysis import specs
    from cell_injection.analysis.loaders import load_mcap
    from cell_injection.nodes import model_parameters
    from cell_injection.nodes.model_node import ModelNode
    from cell_injection.nodes.parameters import table_values
    from cell_injection.nodes.sensor_node import SensorNode
    from cell_injection.nodes.supervisor_node import SupervisorNode
    from cell_injection.recording.reader import read_log
    from cell_injection.supervision.log_records import cell_disagreement
    from cell_injection.supervision.simulate import simulate_injection

    ros_args = _ros_args(how, tmp_path)
    model_node = spin(ModelNode(model_factory=_model_factory, context=ros_context,
                                cli_args=ros_args["model_node"]))
    sensor_node = spin(SensorNode(model_factory=_model_factory, context=ros_context,
                                  cli_args=ros_args["sensor_node"]))
    supervisor = spin(SupervisorNode(context=ros_context, cli_args=ros_args["supervisor_node"]))

    # the nodes hold each quantity under its table name, in the table's unit
    model_values = table_values(model_node, model_parameters.TABLE)
    assert model_values["tip_radius_um"] == TIP_RADIUS_UM
    setup = sensor_node._setup
    assert setup.values["tip_radius_um"] == TIP_RADIUS_UM
    assert setup.values["lowpass_cutoff_Hz"] == CUTOFF_HZ
    sup_params = supervisor._supervisor_parameters()
    assert sup_params.pierce_mode == "velocity"
    assert sup_params.pierce_velocity_m_s == VELOCITY_MM_S * 1e-3      # the CLI's one conversion
    # one cell in the graph; the model built from it in SI (um -> m, the builder's conversion)
    assert cell_disagreement(model_values, setup.values) is None
    assert setup.model.geometry.tip_radius_m == TIP_RADIUS_UM * 1e-6
    assert setup.chain.params.lowpass_cutoff_Hz == CUTOFF_HZ

    # the run with the nodes' own objects and values, in simulated time
    log_path = tmp_path / "run"
    sim = simulate_injection(cell=setup.cell, sensor=setup.chain.params, supervisor=sup_params,
                             model_record=model_values, seed=3, log_path=log_path)
    assert sim.final_phase.label == "done", sim.status.reason

    # the log's records: the tables' names and units, the values the user gave
    log = read_log(log_path)
    assert log.metadata_value("supervisor", "pierce_velocity_m_s") == VELOCITY_MM_S * 1e-3
    assert log.metadata_value("model", "tip_radius_um") == TIP_RADIUS_UM
    assert log.metadata_value("sensor", "tip_radius_um") == pytest.approx(TIP_RADIUS_UM,
                                                                          rel=1e-12)
    assert log.metadata_value("sensor", "lowpass_cutoff_Hz") == CUTOFF_HZ

    # the analysis reads them back by the same names (um -> m its one conversion)
    cell = specs.cell_spec(log.metadata, "run")
    assert cell.tip_radius_m == pytest.approx(TIP_RADIUS_UM * 1e-6, rel=1e-15)
    assert specs.chain_spec(log.metadata, 1000.0).lowpass_cutoff_Hz == CUTOFF_HZ
    # and the velocity it measures from the logged needle states is the one commanded: the
    # stage's frame pierces towards -z at pierce_velocity_m_s
    run = load_mcap(log_path)
    pierce = run.velocity_m_s[run.time_s > run.phase_time("pierce") + 0.05]
    pierce = pierce[pierce < 0]
    assert pierce.size > 10
    assert np.median(pierce) == pytest.approx(-VELOCITY_MM_S * 1e-3, rel=1e-6)
