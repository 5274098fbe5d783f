"""
Interlocks with the nodes in separate processes: the stage's deadman and floor when the
supervisor is killed, "needle state lost" when the stage is killed, no start beside a second stage.

The force comes from this test's process: a spring under the needle (F = k * (top - z) below the
cell top, stamped with the needle state it answers, as the sensor node does), so the supervisor
finds contact and pierces as with a cell, and the run is the same on any machine. The stage
publishes at 250 Hz: these tests are about its interlocks, and this process answers every state.
"""

from __future__ import annotations

import signal
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from cell_injection_msgs.msg import NeedleState, SupervisorStatus  # noqa: E402
from cell_injection.nodes.service_call import call_answered  # noqa: E402
from rosutil import LOAD_ABORT_REASONS, wait_until  # noqa: E402

START_Z = 0.3e-3          # the needle starts 0.3 mm above the cell top (z = 0)
DISH_Z = -0.25e-3         # a dish close under the needle, so the floor is within reach
LEASE_S = 0.1
A_MAX = 0.05              # the stage's default max_acceleration_m_s2
SPRING_N_PER_M = 0.5


class Spring(Node):
    """injection_force from the needle state (a spring below z = 0); records every needle state."""

    def __init__(self, **kwargs):
        super().__init__("spring_cell", **kwargs)
        self.lock = threading.Lock()
        self.states = []          # (stamp [s], z [m], vz [m/s], motion)
        self.status = []
        self._pub = self.create_publisher(WrenchStamped, "injection_force", 50)
        self.create_subscription(NeedleState, "needle_state", self._on_needle, 1000)
        self.create_subscription(SupervisorStatus, "supervisor_status", self._on_status, 100)

    def _on_needle(self, m):
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        with self.lock:
            self.states.append((t, m.position_m.z, m.velocity_m_s.z, m.motion))
        out = WrenchStamped()
        out.header.stamp = m.header.stamp
        out.wrench.force.z = SPRING_N_PER_M * max(0.0, -m.position_m.z)
        self._pub.publish(out)

    def _on_status(self, m):
        with self.lock:
            self.status.append(m)

    def phases(self):
        with self.lock:
            return [s.phase_name for s in self.status]

    def last_z(self):
        with self.lock:
            return self.states[-1][1] if self.states else None


def stage_args(*extra):
    return ["-p", f"initial_position_m:=[0.0, 0.0, {START_Z}]", "-p", f"dish_z_m:={DISH_Z}",
            "-p", f"lease_s:={LEASE_S}", "-p", "publish_rate_Hz:=250.0", *extra]


def supervisor_args(tmp_path, *extra):
    return ["-p", "autostart:=true", "-p", f"log_dir:={tmp_path}", "-p", "peer_nodes:=stage_node",
            "-p", f"dish_z_m:={DISH_Z}", "-p", "max_pierce_depth_m:=0.2e-3",
            "-p", "search_depth_m:=0.2e-3", "-p", "standoff_m:=50e-6",
            "-p", "approach_velocity_m_s:=1e-3",
            # the run is about the stage's interlocks: generous input timeouts for a busy machine
            "-p", "force_timeout_s:=1.0", "-p", "needle_timeout_s:=1.0", *extra]


def _kill_supervisor_when(ros_context, spin, node_process, tmp_path, condition):
    """
    Run until ``condition(spring)``, SIGKILL the supervisor, record until the needle rests.

    On a loaded machine the run may abort before (a named reason: the deadman, a lost input):
    that run is stopped and another one started, at most three.
    """
    spring = spin(Spring(context=ros_context))
    reasons = []
    for attempt in range(3):
        with spring.lock:
            spring.states.clear()
            spring.status.clear()
        stage = node_process("stage_node", ros_args=stage_args())
        sup = node_process("-m cell_injection.nodes.supervisor_node",
                           ros_args=supervisor_args(tmp_path / str(attempt)))
        assert wait_until(lambda: condition(spring) or "aborted" in spring.phases(), 60.0), \
            f"the run never got there: {spring.phases()[-3:]}\n{sup.output()[-3000:]}"
        if "aborted" in spring.phases():
            reason = [m.reason for m in spring.status if m.phase_name == "aborted"][0]
            assert any(r in reason for r in LOAD_ABORT_REASONS), reason
            reasons.append(reason)
            assert sup.stop() == 0 and stage.stop() == 0
            continue
        t_kill = time.time()
        sup.proc.send_signal(signal.SIGKILL)
        sup.proc.wait(timeout=10)
        # the stage brakes on its own: wait for rest, then a little more
        assert wait_until(lambda: spring.states[-1][3] == NeedleState.MOTION_IDLE
                          and spring.states[-1][0] > t_kill, 5.0), spring.states[-1:]
        time.sleep(0.2)
        assert stage.running(), "the stage must keep running when its client dies"
        with spring.lock:
            return t_kill, list(spring.states)
    pytest.fail(f"three runs aborted before the kill (each for a named reason): {reasons}")


