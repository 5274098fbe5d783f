"""Node health: the rate monitor's figures (pure), and /diagnostics from every node of a graph."""

import math
import threading
import time

import numpy as np
import pytest

from cell_injection import health


def feed(monitor, times):
    for t in times:
        monitor.tick(t)


def test_a_steady_stream_is_ok_and_its_rate_is_exact():
    m = health.RateMonitor(1000.0)
    feed(m, [k * 1e-3 for k in range(1001)])            # 1 s at exactly 1 kHz
    s = m.status("needle_state", 1.0)
    assert s.level == health.OK, s.message
    assert float(s.values["rate_Hz"]) == pytest.approx(1001.0)   # 1001 events over 1 s
    assert s.values["missed_deadlines"] == "0"
    assert float(s.values["max_interval_ms"]) == pytest.approx(1.0)


def test_gaps_count_the_deadlines_that_fell_into_them():
    m = health.RateMonitor(1000.0)
    # every tenth interval is 4 ms instead of 1 ms: three deadlines missed per gap
    times, t = [], 0.0
    for k in range(500):
        t += 4e-3 if k % 10 == 9 else 1e-3
        times.append(t)
    feed(m, times)
    r = m.report(times[-1])
    assert r["missed_deadlines"] == 3 * 50 and r["max_interval_s"] == pytest.approx(4e-3)
    assert m.total_missed == 150 and m.total == 500
    # a new report period starts afresh
    feed(m, [times[-1] + k * 1e-3 for k in range(1, 11)])
    r2 = m.report(times[-1] + 10e-3)
    assert r2["missed_deadlines"] == 0 and r2["events"] == 10
    assert r2["rate_Hz"] == pytest.approx(1000.0)


def test_slow_gappy_and_silent_streams_are_warnings():
    slow = health.RateMonitor(1000.0)
    feed(slow, [k * 2e-3 for k in range(500)])          # every other deadline missed
    s = slow.status("x", 1.0)
    assert s.level == health.WARN and "Hz of 1000 Hz" in s.message
    assert "missed deadlines" in s.message
    silent = health.RateMonitor(100.0)
    assert silent.status("x", 5.0).message == "no messages"
    feed(silent, [0.0, 0.01])
    silent.report(0.02)
    s = silent.status("x", 2.02)
    assert s.level == health.WARN and s.message == "no message for 2.01 s"


def test_a_status_level_only_rises():
    s = health.Status("part")
    s.worsen(health.ERROR, "broken").worsen(health.WARN, "slow")
    assert (s.level, s.message) == (health.ERROR, "broken")
    s.worsen(health.ERROR, "also this")
    assert s.message == "broken; also this"


# --- the ROS graph ------------------------------------------------------------------------

def test_the_age_histogram_brackets_the_quantiles_of_its_samples():
    rng = np.random.default_rng(7)
    ages = np.concatenate([rng.exponential(0.01, 5000), rng.uniform(0.05, 0.3, 50), [2.5]])
    h = health.AgeHistogram(bin_s=1e-3, max_s=1.0)
    for a in ages:
        h.add(float(a))
    assert h.count == ages.size and h.max_s == pytest.approx(ages.max())
    for q in (0.5, 0.9, 0.99):
        exact = float(np.quantile(ages, q, method="inverted_cdf"))
        # the upper edge of the bin holding the quantile: at most one bin above it, never below
        assert exact <= h.quantile(q) <= exact + 1e-3 + 1e-12, (q, exact, h.quantile(q))
    assert h.quantile(1.0) == math.inf                   # the 2.5 s sample is past max_s
    assert h.above(0.05) == int(np.sum(ages >= 0.05))
    assert math.isnan(health.AgeHistogram().quantile(0.5))
    with pytest.raises(ValueError):
        h.quantile(1.5)


