"""
The supervisor node on a real ROS graph: aborts with a safe retract, its log, a SIGKILL mid-run.

The stage is the real stage node; the force comes from a scripted publisher so that each fault
(the signal stops, a force above the limit) happens exactly when the test wants it.
"""

import math
import signal
import time

import numpy as np

import pytest

from cell_injection.sensing import SensorParameters

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from cell_injection_msgs.msg import NeedleState, PunctureEstimate, SupervisorStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from cell_injection.nodes.stage_node import StageNode  # noqa: E402
from cell_injection.nodes.supervisor_node import SupervisorNode  # noqa: E402
from cell_injection.recording.reader import read_log  # noqa: E402
from cell_injection.supervision.state_machine import Phase  # noqa: E402

from rosutil import LOAD_ABORT_REASONS, wait_future, wait_until  # noqa: E402

START_Z = 0.4e-3          # the needle starts 0.4 mm above the expected cell top (z = 0)
RETRACT_Z = 1e-3          # default retract_height_m above the cell top


class ScriptedForce(Node):
    """Publishes injection_force at 500 Hz with whatever force the test sets (None: silence)."""

    def __init__(self, **kwargs):
        super().__init__("scripted_force", **kwargs)
        self.force_N = 0.0
        self.lag_s = 0.0          # stamps this much in the past: samples judged late
        self._pub = self.create_publisher(WrenchStamped, "injection_force", 50)
        self.create_timer(0.002, self._tick)

    def _tick(self):
        f = self.force_N
        if f is None:
            return
        msg = WrenchStamped()
        msg.wrench.force.z = float(f)
        msg.header.stamp = (self.get_clock().now() - Duration(seconds=self.lag_s)).to_msg()
        self._pub.publish(msg)


class Watcher(Node):
    """Collects the supervisor's status messages and estimates, and the needle states."""

    def __init__(self, **kwargs):
        super().__init__("watcher", **kwargs)
        self.status, self.z, self.estimates = [], [], []
        self.create_subscription(SupervisorStatus, "supervisor_status", self.status.append, 100)
        self.create_subscription(PunctureEstimate, "puncture_estimate", self.estimates.append, 100)
        self.create_subscription(
            NeedleState, "needle_state", lambda m: self.z.append(m.position_m.z), 100
        )
        self.start = self.create_client(Trigger, "supervisor_node/start")


def stage_node(ctx, **overrides):
    params = [Parameter("initial_position_m", value=[0.0, 0.0, START_Z]),
              Parameter("publish_rate_Hz", value=500.0)]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return StageNode(context=ctx, parameter_overrides=params)


def supervisor_node(ctx, log_dir, model_factory=None, **overrides):
    params = {"log_dir": str(log_dir), "log_name": "run", "peer_nodes": "stage_node",
              "log_tail_s": 0.05, **overrides}
    return SupervisorNode(
        model_factory=model_factory, context=ctx,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )


def start_run(watcher):
    """Call ~/start until the supervisor has seen the needle, the force and the stage."""
    assert watcher.start.wait_for_service(timeout_sec=5.0)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        res = wait_future(watcher.start.call_async(Trigger.Request()), 5.0)
        if res.success:
            return res.message
        time.sleep(0.05)
    pytest.fail(f"the supervisor never started: {res.message}")


@pytest.fixture
def graph(ros_context, spin, tmp_path):
    def make(stage=None, **sup):
        st = spin(stage_node(ros_context, **(stage or {})))
        force = spin(ScriptedForce(context=ros_context))
        sv = spin(supervisor_node(ros_context, tmp_path, **sup))
        watcher = spin(Watcher(context=ros_context))
        return st, force, sv, watcher
    return make


def finish(sv, watcher, reason_words, timeout_s=10.0):
    """Wait for the abort and the end of the safe retract; check the published and logged story."""
    assert wait_until(lambda: sv.sm.phase is Phase.ABORTED, timeout_s), sv.sm.phase
    for w in reason_words:
        assert w in sv.sm.reason
    assert wait_until(lambda: sv.sm.safe_retract_complete, timeout_s)
    # the needle went back up to the retract height and stays there
    assert wait_until(lambda: watcher.z and abs(watcher.z[-1] - RETRACT_Z) < 1e-6, 5.0), watcher.z[
        -1:
    ]
    assert wait_until(
        lambda: any(s.phase == SupervisorStatus.PHASE_ABORTED for s in watcher.status), 2.0
    )
    aborted = [s for s in watcher.status if s.phase == SupervisorStatus.PHASE_ABORTED][0]
    assert aborted.phase_name == "aborted" and aborted.reason == sv.sm.reason
    assert wait_until(lambda: sv._writer is None, 5.0), "the log was not closed"
    log = read_log(sv.log_path)
    assert not log.recovered
    assert log.status.phase_name[-1] == "aborted"
    assert len(log.needle) > 10 and len(log.force) > 0
    assert "supervisor" in log.metadata and "stage" in log.metadata
    return log


