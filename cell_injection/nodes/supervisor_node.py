"""
Supervisor node: a thin rclpy adapter over
:class:`~cell_injection.supervision.state_machine.InjectionSupervisor`.

- subscribes ``needle_state`` (cell_injection_msgs/NeedleState) and ``injection_force``
  (geometry_msgs/WrenchStamped, ``wrench.force.z``), raw CDR, so the log holds the bytes exactly
  as published (they are decoded once for the state machine).  The sensor stamps each force
  sample with the stamp of the needle state it was computed from; the node looks the needle z up
  by that stamp, so a sample that arrives late still places contact and puncture where they were;
- records ``simulation_truth`` when a simulated sensor publishes it (never needs it);
- drives the stage through the ``move_stage`` action and its ``stage_node/stop`` service, and
  renews the stage's deadman lease on ``stage_node/heartbeat`` at ``heartbeat_rate_Hz``; every
  name is relative, so ``-r __ns:=/rig1`` moves the whole graph of a rig;
- refuses to start while more than one stage answers (two stages of one name would both
  execute every move);
- publishes ``supervisor_status`` on every phase change and at ``status_rate_Hz`` (with a
  summary of the live estimate: the predicted puncture position and the probability that the
  needle has passed it);
- a planned injection (``pierce_mode`` "planned") sends its pierce as a sampled trajectory
  (``MoveStage`` ``PROFILE_TRAJECTORY``);
- publishes the live estimate of the coming puncture on ``puncture_estimate`` during a run
  (:mod:`~cell_injection.nodes.estimate_thread`): the force callback only appends the sample
  with its needle state; a thread of its own estimates and publishes them in blocks of
  1 / ``estimate_rate_Hz`` of the samples' time (the cost of each is in /diagnostics); the
  executor thread logs them and gives the latest to the state machine (its early stop).  The
  cell model, its simulated cell and the sensor chain are those the sensor node's parameters
  describe (asked for between runs, the model built aside before a run needs it;
  ``autostart`` waits for it up to ``peer_timeout_s``); until they are there, and before
  contact, the estimate carries no numbers;
- logs every topic it sees to one rosbag2 bag per run (a folder with ``metadata.yaml`` and the
  MCAP file, :class:`~cell_injection.recording.bag.BagWriter`), each channel with the QoS profiles
  its publishers offered (asked of the graph, as ``ros2 bag record`` does), and every node's
  parameters as metadata: its own, those of the peer nodes fetched through
  their ``<node>/list_parameters`` and ``<node>/get_parameters`` services
  (:mod:`~cell_injection.nodes.peer_parameters`; a model and a sensor node describing
  different cells abort the run), and any records given in ``extra_metadata_json``;
- starts a run on ``~/start`` (std_srvs/Trigger) or by itself with ``autostart``.

The state machine's clock is the node clock (ROS time, so ``use_sim_time`` runs the timeouts on
/clock), held non-decreasing; log stamps and headers use the same clock.
Every parameter comes from one table
(:data:`~cell_injection.supervision.parameters.SUPERVISOR_PARAMETERS` for the thresholds,
:data:`~cell_injection.supervision.parameters.NODE_PARAMETERS` for the node's own I/O), defaults
in ``config/supervisor.yaml`` (written by
:func:`~cell_injection.supervision.parameters.defaults_yaml`).
"""

from __future__ import annotations

import math
import sys
from collections import OrderedDict
import threading
import time
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionClient
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from cell_injection_msgs.action import MoveStage
from cell_injection_msgs.msg import NeedleState, SimulationTruth, SupervisorStatus
from geometry_msgs.msg import WrenchStamped

from .. import health, messages, topics
from ..errors import ParameterError
from ..recording.bag import BagWriter
from ..recording.columns import sample_decoder
from ..supervision import commands, run_log
from ..supervision.commands import CommandPump
from ..supervision.live_feed import ESTIMATED_PHASES
from ..supervision.parameters import NODE_TABLE, SUPERVISOR_PARAMETERS, SupervisorParameters
from ..supervision.state_machine import InjectionSupervisor, MoveCommand, Phase
from .deadline_loop import DeadlineLoop
from .input_thread import InputThread
from .diagnostics import DiagnosticsPublisher
from .estimate_thread import EstimateThread
from .messages import fill
from .parameters import declare_table
from .peer_parameters import PeerParameters
from .qos import offered_profile, qos_profile
from .runtime import REALTIME_PRIORITY, NeverExecuted, run_node, take_all