def _check_stop(t_kill, states):
    """
    The tip stopped within v (lease + 5 ms) + v^2 / (2 a_max) of where it was at the kill
    (v: the fastest it went from the kill on), and never went below the dish.
    """
    before = [s for s in states if s[0] <= t_kill]
    assert before, "no needle state before the kill"
    t0, z0, vz0, _ = before[-1]
    z_kill = z0 + vz0 * (t_kill - t0)        # still moving as in the last sample before it
    rest = [s for s in states if s[0] > t_kill and s[3] == NeedleState.MOTION_IDLE]
    assert rest, "the needle never came to rest after the kill"
    t_rest, z_rest = rest[0][0], rest[0][1]
    speed = max(abs(s[2]) for s in states if before[-1][0] <= s[0] <= t_rest)
    assert speed > 0, "the needle was not moving at the kill"
    bound = speed * (LEASE_S + 0.005) + speed ** 2 / (2 * A_MAX) + 1e-6
    travelled = z_kill - z_rest
    assert travelled <= bound, (travelled, bound)
    # at rest by the bound: no sample stamped after it still shows motion (the first idle sample
    # itself may come late: a stage process stalled by the machine publishes after the stall,
    # while its simulated brake ran from the lapse instant, as the travel above shows)
    moving_after = [s[0] for s in states if t_kill < s[0] < t_rest]
    last_moving = max(moving_after, default=t_kill)
    assert last_moving - t_kill <= LEASE_S + 0.005 + speed / A_MAX + 0.01, \
        (last_moving - t_kill, t_rest - t_kill)
    assert min(s[1] for s in states) >= DISH_Z - 1e-9, "the tip went below the dish"
    return travelled, bound


def test_sigkill_of_the_supervisor_at_contact_stops_the_needle(ros_context, spin, node_process,
                                                               tmp_path):
    t_kill, states = _kill_supervisor_when(ros_context, spin, node_process, tmp_path,
                                           lambda s: "pierce" in s.phases())
    _check_stop(t_kill, states)


def test_sigkill_of_the_supervisor_mid_pierce_stops_the_needle(ros_context, spin, node_process,
                                                               tmp_path):
    # 100 um into the cell, halfway to the pierce's end
    t_kill, states = _kill_supervisor_when(ros_context, spin, node_process, tmp_path,
                                           lambda s: (s.last_z() or 1.0) < -100e-6)
    _check_stop(t_kill, states)


def test_killed_stage_is_reported_as_needle_state_lost(ros_context, spin, node_process, tmp_path):
    spring = spin(Spring(context=ros_context))
    force = spin(Node("steady_force", context=ros_context))
    pub = force.create_publisher(WrenchStamped, "injection_force", 50)
    force.create_timer(0.002, lambda: pub.publish(WrenchStamped()))   # the force never stops
    for attempt in range(3):       # a run aborted by load before the kill is run again
        with spring.lock:
            spring.status.clear()
        stage = node_process("stage_node", ros_args=stage_args())
        sup = node_process("-m cell_injection.nodes.supervisor_node", ros_args=supervisor_args(
            tmp_path / str(attempt), "-p", "pierce_velocity_m_s:=1e-5",
            "-p", "needle_timeout_s:=0.2"))
        assert wait_until(lambda: "approach" in spring.phases(), 60.0), spring.phases()
        time.sleep(0.5)            # into the slow pierce move, still above the cell
        if "aborted" not in spring.phases():
            break
        assert sup.stop() == 0 and stage.stop() == 0
    stage.proc.send_signal(signal.SIGKILL)
    stage.proc.wait(timeout=10)
    assert wait_until(lambda: "aborted" in spring.phases(), 10.0), spring.phases()
    reason = [s.reason for s in spring.status if s.phase_name == "aborted"][0]
    assert reason.startswith("needle state lost"), reason


def test_supervisor_refuses_to_start_beside_a_second_stage(ros_context, spin, node_process,
                                                           tmp_path):
    spring = spin(Spring(context=ros_context))
    node_process("stage_node", ros_args=stage_args())
    node_process("stage_node", ros_args=stage_args())          # same name, same graph
    sup = node_process("-m cell_injection.nodes.supervisor_node", ros_args=[
        "-p", f"log_dir:={tmp_path}", "-p", f"dish_z_m:={DISH_Z}",
        "-p", "max_pierce_depth_m:=0.2e-3", "-p", "search_depth_m:=0.2e-3"])
    caller = spin(Node("start_caller", context=ros_context))
    start = caller.create_client(Trigger, "supervisor_node/start")
    assert start.wait_for_service(timeout_sec=30.0)
    # both stages discovered here first (the supervisor's own discovery runs alongside: a
    # start it accepted before seeing the second stage would be a test of discovery, not of
    # the interlock)
    assert wait_until(lambda: caller.count_publishers("needle_state") == 2, 30.0)
    time.sleep(1.0)
    deadline, answer = time.monotonic() + 30.0, None
    while time.monotonic() < deadline:          # until the supervisor has seen both stages
        # a refused start has no effect: sent again while its answer is missing (a DDS race
        # can drop the first answers of a just-discovered service, nodes/service_call.py)
        answer = call_answered(start, Trigger.Request(), timeout_s=10.0, resend_after_s=2.0)
        assert answer is not None, "no answer to supervisor_node/start in 10 s"
        if "refusing" in answer.message or answer.success:
            break
        time.sleep(0.2)
    if answer.success:
        # the supervisor's own discovery had not seen the second stage yet: the run it started
        # must then abort on it at once (checked every 0.25 s during a run)
        assert wait_until(lambda: "aborted" in spring.phases(), 5.0), spring.phases()
        reason = [s.reason for s in spring.status if s.phase_name == "aborted"][0]
        assert "2 stages answer" in reason, reason
    else:
        assert "2 stages answer" in answer.message, answer.message
        time.sleep(0.5)
        assert "approach" not in spring.phases()
    assert sup.running()
