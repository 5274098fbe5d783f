"""
The model node on a real ROS graph: predict_state in-process and across processes, bad
requests, and parameter changes that must be rejected (keeping the old model) or applied.

The in-process tests run the real adapter over the stand-in model of test/fake_cell_model.py
(counted solves, no master-curve build): they check the ROS side (message translation, the
service staying up, parameter validation and rebuild).  The cross-process test runs the real
model_node with the real zebrafish model over DDS.
"""

from __future__ import annotations

import math
import threading
import os

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from cell_injection_msgs.srv import PredictState  # noqa: E402
from cell_injection.nodes.model_node import ModelNode  # noqa: E402
from cell_injection.nodes.service_call import call_answered  # noqa: E402
from fake_cell_model import fake_model_factory  # noqa: E402
from rosutil import wait_future, wait_until  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def predict(cli, timeout_s, resend_after_s=1.0, **fields):
    """predict_state's answer to ``fields`` (sent again while unanswered); fails without one."""
    answer = call_answered(cli, PredictState.Request(**fields), timeout_s=timeout_s,
                           resend_after_s=resend_after_s)
    assert answer is not None, f"no answer to predict_state in {timeout_s} s"
    return answer


@pytest.fixture
def model_node(ros_context, spin):
    return spin(ModelNode(model_factory=fake_model_factory, context=ros_context))


@pytest.fixture
def call(ros_context, spin):
    caller = spin(Node("predict_caller", context=ros_context))
    cli = caller.create_client(PredictState, "predict_state")

    def do(timeout_s=5.0, **fields):
        assert cli.wait_for_service(timeout_sec=5.0), "predict_state not available"
        return predict(cli, timeout_s, **fields)

    return do


def test_force_only_request_comes_from_the_master_curve(model_node, call):
    r = call(deformation_m=100e-6, velocity_m_s=1e-3)
    assert r.success, r.message
    assert r.from_cache and r.error_bound > 0
    assert r.force_n > 0 and r.c1_pa > 0 and r.pressure_pa > 0
    assert len(r.rho_m) == 0 and len(r.stress_m_pa) == 0
    assert model_node.service.solves == 0


def test_full_shape_request_fills_every_array_and_is_cached(model_node, call):
    r = call(deformation_m=100e-6, velocity_m_s=1e-3, want_shape=True, want_stretches=True,
             want_tensions=True, want_stresses=True, samples=40)
    assert r.success, r.message
    assert not r.from_cache and r.error_bound == 0.0
    for name in ("psi_rad", "rho_m", "eta_m", "stretch_m", "stretch_c", "tension_m_n_per_m",
                 "tension_c_n_per_m", "stress_m_pa", "stress_c_pa"):
        assert len(getattr(r, name)) == 40, name
    assert all(math.isfinite(x) for x in r.stress_m_pa)
    assert max(max(r.stress_m_pa), max(r.stress_c_pa)) == pytest.approx(r.max_stress_pa)
    faster = call(deformation_m=100e-6, velocity_m_s=3e-3, want_shape=True, samples=40)
    assert faster.success and faster.from_cache and model_node.service.solves == 1
    assert faster.force_n / r.force_n == pytest.approx(faster.c1_pa / r.c1_pa)
    assert list(faster.rho_m) == list(r.rho_m)


def test_bad_requests_are_refused_and_the_node_keeps_serving(model_node, call):
    bad = [dict(deformation_m=math.nan), dict(deformation_m=-1e-6), dict(deformation_m=1.0),
           dict(mode=9, deformation_m=1e-5), dict(deformation_m=1e-5, velocity_m_s=-1.0),
           dict(mode=1, psi_b_rad=math.nan, want_shape=True)]
    names = [
        "deformation_m",
        "deformation_m",
        "deformation_m",
        "mode",
        "velocity_m_s",
        "psi_b_rad",
    ]
    for fields, name in zip(bad, names):
        r = call(**fields)
        assert r.success is False and name in r.message, (fields, r.message)
    good = call(deformation_m=50e-6)
    assert good.success and good.force_n > 0


def test_negative_radius_is_rejected_with_a_reason_and_the_old_model_kept(model_node, call):
    before = call(deformation_m=100e-6)
    res = model_node.set_parameters([Parameter("cell_radius_um", Parameter.Type.DOUBLE, -5.0)])
    assert not res[0].successful
    assert "cell_radius_um" in res[0].reason and "um" in res[0].reason
    assert model_node.get_parameter("cell_radius_um").value == 500.0
    after = call(deformation_m=100e-6)
    assert after.success and after.force_n == before.force_n


def test_inconsistent_geometry_is_rejected(model_node):
    res = model_node.set_parameters([Parameter("tip_radius_um", Parameter.Type.DOUBLE, 600.0)])
    assert not res[0].successful and "tip_radius_m" in res[0].reason and "radius" in res[0].reason
    res = model_node.set_parameters([Parameter("rate_law", Parameter.Type.STRING, "fast")])
    assert not res[0].successful and "rate_law" in res[0].reason


