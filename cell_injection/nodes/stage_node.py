"""
ROS 2 adapter of the XYZ stage simulator (:mod:`cell_injection.motion`; no kinematics here).

- publishes ``needle_state`` (cell_injection_msgs/NeedleState) at ``publish_rate_Hz``: the encoder
  position, velocity, acceleration, motion code and move id, one sample per period of the node
  clock, each stamped with its own grid time; a tick that comes late publishes every sample it
  missed (as a stage controller's buffered encoder samples), up to 0.25 s of them.
  ``publish_mode`` 'thread' (default) publishes from a dedicated thread sleeping to absolute
  deadlines; 'timer' uses an rclpy timer (an executor wake per tick: about twice the CPU);
- serves the ``move_stage`` action (cell_injection_msgs/MoveStage) with feedback at
  ``feedback_rate_Hz``: the trapezoid, constant-velocity and constant-acceleration profiles, and
  a sampled trajectory (``PROFILE_TRAJECTORY``: times, path positions and speeds, checked against
  the velocity, acceleration and jerk limits before it moves; :mod:`cell_injection.motion`
  executes it). A goal that breaks a limit is rejected; the reason is logged and published
  on ``~/move_rejected`` (std_msgs/String). A new goal replaces the running one (which is aborted
  with "superseded"); a cancel brakes the stage to rest at the maximum deceleration;
- serves ``~/stop`` (std_srvs/Trigger): emergency stop at the maximum deceleration; the running
  goal is aborted;
- the deadman: every move runs under a lease of ``lease_s`` (at most 0.1 s), opened by the goal
  and renewed by any message on ``~/heartbeat`` (std_msgs/Header; the supervisor sends one every
  20 ms). When it lapses (client killed, graph cut) the stage brakes to rest at
  ``max_acceleration_m_s2`` from the instant of the lapse and aborts the goal ("deadman");
- the hard floor: no target below ``dish_z_m`` is accepted and every brake ends on it at the
  latest, so the tip never goes below the dish plane.

Time is the node clock (ROS time; ``use_sim_time`` makes it /clock): motion, stamps, the lease.

Parameters come from one table (:mod:`cell_injection.motion.parameters`, ``config/stage.yaml``);
changes are validated and a bad one is refused with a reason (limits only change at rest).

Run: ``stage_node [--ros-args --params-file config/stage.yaml -p max_velocity_m_s:=0.002]``
"""

from __future__ import annotations

import math
import sys
import threading

from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from geometry_msgs.msg import TransformStamped
from std_msgs.msg import Header, String
from tf2_msgs.msg import TFMessage
from std_srvs.srv import Trigger

from cell_injection_msgs.action import MoveStage
from cell_injection_msgs.msg import NeedleState

from .. import health, messages, topics
from ..errors import ParameterError
from ..motion import StageSimulator
from ..motion import parameters as params
from ..recording.cdr import encoder
from .diagnostics import DiagnosticsPublisher
from .deadline_loop import DeadlineLoop
from .parameters import declare_table, table_changes
from .qos import qos_profile
from .runtime import NeverExecuted, run_node, take_all

_ENCODE_STATE = encoder(topics.NEEDLE_STATE.type_name)
#: the longest stall after which the stage still publishes every sample it missed [s]
_MAX_CATCH_UP_S = 0.25


#: most heartbeats read at one needle sample (a 20 Hz heartbeat brings about one)
_MAX_BEATS_TAKEN = 1000


def _point(p, xyz):
    p.x, p.y, p.z = (float(c) for c in xyz)
    return p