def test_every_node_reports_its_health(ros_context, spin, tmp_path):
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from cell_injection_msgs.msg import NeedleState
    from cell_injection.nodes.model_node import ModelNode
    from cell_injection.nodes.sensor_node import SensorNode
    from cell_injection.nodes.stage_node import StageNode
    from cell_injection.nodes.supervisor_node import SupervisorNode
    from fake_cell_model import fake_model_factory
    from rosutil import wait_until
    from sensing_fakes import FakeCellModel

    # the listener first, on its own single-threaded executor (it must keep up with 200 Hz)
    listener = Node("diagnostics_listener", context=ros_context)
    lock, latest, reports, needle = threading.Lock(), {}, {}, {"n": 0}

    def on_diagnostics(msg):
        with lock:
            for s in msg.status:
                values = {kv.key: kv.value for kv in s.values}
                latest[s.name] = (s, values, needle["n"])
                reports[s.name] = reports.get(s.name, 0) + 1

    def on_needle(_msg):
        with lock:
            needle["n"] += 1

    listener.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    listener.create_subscription(NeedleState, "needle_state", on_needle, 1000)
    listening = SingleThreadedExecutor(context=ros_context)
    listening.add_node(listener)
    threading.Thread(target=listening.spin, daemon=True).start()

    rate = 200.0
    stage = spin(StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=rate),
        Parameter("initial_position_m", value=[0.0, 0.0, 1e-3])]))
    spin(SensorNode(context=ros_context, model_factory=lambda values: FakeCellModel(),
                    parameter_overrides=[Parameter("sample_rate_Hz", value=rate),
                                         Parameter("critical_stress_Pa", value=1e6)]))
    spin(ModelNode(model_factory=fake_model_factory, context=ros_context))
    spin(SupervisorNode(context=ros_context, parameter_overrides=[
        Parameter("log_dir", value=str(tmp_path)), Parameter("peer_nodes", value="")]))

    wanted = {"stage_node: needle_state", "stage_node: stage", "sensor_node: needle_state in",
              "sensor_node: model", "model_node: predict_state", "model_node: master curve",
              "supervisor_node: needle_state in", "supervisor_node: injection_force in",
              "supervisor_node: run", "supervisor_node: log writer", "stage_node: deadman",
              "supervisor_node: heartbeat"}
    # a second report of every status: its period holds a full second of the stream

    def twice():
        with lock:
            return all(reports.get(name, 0) >= 2 for name in wanted)

    assert wait_until(twice, 20.0), (sorted(wanted - set(reports)), reports)
    with lock:
        got = dict(latest)
    for name in wanted:
        s, values, _ = got[name]
        assert s.hardware_id == "/" + name.split(":")[0], s.hardware_id
        assert s.level[0] in (health.OK, health.WARN), (name, s.message)
    # what the stage says it published agrees with what a subscriber received: stop the
    # stream, take the stage's next report (its final total) and the drained count
    s, values, _ = got["stage_node: needle_state"]
    assert float(values["nominal_rate_Hz"]) == rate
    assert 0.0 < float(values["rate_Hz"]) <= 1.1 * rate
    stage.close()
    with lock:
        seen = reports["stage_node: needle_state"]
    assert wait_until(lambda: reports["stage_node: needle_state"] >= seen + 2, 10.0)
    time.sleep(0.2)
    with lock:
        total = int(latest["stage_node: needle_state"][1]["messages_total"])
        received = needle["n"]
    # all of them but those published before the listener's subscription matched
    assert 0 <= total - received <= 0.02 * total + 20, (total, received)
    # so do the sensor (one force per needle state) and the supervisor (every input counted)
    _, sensor, _ = got["sensor_node: needle_state in"]
    assert float(sensor["rate_Hz"]) <= 1.1 * rate and sensor["dropped_samples"] == "0"
    _, sup, _ = got["supervisor_node: injection_force in"]
    assert int(sup["messages_total"]) > 0
    status, log, _ = got["supervisor_node: log writer"]
    assert log["state"] == "closed" and status.message == "no run yet"
    # the heartbeat: beaten, heard by the one stage, and received there (no move ran: no ages)
    beat_status, beat, _ = got["supervisor_node: heartbeat"]
    assert int(beat["beats"]) > 0 and beat["stages_hearing"] == "1", beat
    assert beat_status.message.startswith(("real-time", "niceness")), beat_status.message
    _, deadman, _ = got["stage_node: deadman"]
    assert int(deadman["heartbeats"]) > 0 and deadman["lease_lapses"] == "0", deadman
    assert deadman["moving_samples"] == "0", deadman
    _, model, _ = got["model_node: master curve"]
    assert float(model["error_bound"]) >= 0.0 and float(model["max_deformation_m"]) > 0.0
    listening.shutdown(timeout_sec=2.0)
    listener.destroy_node()


def test_a_failed_log_write_is_an_error_on_diagnostics(ros_context, spin, tmp_path):
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from cell_injection import topics
    from cell_injection.nodes.supervisor_node import SupervisorNode

    sv = SupervisorNode(context=ros_context, parameter_overrides=[
        Parameter("log_dir", value=str(tmp_path)), Parameter("peer_nodes", value="")])
    try:
        sv._open_log()
        status = {s.name: s for s in sv._health(0.0)}["log writer"]
        assert status.level == health.OK and status.values["state"] == "open"
        assert int(status.values["bytes"]) > 0
        sv._writer.close()                       # e.g. a signal closed it under the node
        sv._log(topics.SUPERVISOR_STATUS, b"\x00\x01\x00\x00")
        status = {s.name: s for s in sv._health(0.0)}["log writer"]
        assert status.level == health.ERROR and "last write failed" in status.message
        assert "already closed" in status.message
    finally:
        sv.destroy_node()