def test_abort_when_the_force_signal_stops(graph):
    st, force, sv, watcher = graph()
    start_run(watcher)
    assert sv.sm.phase is Phase.APPROACH
    started = sv._now_s()
    # a force sample in the run's log before the signal stops (the log's force track is read)
    assert wait_until(lambda: sv._last_force_t > started, 5.0)
    force.force_N = None
    log = finish(sv, watcher, ["force signal lost"])
    # the needle was stopped on its way down, never reached the cell
    assert min(watcher.z) > 0.0
    assert log.metadata_value("supervisor", "force_timeout_s") is not None


def test_a_peer_that_comes_up_during_the_run_still_gets_its_parameters_into_the_log(
        graph, ros_context, spin):
    # a peer node still starting when the run starts (the model node, building its master
    # curve): its parameters are asked for once its services are up, while the log is open
    st, force, sv, watcher = graph(peer_nodes="stage_node,late_node")
    start_run(watcher)
    time.sleep(0.3)
    assert "late" not in sv._peers.run_values
    late = Node("late_node", context=ros_context)
    late.declare_parameter("tip_radius_um", 37.5)      # before its services are spun
    spin(late)
    assert wait_until(lambda: "late" in sv._peers.run_values, 5.0), "late peer never asked"
    force.force_N = None                     # end the run (force signal lost)
    log = finish(sv, watcher, ["force signal lost"])
    assert float(log.metadata_value("late", "tip_radius_um")) == 37.5


def test_a_supervisor_judging_old_samples_aborts(graph):
    # samples taken long before they are judged (a supervisor behind its streams): abort
    st, force, sv, watcher = graph(force_timeout_s=2.0)
    start_run(watcher)
    assert sv.sm.phase is Phase.APPROACH
    force.lag_s = 2 * sv.sm.p.max_input_age_s
    finish(sv, watcher, ["inputs late", "force sample", "max_input_age_s"])
    assert min(watcher.z) > 0.0                 # stopped on its way down


def test_no_heartbeat_while_the_run_judges_the_past_so_the_stage_brakes(graph):
    st, force, sv, watcher = graph(force_timeout_s=2.0)
    start_run(watcher)
    assert sv.sm.phase is Phase.APPROACH
    sv._judging_the_past = lambda _now_s: True        # as when its inputs are late
    assert wait_until(lambda: sv.sm.phase is Phase.ABORTED, 5.0), sv.sm.phase
    del sv._judging_the_past                          # the retract is commanded again
    finish(sv, watcher, ["deadman"])                 # the stage braked on its own
    assert min(watcher.z) > 0.0


def test_abort_when_the_force_exceeds_the_safety_limit(graph):
    st, force, sv, watcher = graph(max_force_N=1e-3, force_timeout_s=2.0)   # only this fault
    start_run(watcher)
    force.force_N = 2e-3
    finish(sv, watcher, ["safety limit"])
    assert sv.sm.peak_force_N == pytest.approx(2e-3)


def test_abort_when_the_stage_rejects_a_move(graph):
    # the stage allows 5 mm/s; the fast approach asks for 8 mm/s
    st, force, sv, watcher = graph(approach_velocity_m_s=8e-3, force_timeout_s=2.0)
    start_run(watcher)
    finish(sv, watcher, ["rejected", "approach_fast", "velocity_m_s"])


def test_start_is_refused_while_a_run_is_in_progress_and_bad_parameters_are_refused(graph):
    st, force, sv, watcher = graph(pierce_velocity_m_s=1e-5, force_timeout_s=2.0)
    start_run(watcher)
    res = wait_future(watcher.start.call_async(Trigger.Request()), 5.0)
    assert not res.success and "in progress" in res.message
    results = sv.set_parameters([Parameter("contact_k_sigma", value=3.0)])
    assert not results[0].successful and "in progress" in results[0].reason
    force.force_N = None          # end the run
    assert wait_until(lambda: sv.sm.phase is Phase.ABORTED, 10.0)
    results = sv.set_parameters([Parameter("pierce_mode", value="jerk")])
    assert not results[0].successful and "pierce_mode" in results[0].reason
    assert sv.parameters_dict()["pierce_mode"] == "velocity"      # a refused value is not taken
    results = sv.set_parameters([Parameter("contact_k_sigma", value=4.0)])
    assert results[0].successful and sv.parameters_dict()["contact_k_sigma"] == 4.0
    # a second run logs to a new file, next to the first one
    first = sv.log_path
    assert wait_until(lambda: sv._writer is None, 10.0)
    force.force_N = 0.0
    start_run(watcher)
    assert sv.log_path != first and sv.log_path.endswith("run_2")
    assert read_log(first).status.phase_name[-1] == "aborted"