class StageNode(Node):
    """The stage: NeedleState publisher, MoveStage action server, emergency stop, deadman."""

    def __init__(self, node_name: str = "stage_node", **kwargs):
        super().__init__(node_name, **kwargs)
        values = params.validate(declare_table(self, params.TABLE))
        # a bad start-up configuration raises (main reports it)
        limits = params.build_limits(values)
        self._values = values
        self._lock = threading.RLock()
        self._sim = StageSimulator(limits, position_m=values["initial_position_m"],
                                   time_s=self._clock_s())
        self._stopped: dict[int, str] = {}          # move id -> why it was interrupted
        self._pending_values: dict | None = None
        self._lease_until_s = -math.inf             # node-clock time the running move's lease ends
        self._lease_lapses = 0
        self._heartbeats, self._last_heartbeat_s = 0, -math.inf
        # the age of the newest heartbeat (from its send stamp) at each sample of a moving needle
        self._newest_beat_s = -math.inf
        self._beat_age = health.AgeHistogram(bin_s=1e-3, max_s=1.0)
        # move id -> [goal handle, future, t_start, canceling]
        self._goals: dict[int, list] = {}
        # the sample grid: every 1 / publish_rate_Hz of the node clock one needle state, sampled
        # at its grid time whoever advances the simulator (see _advance)
        self._grid = None                 # (t0 [s], index of the next grid time)
        self._pending = []                # samples of passed grid times, not yet published
        self._skipped_samples = 0         # grid times given up after a stall (_MAX_CATCH_UP_S)

        self._state_pub = self.create_publisher(NeedleState, topics.NEEDLE_STATE.name,
                                                qos_profile(topics.NEEDLE_STATE.qos))
        self._rejected_pub = self.create_publisher(String, "~/move_rejected", 10)
        # the heartbeat is read where the needle moves (the publisher tick), never by the
        # executor: a stalled executor thread must not look like a silent client
        self._heartbeat_sub = self.create_subscription(Header, "~/heartbeat", lambda _m: None,
                                                       qos_profile(topics.HEARTBEAT),
                                                       callback_group=NeverExecuted())
        self._rate = health.RateMonitor(values["publish_rate_Hz"])
        # frames: world -> stage once (latched), stage -> needle (the tip) at about 50 Hz
        self._tf_static_pub = self.create_publisher(TFMessage, topics.TF_STATIC.name,
                                                    qos_profile(topics.TF_STATIC.qos))
        self._tf_pub = self.create_publisher(TFMessage, topics.TF.name,
                                             qos_profile(topics.TF.qos))
        self._tf_msg = TFMessage(transforms=[TransformStamped()])
        self._tf_every = self._tf_decimation(values["publish_rate_Hz"])
        self._ticks = 0
        self._publish_static_frames()
        self._closing = threading.Event()       # set on shutdown: the goals end, nothing publishes
        self._destroyed = False
        self._timer = self._publisher = None
        if values["publish_mode"] == "timer":
            self._timer = self.create_timer(1.0 / values["publish_rate_Hz"], self._publish_state)
        else:
            self._publisher = DeadlineLoop(self._publish_state, 1.0 / values["publish_rate_Hz"],
                                           name="needle_state_publisher")
        # goal execution never blocks the executor: each goal's execute callback is a coroutine
        # that awaits a future, and this timer watches the running goals, publishes their
        # feedback and completes the future when the move ends (one SingleThreadedExecutor
        # serves everything; see runtime.py for why not a MultiThreadedExecutor)
        self._feedback_timer = self.create_timer(1.0 / values["feedback_rate_Hz"],
                                                 self._watch_goals)
        self._action = ActionServer(self, MoveStage, "move_stage", execute_callback=self._execute,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._commit_parameters)
        self.get_logger().info(
            f"stage ready at {tuple(values['initial_position_m'])} m; limits "
            f"{limits.max_velocity_m_s:g} m/s, {limits.max_acceleration_m_s2:g} m/s^2; "
            f"floor (dish) z = {limits.dish_z_m:g} m; "
            f"lease {values['lease_s']:g} s; "
            f"needle_state at {values['publish_rate_Hz']:g} Hz ({values['publish_mode']})"
        )
        self._diagnostics = DiagnosticsPublisher(self, self._health)
        if self._publisher is not None:          # last: every entity it touches exists
            self._publisher.start()

    @property
    def publish_stats(self) -> dict:
        """Ticks of the publisher thread and deadlines it missed (empty in 'timer' mode)."""
        if self._publisher is None:
            return {}
        return {"ticks": self._publisher.ticks, "missed_deadlines": self._publisher.missed,
                "running": self._publisher.running}

    @property
    def lease_lapses(self) -> int:
        """How many moves the deadman has braked."""
        return self._lease_lapses

    # --- state -------------------------------------------------------------------------------
    def _clock_s(self) -> float:
        """The node clock in seconds (ROS time: the simulated /clock under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _now(self):
        """
        Advance the simulator to the present and return its sample (hold the lock).

        The deadman: a move whose lease ran out is braked from the instant of the lapse (the
        simulator's plans are exact functions of time, so a late check changes nothing of what
        the stage does; no sample before the lapse is published late, the clock only moves on).
        """
        t = max(self._clock_s(), self._sim.time_s)
        plan = self._sim.plan
        if plan is not None and plan.profile is not None and t > self._lease_until_s:
            self._take_heartbeats()
        if plan is not None and plan.profile is not None and t > self._lease_until_s:
            t_lapse = max(self._lease_until_s, self._sim.time_s)
            self._advance(t_lapse)
            if self._sim.moving:
                self._sim.stop()
                self._lease_lapses += 1
                last = (f"{t - self._last_heartbeat_s:.3f} s ago" if self._heartbeats
                        else "never")
                self._stopped[plan.move_id] = (
                    f"deadman: no heartbeat from the commanding client within lease_s = "
                    f"{self._values['lease_s']:g} s (last one {last})")
        return self._advance(t)

    def _advance(self, t: float):
        """
        Advance the simulator to ``t`` (hold the lock), keeping the sample of every grid time
        passed on the way for the publisher: a real stage's controller samples its encoders at a
        fixed rate whenever its host reads them, so a late tick publishes every sample it missed,
        each stamped with its own time, and the needle_state stream has one sample per period
        (the sensor's filters and the log assume it).  After a stall longer than
        ``_MAX_CATCH_UP_S`` the grid restarts at ``t`` and the samples given up are counted.
        """
        period = 1.0 / self._values["publish_rate_Hz"]
        if self._grid is None or self._grid[2] != period:
            self._grid = [max(t, self._sim.time_s), 0, period]
        t0, k, _ = self._grid
        behind = t - (t0 + k * period)
        if behind > _MAX_CATCH_UP_S:
            given_up = int(behind / period) - int(_MAX_CATCH_UP_S / period)
            self._skipped_samples += given_up
            k += given_up
        while t0 + k * period <= t:
            tk = t0 + k * period
            if tk >= self._sim.time_s:
                self._pending.append(self._sim.advance_to(tk))
            k += 1
        self._grid[1] = k
        return self._sim.advance_to(t)

    def _take_heartbeats(self) -> bool:
        """Read the heartbeats that arrived; True if there was one (renews the lease)."""
        got, now = False, self._clock_s()
        for beat in take_all(self._heartbeat_sub, Header, False, _MAX_BEATS_TAKEN):
            stamp = beat.stamp
            # the lease runs from when the client sent it (never from a later time:
            # a heartbeat read late, or stamped by a clock ahead, extends nothing)
            sent = min(stamp.sec + 1e-9 * stamp.nanosec, now)
            self._lease_until_s = max(self._lease_until_s, sent + self._values["lease_s"])
            self._newest_beat_s = max(self._newest_beat_s, sent)
            got = True
        if got:
            self._last_heartbeat_s = now
            self._heartbeats += 1
        return got

    def _publish_state(self):
        if self._closing.is_set():
            return
        with self._lock:
            self._take_heartbeats()
            # the simulator's plans are exact functions of time, so a late tick changes no
            # kinematics: it publishes the samples of the grid times it passed (_advance)
            self._now()
            samples, self._pending = self._pending, []
            frame_id = self._values["frame_id"]
            if self._sim.moving and self._newest_beat_s > -math.inf and samples:
                self._beat_age.add(samples[-1].time_s - self._newest_beat_s)
        for s in samples:
            self._publish_sample(s, frame_id)

    def _publish_sample(self, s, frame_id: str):
        # stamped with the sample's own time; published as the CDR bytes of the package's
        # encoder (a third of the CPU of filling and publishing an rclpy message)
        t_ns = int(round(s.time_s * 1e9))
        try:
            self._state_pub.publish(_ENCODE_STATE(messages.needle_state(t_ns, s, frame_id)))
        except Exception:
            if self._closing.is_set() or not self.context.ok():
                self._closing.set()         # the context went away under us: publish no more
                return
            raise
        self._rate.tick(s.time_s)
        self._ticks += 1
        if self._ticks % self._tf_every == 0:
            tf = self._tf_msg.transforms[0]
            tf.header.stamp.sec, tf.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            tf.header.frame_id = frame_id
            tf.child_frame_id = topics.NEEDLE_FRAME
            t = tf.transform.translation
            t.x, t.y, t.z = (float(c) for c in s.position_m)
            tf.transform.rotation.w = 1.0
            self._tf_pub.publish(self._tf_msg)

    @staticmethod
    def _tf_decimation(rate_Hz) -> int:
        return max(1, int(round(rate_Hz / topics.TF.rate_Hz)))

    def _publish_static_frames(self):
        """
        world -> stage: the identity (the stage's frame is the lab's), latched for late
        subscribers.
        """
        tf = TransformStamped()
        tf.header.stamp = self.get_clock().now().to_msg()
        tf.header.frame_id = topics.WORLD_FRAME
        tf.child_frame_id = self._values["frame_id"]
        tf.transform.rotation.w = 1.0
        self._tf_static_pub.publish(TFMessage(transforms=[tf]))

    def _health(self, now_s):
        """Diagnostics: the needle_state stream and the stage's own state."""
        stream = self._rate.status(topics.NEEDLE_STATE.name, now_s)
        stream.add("publish_mode", self._values["publish_mode"])
        if self._publisher is not None:
            stream.add("publisher_thread_missed_deadlines", self._publisher.missed)
            if not self._publisher.running and not self._closing.is_set():
                stream.worsen(health.ERROR, "publisher thread not running")
        stream.add("samples_given_up", self._skipped_samples)
        if self._skipped_samples:
            stream.worsen(health.WARN, f"{self._skipped_samples} samples given up after stalls "
                                       f"longer than {_MAX_CATCH_UP_S:g} s")
        with self._lock:
            s = self._sim.sample()
            moving = self._sim.moving
        stage = health.Status("stage", message="moving" if moving else "at rest")
        for axis, x in zip("xyz", s.position_m):
            stage.add(f"position_{axis}_m", float(x))
        stage.add("speed_m_s", float(s.speed_m_s)).add("move_id", int(s.move_id))
        age = self._beat_age
        deadman = health.Status("deadman", message=f"lease {self._values['lease_s']:g} s")
        deadman.add("lease_s", self._values["lease_s"]).add("lease_lapses", self._lease_lapses)
        deadman.add("heartbeats", self._heartbeats).add("moving_samples", age.count)
        for q in (0.5, 0.99, 0.999):
            deadman.add(f"heartbeat_age_p{100 * q:g}_ms", 1e3 * age.quantile(q))
        deadman.add("heartbeat_age_max_ms", 1e3 * age.max_s)
        deadman.add("samples_age_over_50ms", age.above(0.05))
        return [stream, stage, deadman]

    # --- MoveStage ---------------------------------------------------------------------------
    @staticmethod
    def _goal_args(goal):
        t = goal.target_m
        args = dict(target_m=(t.x, t.y, t.z), profile=goal.profile,
                    velocity_m_s=goal.velocity_m_s, acceleration_m_s2=goal.acceleration_m_s2,
                    stop_at_target=goal.stop_at_target)
        if goal.profile == MoveStage.Goal.PROFILE_TRAJECTORY:
            args["trajectory"] = (goal.trajectory_time_s, goal.trajectory_path_m,
                                  goal.trajectory_velocity_m_s)
        return args

    def _on_goal(self, goal) -> GoalResponse:
        if self._closing.is_set():
            return GoalResponse.REJECT
        try:
            with self._lock:
                self._now()
                self._sim.check_move(**self._goal_args(goal))
        except ParameterError as exc:
            reason = f"move rejected: {exc}"
            self.get_logger().warning(reason)
            self._rejected_pub.publish(String(data=reason))
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, _goal_handle) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _result(self, success: bool, message: str, t_start: float):
        with self._lock:
            s = self._now()
        res = MoveStage.Result(
            success=success, message=message, duration_s=max(0.0, s.time_s - t_start)
        )
        _point(res.final_position_m, s.position_m)
        return res

    async def _execute(self, goal_handle):
        args = self._goal_args(goal_handle.request)
        with self._lock:
            t_start = self._now().time_s
            try:
                plan = self._sim.start_move(**args)
            except ParameterError as exc:       # the state changed since the goal was accepted
                goal_handle.abort()
                return self._result(False, f"move rejected: {exc}", t_start)
            # the goal itself opens the lease; heartbeats on ~/heartbeat renew it
            self._lease_until_s = t_start + self._values["lease_s"]
            done = Future(executor=self.executor)
            self._goals[plan.move_id] = [goal_handle, done, t_start, False]
        return await done

    def _finish_goal(self, move_id: int, outcome: str, success: bool, message: str):
        # once per goal, whichever thread comes first (the goal watcher in the executor, or
        # close() at shutdown from another thread)
        with self._lock:
            entry = self._goals.pop(move_id, None)
            self._stopped.pop(move_id, None)
        if entry is None:
            return
        goal_handle, done, t_start, _ = entry
        if goal_handle.is_active:
            getattr(goal_handle, outcome)()
        done.set_result(self._result(success, message, t_start))

    def _watch_goals(self):
        """Feedback of the running goals; end each one when its move is over (a timer callback)."""
        for move_id in list(self._goals):
            entry = self._goals.get(move_id)
            if entry is None:                  # finished meanwhile (close() at shutdown)
                continue
            goal_handle, _, t_start, canceling = entry
            with self._lock:
                s = self._now()
                superseded = self._sim.move_id != move_id
                stopped = self._stopped.get(move_id)
                if goal_handle.is_cancel_requested and not canceling and not superseded:
                    entry[3] = canceling = True
                    self._sim.stop()
                remaining = self._sim.remaining_m()
                moving = self._sim.moving and not superseded
            if superseded:
                self._finish_goal(move_id, "abort", False,
                                  f"superseded by move {self._sim.move_id}")
            elif self._closing.is_set():
                with self._lock:
                    self._sim.stop()
                self._finish_goal(move_id, "abort", False,
                                  "stage node shutting down: braking to rest")
            elif not goal_handle.is_active:
                self._finish_goal(move_id, "abort", False, "goal no longer active")
            elif moving:
                fb = MoveStage.Feedback(speed_m_s=s.speed_m_s, remaining_m=remaining)
                _point(fb.position_m, s.position_m)
                goal_handle.publish_feedback(fb)
            elif canceling:
                self._finish_goal(move_id, "canceled", False, "canceled: braked to rest")
            elif stopped:
                self._finish_goal(move_id, "abort", False, f"stopped: {stopped}")
            else:
                self._finish_goal(move_id, "succeed", True, "reached target")

    # --- emergency stop ----------------------------------------------------------------------
    def _on_stop(self, _request, response):
        with self._lock:
            s = self._now()
            if not self._sim.moving:
                response.success, response.message = True, "stage already at rest"
                return response
            distance = self._sim.braking_distance_m()
            self._sim.stop()
            self._stopped[s.move_id] = "emergency stop"
        response.success = True
        response.message = f"braking from {s.speed_m_s:g} m/s over at most {distance:g} m"
        self.get_logger().warning(f"emergency stop: {response.message}")
        return response

    # --- parameters --------------------------------------------------------------------------
    def _validate_parameters(self, changed) -> SetParametersResult:
        values = dict(self._values)
        mine = table_changes(params.TABLE, changed)
        try:
            values.update(params.validate(mine))
            names = set(mine)
            if names & set(params.LIMIT_KEYS):
                limits = params.build_limits(values)
                with self._lock:
                    self._now()
                    if self._sim.moving:
                        raise ParameterError(sorted(names & set(params.LIMIT_KEYS))[0], "", "",
                                             "stage limits cannot change during a move")
                    limits.check_position("position_m", self._sim.sample().true_position_m,
                                          error=ParameterError)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_values = values
        return SetParametersResult(successful=True)

    def _commit_parameters(self, changed):
        values, self._pending_values = self._pending_values, None
        if values is None:
            return
        old = self._values
        self._values = values
        names = {p.name for p in changed}
        if names & set(params.LIMIT_KEYS):
            with self._lock:
                self._sim.set_limits(params.build_limits(values))
        if values["frame_id"] != old["frame_id"]:
            self._publish_static_frames()
        if values["publish_rate_Hz"] != old["publish_rate_Hz"]:
            self._rate = health.RateMonitor(values["publish_rate_Hz"])
            self._tf_every = self._tf_decimation(values["publish_rate_Hz"])
            if self._publisher is not None:
                self._publisher.period_s = 1.0 / values["publish_rate_Hz"]
            else:
                self._timer.timer_period_ns = int(1e9 / values["publish_rate_Hz"])
        if values["feedback_rate_Hz"] != old["feedback_rate_Hz"]:
            self._feedback_timer.timer_period_ns = int(1e9 / values["feedback_rate_Hz"])

    def close(self):
        """Stop publishing and end the running goal loops (before the node is destroyed)."""
        if self._closing.is_set():
            return
        self._closing.set()
        if self._timer is not None:
            # not cancel(): a handler already taken from the executor's wait would then fail
            # ("timer is canceled"); a period this long just lets the timer fire no more
            self._timer.timer_period_ns = 10**18
        if self._publisher is not None:
            if not self._publisher.stop():
                self.get_logger().warning("needle_state publisher thread did not stop")
            st = self.publish_stats
            self.get_logger().info(f"needle_state publisher stopped: {st['ticks']} messages, "
                                   f"{st['missed_deadlines']} deadlines missed")
        with self._lock:
            self._now()
            self._sim.stop()
        for move_id in list(self._goals):
            self._finish_goal(move_id, "abort", False, "stage node shutting down: braking to rest")

    def destroy_node(self):
        if self._destroyed:
            return
        self.close()
        self._destroyed = True
        self._action.destroy()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(StageNode, "stage_node", args)


if __name__ == "__main__":
    sys.exit(main())
