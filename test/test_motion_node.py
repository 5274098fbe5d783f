"""
The stage node over ROS: moves through the MoveStage action, rejections, stop, cancel, parameters.
"""

import math
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from action_msgs.msg import GoalStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from cell_injection_msgs.action import MoveStage  # noqa: E402
from cell_injection_msgs.msg import NeedleState  # noqa: E402
from cell_injection.errors import ParameterError  # noqa: E402
from cell_injection.motion import parameters as params  # noqa: E402
from cell_injection.nodes.stage_node import StageNode  # noqa: E402
from rosutil import send_goal, start_heartbeat, wait_future, wait_until  # noqa: E402

Z0 = 0.002            # default initial_position_m z
RES = 0.25e-6         # default encoder resolution


def goal(z, profile=MoveStage.Goal.PROFILE_TRAPEZOID, v=5e-3, a=5e-2, stop=True):
    g = MoveStage.Goal(profile=profile, velocity_m_s=v, acceleration_m_s2=a, stop_at_target=stop)
    g.target_m.x, g.target_m.y, g.target_m.z = 0.0, 0.0, z
    return g


@pytest.fixture
def stage(ros_context, spin):
    node = spin(StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=200.0), Parameter("feedback_rate_Hz", value=100.0)]))
    client_node = spin(Node("stage_test_client", context=ros_context))
    start_heartbeat(client_node)
    client = ActionClient(client_node, MoveStage, "move_stage")
    assert client.wait_for_server(timeout_sec=10.0)
    states, rejections = [], []
    client_node.create_subscription(NeedleState, "needle_state", states.append, 100)
    client_node.create_subscription(
        String, "/stage_node/move_rejected", lambda m: rejections.append(m.data), 10
    )
    stop = client_node.create_client(Trigger, "/stage_node/stop")
    assert stop.wait_for_service(timeout_sec=10.0)
    return dict(node=node, client=client, states=states, rejections=rejections, stop=stop)


def send(client, g, feedback=None):
    return send_goal(client, g, feedback)


def test_move_executes_through_the_action(stage):
    feedback = []
    L, v, a = 2e-4, 5e-3, 5e-2
    handle = send(
        stage["client"], goal(Z0 - L, v=v, a=a), feedback=lambda f: feedback.append(f.feedback)
    )
    assert handle.accepted
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success, res.result.message
    assert abs(res.result.final_position_m.z - (Z0 - L)) <= RES / 2 + 1e-12
    assert res.result.duration_s >= L / v + v / a - 0.02      # a trapezoid cannot be faster
    assert feedback and all(f.speed_m_s <= v * (1 + 1e-9) for f in feedback)
    assert max(f.remaining_m for f in feedback) <= L + 1e-12
    moving = [m for m in stage["states"] if m.move_id == 1 and m.motion != NeedleState.MOTION_IDLE]
    assert moving, "no needle_state published during the move"
    zs = [m.position_m.z for m in stage["states"] if m.move_id == 1]
    assert all(b <= a_ + 1e-12 for a_, b in zip(zs, zs[1:])), "z must decrease monotonically"
    assert all(
        abs(m.position_m.z / RES - round(m.position_m.z / RES)) < 1e-6 for m in stage["states"]
    )


def test_rejected_move_answers_with_a_reason_and_the_node_keeps_serving(stage):
    handle = send(stage["client"], goal(Z0 - 1e-4, v=1.0))          # 1 m/s > 5 mm/s limit
    assert not handle.accepted
    assert wait_until(lambda: stage["rejections"], 5.0)
    assert "velocity_m_s" in stage["rejections"][0] and "m/s" in stage["rejections"][0]
    out_of_range = send(stage["client"], goal(0.5))
    assert not out_of_range.accepted
    assert (
        wait_until(lambda: len(stage["rejections"]) >= 2, 5.0)
        and "target_m[z]" in stage["rejections"][1]
    )
    ok = send(stage["client"], goal(Z0 - 1e-4))
    assert ok.accepted
    res = wait_future(ok.get_result_async(), 10.0)
    assert res.result.success