def _supervisor_process_mid_run(ros_context, spin, node_process, tmp_path, name):
    """
    A supervisor in its own process, in the middle of a long, slow pierce move (10 um/s from
    the standoff, still above the cell).
    """
    spin(stage_node(ros_context))
    spin(ScriptedForce(context=ros_context))
    watcher = spin(Watcher(context=ros_context))
    # a loaded machine may abort the run early for a named reason (the stage's deadman, a lost
    # input): then the log is already closed, and the run is started again (at most three)
    for attempt in range(3):
        run_dir = tmp_path / str(attempt)
        seen = len(watcher.status)
        proc = node_process("-m cell_injection.nodes.supervisor_node", ros_args=[
            "-p", "autostart:=true", "-p", f"log_dir:={run_dir}", "-p", f"log_name:={name}",
            "-p", "pierce_velocity_m_s:=1e-5",
            "-p", "peer_nodes:=stage_node",
            "-p", "force_timeout_s:=5.0", "-p", "needle_timeout_s:=5.0"])
        # wait until the run is well under way (the slow pierce lasts for tens of seconds) and
        # the writer has written a few thousand messages
        started = wait_until(lambda: any(s.phase == SupervisorStatus.PHASE_APPROACH
                                         for s in watcher.status[seen:]), 30.0)
        if not started:
            proc.stop()
            pytest.fail("the supervisor process never started its run:\n" + proc.output()[-3000:])
        time.sleep(2.5)
        aborted = [s.reason for s in watcher.status[seen:]
                   if s.phase == SupervisorStatus.PHASE_ABORTED]
        if not aborted:
            break
        assert any(r in aborted[0] for r in LOAD_ABORT_REASONS), aborted[0]
        assert proc.stop() == 0
    else:
        pytest.fail("three runs aborted early (each for a named reason)")
    assert proc.running()
    tmp_path = run_dir
    log_path = tmp_path / name                  # the bag folder
    mcap = log_path / f"{name}_0.mcap"
    assert mcap.exists() and mcap.stat().st_size > 2000
    return proc, watcher, log_path


def test_ctrl_c_mid_run_closes_the_log(ros_context, spin, node_process, tmp_path):
    proc, watcher, log_path = _supervisor_process_mid_run(
        ros_context, spin, node_process, tmp_path, "interrupted"
    )
    proc.proc.send_signal(signal.SIGINT)
    proc.proc.wait(timeout=10)
    log = read_log(log_path)
    assert not log.recovered, "Ctrl-C must leave a complete, closed log"
    assert len(log.needle) > 100 and "approach" in log.status.phase_name
    assert "supervisor" in log.metadata and "stage" in log.metadata