_SPECS = NODE_TABLE.specs


# the 1 kHz inputs are decoded by struct (a few us) rather than deserialize_message (about 40 us
# of CPU each: at 2 kHz of inputs that alone was 8 % of a core)
_NEEDLE = sample_decoder(topics.NEEDLE_STATE.type_name)
_FORCE = sample_decoder(topics.INJECTION_FORCE.type_name)


class _ActionStage:
    """The stage as the command pump sees it: the ``move_stage`` action and ``~/stop``."""

    def __init__(self, node):
        self._node = node

    def stop(self, _reason) -> bool:
        return self._node._send_stop()

    def move(self, cmd):
        self._node._send_move(cmd)


class SupervisorNode(Node):
    def __init__(self, model_factory=None, **kwargs):
        """
        ``model_factory(values)``: the model of the live estimate from the sensor node's
        model values (default: the model node's
        :func:`~cell_injection.nodes.model_parameters.build_model`).
        """
        super().__init__("supervisor_node", **kwargs)
        values = declare_table(self, NODE_TABLE)
        self._lock = threading.RLock()
        self._values = NODE_TABLE.validate(values)
        self._pending_values = None       # validated by the on-set callback, not yet committed
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._commit_parameters)

        # the commands of the run to the stage (the pump holds the run's state machine)
        self._commands = CommandPump(InjectionSupervisor(self._supervisor_parameters()),
                                     _ActionStage(self))
        self._n_transitions = 0
        self._writer = None
        self.log_path = None
        self._end_time = None            # monotonic time the run ended
        self._last_needle = None         # last needle state (columns.sample_type)
        self._needle_at_stamp = OrderedDict()  # needle-state stamp [ns] -> needle state
        self._undecoded = 0              # inputs whose bytes were not the known layout
        self._last_force_t = -math.inf
        self._last_needle_t = -math.inf
        self._last_t = -math.inf          # the node clock, held non-decreasing
        self._next_stage_check_t = -math.inf
        self.run_count = 0
        self._log_error = ""             # why the last log write failed
        # arrivals on the node clock, against the streams' nominal rate
        self._input_rates = {t.name: health.RateMonitor(t.rate_Hz)
                             for t in (topics.NEEDLE_STATE, topics.INJECTION_FORCE)}

        group = MutuallyExclusiveCallbackGroup()
        # reliable (every sample goes into the log), a queue twice as deep as offered: a slow
        # callback (a chunk written to disk) must not overwrite samples not yet taken
        qos = qos_profile(replace(topics.STREAM, depth=2 * topics.STREAM.depth))
        if self._values["best_effort_inputs"]:
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        # the streams are taken in batches (_take_inputs), never by the executor one sample at a
        # time: at 1 kHz each executor wake costs about 0.1 ms of Python, and a supervisor that
        # falls behind its streams judges the past (it then aborts: max_input_age_s)
        taken = NeverExecuted()
        self._inputs = [
            (self.create_subscription(kind, topic.name, lambda _m: None, qos, raw=True,
                                      callback_group=taken), kind, handler, topic.name)
            # needle states first: a force sample looks up the needle state of its stamp
            for topic, kind, handler in ((topics.NEEDLE_STATE, NeedleState, self._on_needle),
                                         (topics.INJECTION_FORCE, WrenchStamped, self._on_force),
                                         (topics.SIMULATION_TRUTH, SimulationTruth,
                                          self._on_truth))]
        self._max_taken = max(100, int(4 * qos.depth))
        # a thread of its own waits on the three and takes them, at most input_rate_Hz times a
        # second (input_thread: the executor's wakes were most of this node's CPU)
        self._input = InputThread(self, [sub for sub, *_ in self._inputs], self._take_inputs,
                                  name="inputs", min_period_s=1.0 / self._values["input_rate_Hz"])
        self._status_pub = self.create_publisher(SupervisorStatus, topics.SUPERVISOR_STATUS.name,
                                                 qos_profile(topics.SUPERVISOR_STATUS.qos))
        self._move = ActionClient(
            self, MoveStage, self._values["stage_action"], callback_group=group
        )
        self._stop = self.create_client(Trigger, self._values["stage_stop_service"],
                                        callback_group=group)
        self.create_service(Trigger, "~/start", self._on_start, callback_group=group)
        # the stage explains a rejected goal on a topic (an action's goal response carries no text)
        self.create_subscription(String, self._values["stage_rejection_topic"],
                                 self._on_stage_rejection, 10, callback_group=group)
        self._peers = PeerParameters(
            self, [n.strip() for n in self._values["peer_nodes"].split(",") if n.strip()],
            callback_group=group, lock=self._lock, now_s=self._now_s,
            current_writer=lambda: self._writer, on_cells_disagree=self._on_cells_disagree,
            on_sensor_values=lambda values: self._estimates.use_sensor_values(values))
        self._start_heartbeat()
        self.create_timer(1.0 / self._values["tick_rate_Hz"], self._on_tick, callback_group=group)
        self.create_timer(1.0 / self._values["status_rate_Hz"], self._publish_status,
                          callback_group=group)
        # the live estimate: its own thread, so that the 1 kHz callbacks only append samples
        self._estimates = EstimateThread(self, self._values["estimate_rate_Hz"], lock=self._lock,
                                         model_factory=model_factory,
                                         supervisor_parameters=self._supervisor_parameters)
        self._diagnostics = DiagnosticsPublisher(self, self._health)
        self._heartbeat_loop.start()
        self._estimates.start()
        self._input.start()

    @property
    def sm(self) -> InjectionSupervisor:
        """The state machine of the current (or last) run."""
        return self._commands.sm

    @property
    def _feed(self):
        """The live feed of the current run (None: no estimate)."""
        return self._estimates.feed

    @property
    def _estimates_out(self):
        """Estimates published by the estimate thread, not yet taken by the executor thread."""
        return self._estimates.out

    # ------------------------------------------------------------------ clock and stage
    def _now_s(self) -> float:
        """The node clock [s], never going backwards (the state machine refuses that)."""
        self._last_t = max(self._last_t, self.get_clock().now().nanoseconds * 1e-9)
        return self._last_t

    def _start_heartbeat(self):
        """
        The heartbeat renewing the stage's deadman lease (the stage brakes when it stops for
        lease_s): its own thread, real-time where the OS permits it (``runtime.py`` says why),
        beating only while the executor runs (EXECUTOR_STALL_S).
        """
        self._alive_mono = time.monotonic()
        self._judged_stamp_s = math.nan      # the stamp of the newest input judged
        self._heartbeat_pub = self.create_publisher(Header, self._values["stage_heartbeat_topic"],
                                                    qos_profile(topics.HEARTBEAT))
        self._heartbeat = Header(frame_id=self.get_fully_qualified_name())
        self._heartbeat_loop = DeadlineLoop(self._beat, 1.0 / self._values["heartbeat_rate_Hz"],
                                            name="stage_heartbeat",
                                            realtime_priority=REALTIME_PRIORITY)

    def _beat(self):
        """
        One heartbeat (from its thread); none while the executor is hung, nor while a run judges
        inputs older than max_input_age_s (a supervisor behind its streams does not command).
        """
        if time.monotonic() - self._alive_mono > commands.EXECUTOR_STALL_S:
            return
        now = self.get_clock().now()
        if self._judging_the_past(now.nanoseconds * 1e-9):
            return
        self._heartbeat.stamp = now.to_msg()
        try:
            self._heartbeat_pub.publish(self._heartbeat)
        except Exception:              # the context went away at shutdown: beat no more
            if self.context.ok():
                raise

    def _judging_the_past(self, now_s: float) -> bool:
        """True while the run judges inputs older than max_input_age_s (no heartbeat then)."""
        return self.sm.input_late(now_s, self._judged_stamp_s)

    def stages_answering(self) -> int:
        """How many stages answer: needle_state publishers or move_stage action servers."""
        action = self._values["stage_action"]
        return max(self.count_publishers(topics.NEEDLE_STATE.name),
                   self.count_services(f"{action}/_action/send_goal"))

    # ------------------------------------------------------------------ parameters
    def _supervisor_parameters(self) -> SupervisorParameters:
        return SupervisorParameters(
            **{p.name: self._values[p.name] for p in SUPERVISOR_PARAMETERS}
        )

    def _validate_parameters(self, params) -> SetParametersResult:
        """Check a change against the tables and the run (nothing changes here)."""
        new = dict(self._values)
        try:
            for p in params:
                if p.name not in _SPECS:
                    continue          # e.g. use_sim_time
                new[p.name] = _SPECS[p.name].check(p.value)
            SupervisorParameters(**{s.name: new[s.name] for s in SUPERVISOR_PARAMETERS})
            run_log.extra_records(new["extra_metadata_json"])
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            if self.sm.phase not in (Phase.IDLE, Phase.DONE, Phase.ABORTED):
                return SetParametersResult(successful=False,
                                           reason=f"a run is in progress ({self.sm.phase.label})")
        self._pending_values = new
        return SetParametersResult(successful=True)

    def _commit_parameters(self, _params):
        """Take the values the validation accepted (rclpy has set them on the node)."""
        if self._pending_values is None:
            return
        with self._lock:
            self._values, self._pending_values = self._pending_values, None

    def parameters_dict(self) -> dict:
        return dict(self._values)

    # ------------------------------------------------------------------ run control
    def _on_start(self, request, response):
        ok, message = self.start_run()
        response.success, response.message = ok, message
        return response

    def start_run(self):
        """Start a run now; returns (success, message).  Never raises on a bad state."""
        with self._lock:
            if self.sm.phase not in (Phase.IDLE, Phase.DONE, Phase.ABORTED):
                return False, f"a run is in progress ({self.sm.phase.label})"
            if self._writer is not None:
                return False, "the previous run's log is still being written"
            now = self._now_s()
            if self._last_needle is None:
                return False, "no needle_state received yet"
            if now - self._last_needle_t > self._values["needle_timeout_s"]:
                return False, "no recent needle_state sample"
            if now - self._last_force_t > self._values["force_timeout_s"]:
                return False, "no recent injection_force sample"
            if not self._move.server_is_ready():
                return False, f"stage action {self._values['stage_action']!r} is not available"
            if self._heartbeat_pub.get_subscription_count() < 1:
                return False, (f"the stage does not listen to the heartbeat on "
                               f"{self._heartbeat_pub.topic_name} yet (its deadman would brake)")
            stages = self.stages_answering()
            if stages > 1:
                return False, (f"refusing to start: {stages} stages answer (needle_state "
                               f"publishers / {self._values['stage_action']} servers); two "
                               f"stages would both execute every move")
            self._take_inputs()                   # idle: any backlog dropped, the newest kept
            try:
                self._open_log()
            except (ParameterError, OSError) as exc:
                return False, f"cannot open the log: {exc}"
            self._commands.sm = InjectionSupervisor(self._supervisor_parameters())
            self._estimates.start_run(self._values["estimate_rate_Hz"])
            self._n_transitions = 0
            self._end_time = None
            self.run_count += 1
            self._feed_needle(now, self._last_needle)
            self._execute(self.sm.start(now))
            self._after_input()
            self._peers.fetch_for_run(self._writer, self._values["peer_timeout_s"])
            return True, f"run {self.run_count} started, logging to {self.log_path}"

    # ------------------------------------------------------------------ inputs
    def _take_inputs(self):
        """
        Every needle state, force sample and truth sample that arrived, in order per topic.
        Between runs (idle, no log open) only the newest of each matters (the start
        conditions): a backlog piled up while the executor was busy is counted, not judged, so
        a run never starts behind its streams.
        """
        with self._lock:
            self._take_inputs_locked()

    def _take_inputs_locked(self):
        idle = self.sm.phase is Phase.IDLE and self._writer is None
        for subscription, kind, handler, topic in self._inputs:
            batch = take_all(subscription, kind, True, self._max_taken)
            if idle and len(batch) > 1:
                rate = self._input_rates.get(topic)
                if rate is not None:
                    now = self._now_s()
                    for _ in batch[:-1]:
                        rate.tick(now)
                batch = batch[-1:]
            for data in batch:
                handler(data)

    def _on_needle(self, data: bytes):
        msg = _NEEDLE(data)
        if msg is None:
            self._undecodable(topics.NEEDLE_STATE, data)
            return
        self._alive_mono = time.monotonic()
        self._input_rates[topics.NEEDLE_STATE.name].tick(self._now_s())
        with self._lock:
            self._last_needle = msg
            self._last_needle_t = self._now_s()
            # the sensor stamps each force sample with the needle state it came from: remember
            # where the needle was at each stamp, so late samples still place contact right
            self._needle_at_stamp[msg.stamp_ns] = msg
            while len(self._needle_at_stamp) > commands.NEEDLE_HISTORY:
                self._needle_at_stamp.popitem(last=False)
            self._log(topics.NEEDLE_STATE, data)
            if self.sm.phase is Phase.IDLE:
                return
            self._execute(self._feed_needle(self._now_s(), msg))
            self._after_input()

    def _undecodable(self, topic: topics.Topic, data: bytes):
        """An input whose bytes are not the layout this node knows: logged as is, not judged."""
        self._undecoded += 1
        with self._lock:
            self._log(topic, data)
        self.get_logger().warning(
            f"{topic.name}: a message of {len(data)} bytes is not little-endian CDR of "
            f"{topic.type_name} ({self._undecoded} so far); logged, not judged",
            throttle_duration_sec=1.0)

    def _feed_needle(self, t, msg):
        taken = self._judged(msg.stamp_ns)
        return self.sm.on_needle_state(t, msg.position_m_z, msg.velocity_m_s_z,
                                       msg.acceleration_m_s2_z, x_m=msg.position_m_x,
                                       y_m=msg.position_m_y, motion=msg.motion,
                                       sample_time_s=taken)

    def _judged(self, stamp_ns: int) -> float:
        """
        Note the stamp of an input the state machine judges now; its time [s] (NaN for a zero
        stamp: a publisher that does not stamp its samples, whose age is unknown).
        """
        if stamp_ns == 0:
            return math.nan
        self._judged_stamp_s = stamp_ns * 1e-9
        return self._judged_stamp_s

    def _on_force(self, data: bytes):
        msg = _FORCE(data)
        if msg is None:
            self._undecodable(topics.INJECTION_FORCE, data)
            return
        self._input_rates[topics.INJECTION_FORCE.name].tick(self._now_s())
        with self._lock:
            self._last_force_t = self._now_s()
            self._log(topics.INJECTION_FORCE, data)
            if self.sm.phase is Phase.IDLE:
                return
            stamp = msg.stamp_ns
            needle = self._needle_at_stamp.get(stamp)
            f = msg.wrench_force_z
            self._execute(self.sm.on_force(self._last_force_t, f,
                                           z_m=None if needle is None else needle.position_m_z,
                                           sample_time_s=self._judged(stamp)))
            self._after_input()
            if (self._feed is not None and needle is not None
                    and self.sm.phase in ESTIMATED_PHASES):
                self._feed.push(stamp, needle.position_m_z, needle.velocity_m_s_z,
                                needle.acceleration_m_s2_z, f, needle.motion)
            if self._estimates_out:
                self._take_estimates(self._last_force_t)

    def _on_truth(self, data: bytes):
        with self._lock:
            self._log(topics.SIMULATION_TRUTH, data)

    def _on_tick(self):
        self._alive_mono = time.monotonic()
        with self._lock:
            now = self._now_s()
            if self._estimates_out:
                self._take_estimates(now)
            if self.sm.phase is Phase.IDLE:
                if self._estimates.wants_model:
                    # between runs: the estimate's model built before a run needs it
                    self._peers.prefetch_sensor(now, self._values["peer_timeout_s"])
                if (
                    self._values["autostart"]
                    and self.run_count == 0
                    and self._last_needle is not None
                    and now - self._last_force_t <= self._values["force_timeout_s"]
                    and self._move.server_is_ready()
                    and self._heartbeat_pub.get_subscription_count() > 0
                    and not self._rig_pending(now)
                ):
                    ok, message = self.start_run()
                    if ok:
                        self.get_logger().info(message)
                    elif message.startswith("refusing"):
                        self.get_logger().error(message, throttle_duration_sec=5.0)
                return
            if not self.sm.finished and now >= self._next_stage_check_t:
                self._next_stage_check_t = now + commands.STAGE_CHECK_PERIOD_S
                stages = self.stages_answering()
                if stages > 1:
                    self._execute(self.sm.abort(now, f"{stages} stages answer: a second stage "
                                                     f"appeared during the run"))
            self._commands.tick(now)
            self._execute(self.sm.tick(now))
            self._after_input()
            if (self._end_time is not None and self._writer is not None
                    and run_log.may_close(self.sm, now - self._end_time,
                                          self._values["log_tail_s"])):
                self._close_log()

    def _after_input(self):
        """Publish the status on every phase change; note the end of the run."""
        if len(self.sm.transitions) != self._n_transitions:
            for tr in self.sm.transitions[self._n_transitions:]:
                text = f"{tr.from_phase.label} -> {tr.to_phase.label}: {tr.reason}"
                if tr.to_phase is Phase.ABORTED:     # rclpy: one severity per call site
                    self.get_logger().warning(text)
                else:
                    self.get_logger().info(text)
                # one status per phase change, also when several happen at once (contact is a
                # status event at once followed by the pierce)
                self._publish_status(tr)
            self._n_transitions = len(self.sm.transitions)
        if self.sm.finished and self._end_time is None:
            self._end_time = self._now_s()

    def _publish_status(self, transition=None):
        with self._lock:
            now_ns = self.get_clock().now().nanoseconds
            fields = messages.supervisor_status(now_ns, self.sm.status(), transition)
            data = serialize_message(fill(SupervisorStatus(), fields))
            self._status_pub.publish(data)
            self._log(topics.SUPERVISOR_STATUS, data)

    def _on_stage_rejection(self, msg):
        with self._lock:
            self._commands.rejection_reason(self._now_s(), msg.data)
            self._after_input()

    # ------------------------------------------------------------------ commands to the stage
    def _execute(self, cmds):
        """Run the state machine's commands on the stage, in order (:class:`CommandPump`)."""
        self._commands.execute(cmds)

    def _send_stop(self) -> bool:
        """Ask the stage to stop; False while its answer is awaited."""
        if not self._stop.service_is_ready():
            self.get_logger().error("stage stop service is not available")
            return True
        self._stop.call_async(Trigger.Request()).add_done_callback(self._on_stop_done)
        return False

    def _on_stop_done(self, fut):
        with self._lock:
            res = fut.result() if not fut.cancelled() else None
            if res is None or not res.success:
                self.get_logger().error(
                    f"stage stop failed: {getattr(res, 'message', 'no answer')}"
                )
            self._commands.stop_answered()
            self._after_input()

    def _send_move(self, cmd: MoveCommand):
        if not self._move.server_is_ready():
            self._commands.rejected(self._now_s(), cmd.move_id,
                                    "stage action server not available")
            self._after_input()
            return
        goal = MoveStage.Goal()
        goal.profile = int(cmd.profile)
        goal.target_m.x, goal.target_m.y, goal.target_m.z = cmd.target_m
        goal.velocity_m_s = cmd.velocity_m_s
        goal.acceleration_m_s2 = cmd.acceleration_m_s2
        goal.stop_at_target = cmd.stop_at_target
        if cmd.trajectory is not None:        # a planned pierce: its samples
            (goal.trajectory_time_s, goal.trajectory_path_m,
             goal.trajectory_velocity_m_s) = (list(x) for x in cmd.trajectory)
        fut = self._move.send_goal_async(goal)
        fut.add_done_callback(lambda f, mid=cmd.move_id: self._on_goal_response(mid, f))

    def _on_goal_response(self, move_id, fut):
        with self._lock:
            handle = fut.result()
            now = self._now_s()
            if handle is None or not handle.accepted:
                self._commands.goal_rejected(now, move_id)
            else:
                self._commands.accepted(now, move_id)
                handle.get_result_async().add_done_callback(
                    lambda f, mid=move_id: self._on_move_result(mid, f))
            self._after_input()

    def _on_move_result(self, move_id, fut):
        with self._lock:
            wrapped = fut.result()
            res = wrapped.result
            success = wrapped.status == GoalStatus.STATUS_SUCCEEDED and res.success
            message = res.message or f"goal status {wrapped.status}"
            self._commands.finished(self._now_s(), move_id, success, message)
            self._after_input()

    # ------------------------------------------------------------------ the log
    def _open_log(self):
        path = run_log.bag_path(self._values["log_dir"], self._values["log_name"],
                                datetime.now(timezone.utc))
        path.parent.mkdir(parents=True, exist_ok=True)
        metadata = {"supervisor": self.parameters_dict(),
                    **run_log.extra_records(self._values["extra_metadata_json"])}
        self._writer = BagWriter(path, metadata, offered_qos=self._offered_qos)
        self.log_path = str(path)
        self._log_error = ""

    def _offered_qos(self, topic):
        """The QoS profiles the publishers of ``topic`` offer, as the graph reports them."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:                                            # noqa: BLE001
            return []
        return [offered_profile(info.qos_profile) for info in infos]

    def _log(self, topic: topics.Topic, data):
        if self._writer is None:
            return
        try:
            self._writer.write(topic.log_name, topic.type_name, data,
                               self.get_clock().now().nanoseconds)
        except ParameterError as exc:            # a closed log (signal) must not kill the node
            self.get_logger().error(f"log write failed: {exc}")
            self._log_error = str(exc)
            self._writer = None

    def _close_log(self):
        with self._lock:
            if self._writer is not None:
                self._writer.close()
                self.get_logger().info(f"log closed: {self.log_path}")
            self._writer = None

    def close(self):
        """Stop the inputs, the heartbeat and the estimate, close the current log (shutdown)."""
        if not self._input.stop():
            self.get_logger().warning("the input thread did not stop")
        self._heartbeat_loop.stop()
        self._estimates.close()
        self._close_log()

    # ------------------------------------------------------------------ peers and estimates
    def _on_cells_disagree(self, why: str):
        """(Under the lock.)  The sensor and the model node describe different cells: abort."""
        if not self.sm.finished:
            self._execute(self.sm.abort(self._now_s(), why))
            self._after_input()

    def _rig_pending(self, now) -> bool:
        """The estimate's model was asked for (or is building) and may still come."""
        est = self._estimates
        if est.rig is not None or est.error:
            return False
        return est.building or self._peers.sensor_may_answer(now, self._values["peer_timeout_s"])

    def _take_estimates(self, t):
        """
        (Executor thread, under the lock.)  Log the new estimates; the latest to the run at
        ``t``, the time of the callback (the state machine's clock never goes back).
        """
        latest = None
        for estimate, data in self._estimates.take():
            self._log(topics.PUNCTURE_ESTIMATE, data)
            latest = estimate if estimate.ok else latest
        if latest is not None and self.sm.phase in ESTIMATED_PHASES:
            self._execute(self.sm.on_estimate(t, latest.puncture_position_m,
                                              *latest.puncture_position_ci95_m))
            self._after_input()

    # ------------------------------------------------------------------ diagnostics
    def _health(self, now_s):
        """Diagnostics: the input streams, the run, the log writer."""
        out = [m.status(f"{name} in", now_s) for name, m in self._input_rates.items()]
        if out:
            inputs = out[0]
            if self._undecoded:
                inputs.add("undecodable_messages", self._undecoded)
                inputs.worsen(health.WARN, f"{self._undecoded} inputs not of the known layout")
            if self._input.failures:
                inputs.worsen(health.ERROR, f"inputs not processed: {self._input.error}")
            elif not self._input.running and self.context.ok():
                inputs.worsen(health.ERROR, "input thread not running")
        with self._lock:
            phase, runs = self.sm.phase, self.run_count
            writer, path, error = self._writer, self.log_path, self._log_error
        run = health.Status("run", message=phase.label)
        run.add("phase", phase.label).add("runs", runs)
        if phase is Phase.ABORTED:
            run.worsen(health.WARN, f"aborted: {self.sm.status().reason}")
        log = health.Status("log writer")
        log.add("path", path or "")
        if writer is not None and not writer.closed:
            log.message = "writing"
            log.add("state", "open").add("messages", writer.message_count)
            try:
                log.add("bytes", Path(writer.path).stat().st_size)
            except OSError as exc:
                log.worsen(health.ERROR, f"log file unreadable: {exc}")
        else:
            log.message = "closed" if path else "no run yet"
            log.add("state", "closed")
        if error:
            log.worsen(health.ERROR, f"last write failed: {error}")
        loop = self._heartbeat_loop
        beat = health.Status("heartbeat", message=loop.scheduling or "starting")
        beat.add("topic", self._heartbeat_pub.topic_name)
        beat.add("rate_Hz", self._values["heartbeat_rate_Hz"]).add("beats", loop.ticks)
        beat.add("missed_deadlines", loop.missed)
        beat.add("stages_hearing", self._heartbeat_pub.get_subscription_count())
        if not loop.running and self.context.ok():
            beat.worsen(health.ERROR, "heartbeat thread not running")
        return out + [run, log, beat, self._estimates.health()]

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None) -> int:
    # SIGINT/SIGTERM end the spin loop (runtime.run_node); close() then closes the log, and the
    # writer's atexit hook is the last resort.  A SIGKILL leaves the log readable up to its last
    # complete chunk, and the stage brakes when the heartbeat stops.
    return run_node(SupervisorNode, "supervisor_node", args)


if __name__ == "__main__":
    sys.exit(main())