def trajectory_goal(z, samples):
    g = goal(z, profile=MoveStage.Goal.PROFILE_TRAJECTORY, v=0.0, a=0.0)
    t, s, v = samples
    g.trajectory_time_s, g.trajectory_path_m = [float(x) for x in t], [float(x) for x in s]
    g.trajectory_velocity_m_s = [float(x) for x in v]
    return g


def test_sampled_trajectory_executes_through_the_action_and_over_limit_is_refused(stage):
    """
    A planned S-curve as a sampled trajectory: refused with the jerk limit named while the
    stage's limit is below the plan's jerk (the stage does not move), then executed once the
    limit allows it: every published needle state on the plan within the encoder step.
    """
    from cell_injection.motion.planning import SCurve

    plan, L = SCurve(3e-3, 40e-3, 0.75), 600e-6
    samples = plan.sampled(L, 1e-3)
    node = stage["node"]
    assert node.set_parameters([Parameter("max_jerk_m_s3", value=0.5)])[0].successful
    refused = send(stage["client"], trajectory_goal(Z0 - L, samples))
    assert not refused.accepted
    assert wait_until(lambda: stage["rejections"], 5.0)
    assert "trajectory_jerk_m_s3" in stage["rejections"][0]
    assert "max_jerk_m_s3 = 0.5 m/s^3" in stage["rejections"][0]
    assert node.set_parameters([Parameter("max_jerk_m_s3", value=2.0)])[0].successful
    handle = send(stage["client"], trajectory_goal(Z0 - L, samples))
    assert handle.accepted
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success, res.result.message
    assert abs(res.result.final_position_m.z - (Z0 - L)) <= RES / 2 + 1e-12
    moving = [m for m in list(stage["states"]) if m.move_id == 1 and m.motion != 0]
    assert len(moving) > 20, "too few needle states during the trajectory"
    # the needle states against the plan: the path position where the plan has their speed
    # (on the ramp the speed rises monotonically, so it names the time)
    t, s, v = (np.asarray(x) for x in samples)
    ramp = [m for m in moving if -m.velocity_m_s.z < 0.99 * plan.cruise_velocity_m_s
            and m.acceleration_m_s2.z < 0]
    assert ramp, "no needle state on the ramp"
    k_up = int(np.argmax(v >= plan.cruise_velocity_m_s * (1 - 1e-12)))
    for m in ramp:
        path = Z0 - m.position_m.z
        expected = np.interp(-m.velocity_m_s.z, v[:k_up + 1], s[:k_up + 1])
        assert abs(path - expected) <= RES + 1e-9
    cruise = [m for m in moving if m.motion == NeedleState.MOTION_CONSTANT_VELOCITY]
    assert cruise and all(abs(-m.velocity_m_s.z - plan.cruise_velocity_m_s) < 1e-9
                          for m in cruise)
    assert {m.motion for m in moving} >= {NeedleState.MOTION_CONSTANT_ACCELERATION,
                                          NeedleState.MOTION_STOPPING}


def test_emergency_stop_aborts_the_running_move_and_brakes(stage):
    handle = send(
        stage["client"],
        goal(Z0 - 2.9e-3, profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY, v=1e-3, a=5e-2),
    )
    assert handle.accepted
    assert wait_until(
        lambda: any(m.motion == NeedleState.MOTION_CONSTANT_VELOCITY for m in stage["states"]), 5.0
    )
    answer = wait_future(stage["stop"].call_async(Trigger.Request()), 5.0)
    assert answer.success and "braking" in answer.message
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED and not res.result.success
    assert "stop" in res.result.message
    travelled = Z0 - res.result.final_position_m.z
    assert 0 < travelled < 2.9e-3 - 1e-3                # 1 mm/s for well under 1.9 s
    again = wait_future(stage["stop"].call_async(Trigger.Request()), 5.0)
    assert again.success and "rest" in again.message