def test_parameters_outside_the_table_are_left_to_rclpy(model_node, call):
    res = model_node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
    assert res[0].successful
    assert call(deformation_m=50e-6).success


def test_remote_parameter_change_is_validated_and_applied(ros_context, spin, model_node, call):
    client = spin(Node("param_caller", context=ros_context)).create_client(
        SetParameters, "/model_node/set_parameters")
    assert client.wait_for_service(timeout_sec=5.0)

    def set_remote(*params):
        req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
        return wait_future(client.call_async(req)).results

    bad = set_remote(Parameter("membrane_thickness_um", Parameter.Type.DOUBLE, 0.0))
    assert not bad[0].successful and "membrane_thickness_um" in bad[0].reason
    ok = set_remote(Parameter("rate_law", Parameter.Type.STRING, "constant"),
                    Parameter("c1_Pa", Parameter.Type.DOUBLE, 1.0e5))
    assert all(r.successful for r in ok)
    # the new model is built aside and swapped in when ready: rate-independent C1
    assert wait_until(lambda: call(deformation_m=100e-6, velocity_m_s=2e-3).c1_pa == 1.0e5, 10.0)


def test_cross_process_real_node_and_sigint_stop(node_process, ros_context, spin):
    """The real model_node (zebrafish cell, default formulation) in its own process."""
    config = os.path.join(os.path.dirname(HERE), "config", "model.yaml")
    proc = node_process("-m cell_injection.nodes.model_node",
                        ros_args=["--params-file", config, "-p", "shape_cache_size:=8"])
    caller = spin(Node("remote_caller", context=ros_context))
    cli = caller.create_client(PredictState, "predict_state")
    assert cli.wait_for_service(timeout_sec=120.0), "node in the subprocess not discovered"
    # the first answers of a server that has just discovered us can be dropped (a DDS race,
    # nodes/service_call.py): queries are sent again while unanswered

    def ask(timeout_s=30.0, resend_after_s=2.0, **fields):
        return predict(cli, timeout_s, resend_after_s, **fields)

    slow = ask(deformation_m=100e-6, velocity_m_s=0.5e-3)
    fast = ask(deformation_m=100e-6, velocity_m_s=2e-3)
    assert slow.success and slow.from_cache and slow.force_n > 0, slow.message
    assert fast.force_n > slow.force_n             # rate dependence, Eq. (27): stiffer when faster
    bad = ask(deformation_m=-1.0)
    assert not bad.success and "deformation_m" in bad.message
    # a direct solve (seconds): not sent again (the race is over once answers have come)
    shape = ask(120.0, 120.0, deformation_m=100e-6, velocity_m_s=0.5e-3, want_shape=True,
                want_stresses=True)
    assert shape.success, shape.message
    assert len(shape.rho_m) == len(shape.stress_m_pa) > 10
    # the needle presses the top down by d: the shape's highest point on the axis sits at 2 r0 - d
    # or above it (the crest beside the needle may stand higher); nothing is below the substrate
    assert min(shape.eta_m) >= -1e-9 and max(shape.eta_m) >= 2 * 500e-6 - 100e-6 - 1e-9
    # the cached master curve and the direct solve are the same model within the curve's bound
    assert 0 < slow.error_bound < 0.01
    assert shape.force_n == pytest.approx(slow.force_n, rel=2 * slow.error_bound)
    assert shape.c1_pa == slow.c1_pa and shape.error_bound == 0.0
    assert proc.running()
    assert proc.stop() == 0                         # SIGINT: a clean shutdown, exit code 0


def test_old_model_keeps_serving_while_a_new_one_is_built(ros_context, spin, call):
    gate = threading.Event()

    def slow_factory(values):
        if values["rate_law"] == "constant":
            assert gate.wait(10.0), "test never released the build"
        return fake_model_factory(values)

    spin(ModelNode(model_factory=slow_factory, context=ros_context))
    client = spin(Node("param_caller", context=ros_context)).create_client(
        SetParameters, "/model_node/set_parameters")
    assert client.wait_for_service(timeout_sec=5.0)
    req = SetParameters.Request(parameters=[
        Parameter("rate_law", Parameter.Type.STRING, "constant").to_parameter_msg(),
        Parameter("c1_Pa", Parameter.Type.DOUBLE, 1.0e5).to_parameter_msg()])
    # the change is accepted at once (validated) and the model is built aside
    assert all(r.successful for r in wait_future(client.call_async(req)).results)
    for _ in range(3):
        during = call(deformation_m=100e-6, velocity_m_s=1e-3)    # the build is still blocked
        assert during.success and during.c1_pa != 1.0e5
    gate.set()
    assert wait_until(lambda: call(deformation_m=100e-6, velocity_m_s=1e-3).c1_pa == 1.0e5, 10.0)