def test_sigkill_mid_run_leaves_a_readable_log(ros_context, spin, node_process, tmp_path):
    proc, watcher, log_path = _supervisor_process_mid_run(
        ros_context, spin, node_process, tmp_path, "killed"
    )
    n_seen = len(watcher.z)
    proc.proc.send_signal(signal.SIGKILL)
    proc.proc.wait(timeout=10)
    assert proc.proc.returncode == -signal.SIGKILL
    log = read_log(log_path)
    assert log.recovered, "a killed writer leaves no footer: the reader must say it recovered"
    assert len(log.needle) > 100 and len(log.force) > 50
    assert len(log.needle) <= n_seen + 5000
    assert "approach" in log.status.phase_name
    assert "supervisor" in log.metadata
    assert float(log.metadata_value("supervisor", "pierce_velocity_m_s")) == 1e-5
    # the stamps are in order and the needle was moving down in the slow pierce
    assert all(a <= b for a, b in zip(log.needle.stamp_ns[:-1], log.needle.stamp_ns[1:]))
    assert log.needle.z_m[-1] < START_Z
    # log recover completes the bag: rosbags' directory reader then reads every message
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from cell_injection.recording.recover import recover

    (res,) = recover(log_path)
    assert not res.was_complete and res.messages == log.message_count
    with AnyReader([Path(log_path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        n = sum(1 for _ in reader.messages())
    assert n == log.message_count
    assert counts["/needle_state"] == len(log.needle) and counts["/injection_force"] == len(
        log.force
    )


def _four_nodes(ros_context, spin, tmp_path, sensor_overrides=()):
    """Stage, sensor (stand-in cell), model and supervisor nodes in this process at 200 Hz."""
    from cell_injection.nodes.model_node import ModelNode
    from cell_injection.nodes.sensor_node import SensorNode
    from fake_cell_model import fake_model_factory
    from supervision_fakes import FAKE_CRITICAL_STRESS_PA, FakeModel

    # 200 Hz keeps four Python nodes in one process (on a busy 2-core machine) in real time
    rate = 200.0
    spin(stage_node(ros_context, publish_rate_Hz=rate))
    spin(
        SensorNode(
            model_factory=lambda values: FakeModel(),
            context=ros_context,
            parameter_overrides=[
                Parameter("critical_stress_Pa", value=FAKE_CRITICAL_STRESS_PA),
                Parameter("sample_rate_Hz", value=rate),
                Parameter("seed", value=7),
                *sensor_overrides,
            ],
        )
    )
    spin(ModelNode(model_factory=fake_model_factory, context=ros_context))
    sv = spin(
        supervisor_node(
            ros_context,
            tmp_path,
            peer_nodes="stage_node,sensor_node,model_node",
            force_timeout_s=1.0,
            needle_timeout_s=1.0,
            log_tail_s=0.2,
            max_pierce_depth_m=450e-6,
            tick_rate_Hz=50.0,
            model_factory=lambda values: FakeModel(),
        )
    )
    return sv


def test_full_injection_with_the_four_nodes(ros_context, spin, tmp_path):
    """
    Stage, sensor, model and supervisor nodes in one process: approach, pierce at 1 mm/s,
    puncture, retract, done; the log holds every topic and every node's parameters.  The live
    estimate (the supervisor's model: the sensor's) says "no contact yet" before contact, comes
    every 20 ms of samples during the pierce, predicts the puncture the cell then makes, and is
    in the log.
    """
    from supervision_fakes import FAKE_CRITICAL_STRESS_PA, FakeModel

    sv = _four_nodes(ros_context, spin, tmp_path)
    watcher = spin(Watcher(context=ros_context))
    start_run(watcher)
    assert wait_until(lambda: sv.sm.finished, 30.0), sv.sm.phase
    assert sv.sm.phase is Phase.DONE, sv.sm.reason
    assert [tr.to_phase for tr in sv.sm.transitions] == [
        Phase.APPROACH, Phase.CONTACT, Phase.PIERCE, Phase.PUNCTURED, Phase.RETRACT, Phase.DONE]
    contact = sv.sm.contact_position_m
    # the cell top is at z = 0; contact is seen where the (fake) model force first exceeds the
    # threshold plus a few noise deviations, plus the 20 Hz filter's delay and message latency
    # (20 ms at most here) travelled at the pierce velocity (one constant velocity from the
    # standoff: the paper's protocol)
    need = sv.sm.contact_threshold_N + 4 * sv.sm.noise_force_N
    v_slow = 1e-3
    lo, hi = 0.0, 400e-6
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if FakeModel().force_N(mid, v_slow) < need else (lo, mid)
    bound = hi + v_slow * (SensorParameters().lowpass_delay_s() + 0.02)
    assert -bound < contact < 0.0, (bound, sv.sm.transitions[1].reason)
    depth = contact - sv.sm.puncture_position_m
    # the stand-in cell breaks near 200 um at 1 mm/s
    assert 100e-6 < depth < 300e-6
    assert wait_until(lambda: sv._writer is None, 10.0), "the log was not closed"

    log = read_log(sv.log_path)
    assert not log.recovered
    assert log.truth.punctured.any() and log.truth.in_contact.any()
    names = list(log.status.phase_name)
    assert [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n][-6:] == [
        "approach", "contact", "pierce", "punctured", "retract", "done"]
    assert {"supervisor", "stage", "sensor", "model"} <= set(log.metadata)
    assert float(log.metadata_value("sensor", "critical_stress_Pa")) == FAKE_CRITICAL_STRESS_PA
    assert float(log.metadata_value("supervisor", "pierce_velocity_m_s")) == 1e-3

    # an independent reader sees the same messages
    rosbags = pytest.importorskip("rosbags")
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader(
        [Path(sv.log_path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)
    ) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        last = {}
        wanted = [c for c in reader.connections
                  if c.topic in ("/injection_force", "/simulation_truth")]
        for conn, _, raw in reader.messages(wanted):
            last[conn.topic] = reader.deserialize(raw, conn.msgtype)
    assert counts == {"/needle_state": len(log.needle), "/injection_force": len(log.force),
                      "/simulation_truth": len(log.truth), "/supervisor_status": len(log.status),
                      "/puncture_estimate": len(log.estimate)}
    assert last["/injection_force"].wrench.force.z == log.force.force_N[-1]
    assert last["/simulation_truth"].punctured
    assert rosbags is not None
    # each channel carries the QoS its publishers offered, as the graph reported them: what the
    # simulated-time runner writes for the same topics
    from mcap.reader import make_reader

    from cell_injection.recording.bag import bag_paths
    from cell_injection.recording.qos import TOPIC_QOS, offered_qos_text

    with open(bag_paths(sv.log_path)[0], "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    offered = {c.topic: c.metadata["offered_qos_profiles"] for c in channels}
    assert offered == {t: offered_qos_text(p) for t, p in TOPIC_QOS.items()}
    _check_live_estimate(sv, watcher, log)


def _check_live_estimate(sv, watcher, log):
    est = log.estimate
    assert est is not None and len(est) > 0
    # every estimate published was logged, and the reader gives back what was published
    assert wait_until(lambda: len(watcher.estimates) >= len(est), 5.0)
    got = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for m in watcher.estimates}
    assert set(got) >= set(est.stamp_ns.tolist())
    for i in (0, len(est) // 2, len(est) - 1):
        m = got[int(est.stamp_ns[i])]
        assert m.status == est.status[i] and m.samples == est.samples[i]
        assert (math.isnan(m.puncture_deformation_m) and math.isnan(est.puncture_deformation_m[i])
                or m.puncture_deformation_m == est.puncture_deformation_m[i])
    # before the needle touches the cell (the truth's first contact): no numbers, and the
    # last estimate before it says "no contact yet"
    t_touch = int(log.truth.stamp_ns[np.flatnonzero(log.truth.in_contact)[0]])
    before = np.flatnonzero(est.stamp_ns < t_touch)
    assert before.size > 0
    assert all(est.status[i] != "ok" for i in before)
    assert np.isnan(est.puncture_deformation_m[before]).all()
    assert np.isnan(est.c1_Pa[before]).all()
    assert est.status[before[-1]] == "no contact yet"
    # during the pierce (from the detected contact to the detected puncture): one estimate per
    # 20 ms of samples, never a gap of more than 20 ms plus the longest sample interval
    times = {tr.to_phase: tr.time_s for tr in sv.sm.transitions}
    t_c, t_p = (int(round(times[p] * 1e9)) for p in (Phase.CONTACT, Phase.PUNCTURED))
    during = est.stamp_ns[(est.stamp_ns >= t_c) & (est.stamp_ns <= t_p)]
    span_s = (t_p - t_c) * 1e-9
    assert span_s > 0.1
    f_stamps = log.force.stamp_ns[(log.force.stamp_ns >= t_c) & (log.force.stamp_ns <= t_p)]
    # a block closes at the first sample 20 ms or more after it opened: at most one sample
    # interval longer
    block_max_s = 0.020 + np.diff(f_stamps).max() * 1e-9
    assert during.size >= math.floor(span_s / block_max_s) - 1, (during.size, span_s, block_max_s)
    assert np.diff(during).max() <= 20_000_000 + np.diff(f_stamps).max()
    # the last estimate before the membrane broke predicts the puncture the cell then made
    k = int(np.flatnonzero(log.truth.punctured)[0])
    d_true = float(log.truth.deformation_m[k - 1])
    t_break = int(log.truth.stamp_ns[k])
    ok = [i for i in range(len(est)) if est.status[i] == "ok" and est.stamp_ns[i] < t_break]
    assert ok, set(est.status)
    assert float(est.puncture_deformation_m[ok[-1]]) == pytest.approx(d_true, rel=0.1)
    # its cost is in the diagnostics
    status = sv._estimates.health()
    assert float(status.values["update_cpu_ms_median"]) > 0.0, status
    assert int(status.values["estimates"]) >= len(est)


def test_a_sensor_cell_unlike_the_models_aborts_the_run(ros_context, spin, tmp_path):
    sv = _four_nodes(ros_context, spin, tmp_path,
                     sensor_overrides=[Parameter("tip_radius_um", value=60.0)])
    watcher = spin(Watcher(context=ros_context))
    start_run(watcher)
    assert wait_until(lambda: sv.sm.finished, 30.0), sv.sm.phase
    assert sv.sm.phase is Phase.ABORTED, sv.sm.reason
    assert "different cells" in sv.sm.reason and "tip_radius_um = 60.0" in sv.sm.reason
    # before any pierce: the check runs when the peers' parameters arrive, during the approach
    assert Phase.PIERCE not in [tr.to_phase for tr in sv.sm.transitions]