def test_cancel_brakes_to_rest(stage):
    handle = send(
        stage["client"],
        goal(Z0 - 2.9e-3, profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY, v=1e-3, a=5e-2),
    )
    assert wait_until(lambda: any(m.move_id == 1 and m.motion != 0 for m in stage["states"]), 5.0)
    wait_future(handle.cancel_goal_async(), 5.0)
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_CANCELED and "cancel" in res.result.message
    n = len(stage["states"])
    assert wait_until(lambda: len(stage["states"]) > n + 3, 5.0)
    assert stage["states"][-1].motion == NeedleState.MOTION_IDLE
    assert stage["states"][-1].velocity_m_s.z == 0.0


def test_bad_parameter_is_refused_with_a_reason(stage):
    node = stage["node"]
    bad = node.set_parameters([Parameter("max_velocity_m_s", value=-1.0)])[0]
    assert not bad.successful
    bad2 = node.set_parameters([Parameter("travel_upper_m", value=[0.015, 0.015, 0.001])])[0]
    # the tip (z = 2 mm) would be outside
    assert not bad2.successful and "position_m" in bad2.reason
    ok = node.set_parameters([Parameter("max_velocity_m_s", value=1e-3)])[0]
    assert ok.successful
    handle = send(stage["client"], goal(Z0 - 1e-4, v=2e-3))          # above the new limit
    assert not handle.accepted
    assert wait_until(lambda: stage["rejections"], 5.0)
    assert (
        "velocity_m_s" in stage["rejections"][-1]
        and "stage limit 0.001 m/s" in stage["rejections"][-1]
    )


def _clean_shutdown_output(text):
    bad = [
        w
        for w in ("Traceback", "exception", "Exception", "Destroyable", "never awaited")
        if w in text
    ]
    return not bad, bad


@pytest.mark.parametrize("mode", ["thread", "timer"])
def test_stage_node_runs_as_a_process_and_stops_on_sigint(node_process, ros_context, spin, mode):
    got, event = [], threading.Event()
    sub = spin(Node("stage_proc_listener", context=ros_context))
    sub.create_subscription(
        NeedleState, "needle_state", lambda m: (got.append(m), event.set()), 10
    )
    proc = node_process(
        "stage_node", ros_args=["-p", "publish_rate_Hz:=100.0", "-p", f"publish_mode:={mode}"]
    )
    assert event.wait(20.0), "no needle_state from the stage_node process"
    assert got[0].header.frame_id == "stage" and abs(got[0].position_m.z - Z0) < 1e-9
    assert proc.stop() == 0
    out = proc.output()
    clean, bad = _clean_shutdown_output(out)
    assert clean, f"{bad} in the output on SIGINT:\n{out}"


def test_sigint_during_a_move_shuts_down_cleanly(node_process, ros_context, spin):
    client_node = spin(Node("stage_proc_client", context=ros_context))
    start_heartbeat(client_node)
    moving = threading.Event()
    client_node.create_subscription(
        NeedleState,
        "needle_state",
        lambda m: m.motion != NeedleState.MOTION_IDLE and moving.set(),
        10,
    )
    client = ActionClient(client_node, MoveStage, "move_stage")
    proc = node_process("stage_node", ros_args=["-p", "publish_rate_Hz:=500.0"])
    assert client.wait_for_server(timeout_sec=20.0)
    handle = send(
        client, goal(Z0 - 2.9e-3, profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY, v=1e-3)
    )
    assert handle.accepted
    assert moving.wait(10.0), "the stage never reported motion"
    assert proc.stop() == 0
    out = proc.output()
    clean, bad = _clean_shutdown_output(out)
    assert clean, f"{bad} in the output on SIGINT during a move:\n{out}"


