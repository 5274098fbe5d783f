"""
use_sim_time: the stage's motion, its deadman lease and the supervisor's timeouts run on /clock.

A clock in this test publishes rosgraph_msgs/Clock in steps of 1 ms of simulated time; it can be
paused. While it is paused no time passes for the nodes, however long the wall clock runs.
"""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from action_msgs.msg import GoalStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from cell_injection_msgs.action import MoveStage  # noqa: E402
from cell_injection_msgs.msg import NeedleState  # noqa: E402
from cell_injection.nodes.deadline_loop import DeadlineLoop  # noqa: E402
from cell_injection.nodes.stage_node import StageNode  # noqa: E402
from cell_injection.nodes.supervisor_node import SupervisorNode  # noqa: E402
from cell_injection.supervision.state_machine import Phase  # noqa: E402
from rosutil import send_goal, start_heartbeat, wait_future, wait_until  # noqa: E402

SIM = [Parameter("use_sim_time", value=True)]
T0 = 100.0


class SimClock(Node):
    """
    Publishes /clock at about 1 kHz of wall time: 1 ms later each step while running, the
    same time while paused.
    """

    def __init__(self, **kwargs):
        super().__init__("sim_clock", **kwargs)
        self.lock = threading.Lock()
        self.ns = int(T0 * 1e9)
        self.running = True
        self._pub = self.create_publisher(Clock, "/clock", 10)
        self._loop = DeadlineLoop(self._step, 1e-3, name="sim_clock")
        self._publish()
        self._loop.start()

    def _publish(self):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.ns, 1_000_000_000)
        self._pub.publish(msg)

    def _step(self):
        with self.lock:            # paused: the same time again (late subscribers get it)
            if self.running:
                self.ns += 1_000_000
        try:
            self._publish()
        except Exception:         # the node went away at the end of the test
            self._loop.stop()

    @property
    def now_s(self) -> float:
        with self.lock:
            return self.ns * 1e-9

    def run_until(self, t_s, timeout_s=30.0):
        with self.lock:
            self.running = True
        assert wait_until(lambda: self.now_s >= t_s, timeout_s), self.now_s
        with self.lock:
            self.running = False

    def close(self):
        self._loop.stop()


def test_stage_moves_and_leases_on_the_simulated_clock(ros_context, spin):
    clock = spin(SimClock(context=ros_context))
    clock.running = False
    stage = spin(StageNode(context=ros_context, parameter_overrides=SIM + [
        Parameter("publish_rate_Hz", value=500.0)]))
    client = spin(Node("sim_client", context=ros_context, parameter_overrides=SIM))
    states = []
    client.create_subscription(NeedleState, "needle_state", states.append, 1000)
    beat = start_heartbeat(client)
    action = ActionClient(client, MoveStage, "move_stage")
    assert action.wait_for_server(timeout_sec=10.0)
    assert wait_until(lambda: stage.get_clock().now().nanoseconds * 1e-9 >= T0 - 1e-9, 10.0)
    t_goal = clock.now_s - T0
    g = MoveStage.Goal(profile=MoveStage.Goal.PROFILE_CONSTANT_VELOCITY, velocity_m_s=1e-3,
                       acceleration_m_s2=5e-2, stop_at_target=True)
    g.target_m.z = 1.0e-3
    handle = send_goal(action, g)
    assert handle.accepted
    clock.run_until(T0 + 0.2)
    # paused: however long the wall clock runs, nothing moves, nothing lapses, nothing repeats
    final_ns = clock.ns
    # the last state lies within one period (2 ms of simulated time) of the paused clock, and
    # then nothing more comes
    assert wait_until(lambda: states and states[-1].header.stamp.sec * 1_000_000_000
                      + states[-1].header.stamp.nanosec >= final_ns - 2_000_000, 10.0)
    time.sleep(0.2)
    n, z = len(states), states[-1].position_m.z
    time.sleep(0.5)
    assert len(states) == n and states[-1].position_m.z == z
    assert stage.lease_lapses == 0
    # 0.2 s of simulated time at 1 mm/s after a 20 ms ramp (the encoder rounds to 0.25 um)
    t = states[-1].header.stamp.sec + 1e-9 * states[-1].header.stamp.nanosec - T0
    # (ramp 0.02 s at 50 mm/s^2: 10 um behind a cruise from the start; the goal went out at
    # t_goal, give or take the clock steps while it was on its way)
    expected = 2e-3 - (1e-3 * (t - t_goal - 0.01))
    assert abs(z - expected) < 5e-6, (z, expected, t)
    # heartbeats stop: the lease runs out 0.1 s of simulated time later, not of wall time
    beat.stop()
    time.sleep(0.3)
    assert stage.lease_lapses == 0
    clock.run_until(clock.now_s + 0.2)
    res = wait_future(handle.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED and "deadman" in res.result.message
    assert stage.lease_lapses == 1


def test_supervisor_timeouts_run_on_the_simulated_clock(ros_context, spin, tmp_path):
    clock = spin(SimClock(context=ros_context))
    spin(StageNode(context=ros_context, parameter_overrides=SIM + [
        Parameter("publish_rate_Hz", value=250.0),
        Parameter("initial_position_m", value=[0.0, 0.0, 0.4e-3])]))
    force = spin(Node("sim_force", context=ros_context, parameter_overrides=SIM))
    pub = force.create_publisher(WrenchStamped, "injection_force", 50)
    silent = threading.Event()

    def tick():
        if not silent.is_set():
            msg = WrenchStamped()
            msg.header.stamp = force.get_clock().now().to_msg()
            pub.publish(msg)
    force.create_timer(0.004, tick)            # a timer on the node clock: paused with /clock
    sv = spin(SupervisorNode(context=ros_context, parameter_overrides=SIM + [
        Parameter(k, value=v) for k, v in {
            "log_dir": str(tmp_path), "log_name": "run", "peer_nodes": "stage_node",
            "pierce_velocity_m_s": 1e-5,
            "force_timeout_s": 0.2, "needle_timeout_s": 0.2, "autostart": True}.items()]))
    assert wait_until(lambda: sv.sm.phase is Phase.APPROACH, 30.0), sv.sm.phase
    # the clock stops: wall time passes far beyond every timeout, the run goes on
    clock.run_until(clock.now_s + 0.05)
    time.sleep(1.0)
    assert sv.sm.phase is Phase.APPROACH, sv.sm.reason
    # the force goes silent and the clock runs: lost after 0.2 s of simulated time
    silent.set()
    t_silent = clock.now_s
    clock.running = True
    assert wait_until(lambda: sv.sm.phase is Phase.ABORTED, 20.0), sv.sm.phase
    assert sv.sm.reason.startswith("force signal lost"), sv.sm.reason
    aborted_at = sv.sm.transitions[-1].time_s
    # the last sample came a few force periods (4 ms; the publisher's own timer runs on the
    # simulated clock, late on a busy machine) before the silence
    assert 0.2 - 0.02 <= aborted_at - t_silent < 0.2 + 0.1, aborted_at - t_silent