# --- the publisher thread ---------------------------------------------------------------------
def test_publisher_thread_publishes_once_per_deadline_and_stops(node_process, ros_context, spin):
    # the thread in its own process (as in a lab and in the demo): it runs, it never bursts (a loop
    # without its sleep would send thousands per second), and nothing comes after the process
    # stops.  Its achieved rate is measured by benchmarks/ros_sensor_rate.py, not here: on a shared
    # machine the GIL and the scheduler stall it by unpredictable amounts.
    rate, window_s = 200.0, 1.0
    counts = {"n": 0}
    listener = spin(Node("stage_rate_listener", context=ros_context))
    listener.create_subscription(NeedleState, "needle_state",
                                 lambda _m: counts.__setitem__("n", counts["n"] + 1), 1000)
    proc = node_process("stage_node", ros_args=["-p", f"publish_rate_Hz:={rate}",
                                                "-p", "publish_mode:=thread"])
    assert wait_until(lambda: counts["n"] > 0, 20.0), "no needle_state from the publisher thread"
    n0, t0 = counts["n"], time.monotonic()
    time.sleep(window_s)
    n1, t1 = counts["n"], time.monotonic()
    expected = rate * (t1 - t0)
    assert 0.1 * expected <= n1 - n0 <= 1.5 * expected + 2, (n1 - n0, expected)
    assert proc.stop() == 0
    n_after = counts["n"]
    time.sleep(0.3)
    assert counts["n"] == n_after, "needle_state still published after the process stopped"


def test_timer_mode_publishes_without_a_thread(ros_context, spin):
    got = []
    listener = spin(Node("stage_timer_listener", context=ros_context))
    listener.create_subscription(NeedleState, "needle_state", got.append, 100)
    node = spin(StageNode("stage_node", context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=200.0), Parameter("publish_mode", value="timer")]))
    assert node.publish_stats == {}
    assert wait_until(lambda: len(got) >= 5, 10.0), "no needle_state in timer mode"
    assert abs(got[-1].position_m.z - Z0) < 1e-9


def test_publisher_rate_change_reaches_the_publisher(stage):
    node = stage["node"]
    assert node.set_parameters([Parameter("publish_rate_Hz", value=50.0)])[0].successful
    if node._publisher is not None:                                      # thread mode
        assert node._publisher.period_s == pytest.approx(1 / 50.0)
    else:                                                                # timer mode
        assert node._timer.timer_period_ns == pytest.approx(1e9 / 50.0)
    n = len(stage["states"])
    assert wait_until(
        lambda: len(stage["states"]) > n + 3, 5.0
    ), "publishing stopped after the rate change"


def test_publish_mode_is_validated_and_start_up_only(stage):
    with pytest.raises(ParameterError) as err:
        params.validate({"publish_mode": "fast"})
    assert err.value.name == "publish_mode" and "thread" in str(err.value)
    res = stage["node"].set_parameters([Parameter("publish_mode", value="timer")])[0]
    assert not res.successful
    with pytest.raises(ParameterError):
        StageNode("stage_bad_mode", context=stage["node"].context,
                  parameter_overrides=[Parameter("publish_mode", value="fast")])


def test_frames_on_tf_static_and_tf(ros_context, spin):
    """
    world -> stage is latched on /tf_static (a subscriber that joins late still gets it);
    stage -> needle follows the needle state on /tf, one transform per fourth state at 200 Hz.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage

    node = spin(StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=200.0),
        Parameter("initial_position_m", value=[1e-3, -2e-3, 3e-3])]))
    late = spin(Node("tf_listener", context=ros_context))
    static, dynamic, states = [], {}, {}
    late.create_subscription(TFMessage, "/tf_static", static.append,
                             QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def stamp(header):
        return header.stamp.sec, header.stamp.nanosec

    def on_tf(msg):
        for t in msg.transforms:
            dynamic[stamp(t.header)] = t

    def on_state(msg):
        states[stamp(msg.header)] = msg

    late.create_subscription(TFMessage, "/tf", on_tf, 100)
    late.create_subscription(NeedleState, "needle_state", on_state, 500)
    assert wait_until(lambda: static and len(dynamic) >= 20, 10.0), (len(static), len(dynamic))
    (tf,) = static[0].transforms
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "stage")
    assert (tf.transform.rotation.w, tf.transform.translation.z) == (1.0, 0.0)
    node.close()                                      # freeze the streams, then compare
    time.sleep(0.2)
    matched = [(dynamic[k], states[k]) for k in dynamic if k in states]
    assert len(matched) >= 0.9 * len(dynamic)
    for t, s in matched:
        assert (t.header.frame_id, t.child_frame_id) == ("stage", "needle")
        p = t.transform.translation
        assert (p.x, p.y, p.z) == (s.position_m.x, s.position_m.y, s.position_m.z)
    first, last = min(states), max(states)
    in_span = [k for k in dynamic if first <= k <= last]
    n_states = len([k for k in states if first <= k <= last])
    assert abs(len(in_span) - n_states / 4) <= 2, (len(in_span), n_states)


def test_a_move_without_heartbeats_is_braked_by_the_deadman(ros_context, spin):
    """
    No client renews the lease: the stage brakes to rest lease_s after the goal and aborts
    it naming the deadman; the needle travelled at most v lease + v^2 / (2 a_max).
    """
    node = spin(StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_rate_Hz", value=500.0), Parameter("lease_s", value=0.05)]))
    client_node = spin(Node("silent_client", context=ros_context))
    client = ActionClient(client_node, MoveStage, "move_stage")
    assert client.wait_for_server(timeout_sec=10.0)
    v = 1e-3
    handle = send(client, goal(Z0 - 1.5e-3, profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY, v=v,
                               a=5e-2))
    assert handle.accepted
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED and "deadman" in res.result.message
    assert node.lease_lapses == 1
    travelled = Z0 - res.result.final_position_m.z
    assert 0 < travelled <= v * 0.05 + v * v / (2 * 5e-2) + RES, travelled


def test_a_late_tick_publishes_every_sample_it_missed_each_at_its_own_time(ros_context):
    """
    The stage samples its simulated encoders on a fixed grid of the node clock: a tick that
    comes late (the process was descheduled) publishes every grid sample it passed, each
    stamped with its grid time and holding the state at that time (positions advance by the
    trapezoid of the velocities), never one sample stamped late or a repeat.
    """
    from rclpy.serialization import deserialize_message

    node = StageNode(context=ros_context, parameter_overrides=[
        Parameter("publish_mode", value="timer"), Parameter("publish_rate_Hz", value=1000.0)])
    try:
        published = []
        node._state_pub.publish = lambda data: published.append(deserialize_message(
            data, NeedleState))
        with node._lock:
            node._lease_until_s = math.inf          # no deadman here: the test is the client
            node._sim.start_move((0.0, 0.0, Z0 - 1e-3), velocity_m_s=2e-3,
                                 acceleration_m_s2=0.05)
        node._publish_state()
        first = len(published)
        time.sleep(0.04)                             # a tick 40 ms late
        node._publish_state()
        late = published[first:]
        assert len(late) >= 35, len(late)
        t_ns = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in published])
        # 1 ms apart, up to the resolution of the node clock held in float seconds (0.24 us)
        tick_ns = 2e9 * np.spacing(t_ns[-1] * 1e-9)
        assert np.all(np.abs(np.diff(t_ns) - 1_000_000) <= tick_ns), np.diff(t_ns)
        z = np.array([m.position_m.z for m in published])
        vz = np.array([m.velocity_m_s.z for m in published])
        # moving down (never up; two samples may share an encoder count at the start), at the
        # end faster than 1 mm/s
        assert vz[-1] < -1e-3 and np.all(np.diff(z) <= 0) and z[-1] < z[0]
        # each sample is the state at its own stamp: z advances by the mean of the velocities
        # (exact for piecewise-constant acceleration, up to the 1 ms sample at a phase change)
        # the positions are the encoder's, rounded to its resolution
        step = np.diff(z) - 0.5 * (vz[1:] + vz[:-1]) * np.diff(t_ns) * 1e-9
        resolution = node._values["encoder_resolution_m"]
        assert np.sum(np.abs(step) > resolution + 1e-12) <= 1, (step, resolution)
    finally:
        node.close()
        node.destroy_node()
