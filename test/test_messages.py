"""
One source of every recorded message's content (cell_injection.messages), and one rig logic.

- every builder fills every field of its type's definition (nothing left to a default);
- an rclpy message filled from a builder's dict (what the nodes publish) serialises to the bytes
  the log writer's CDR encoder makes of the same dict (what the simulated runner writes), and
  decodes back to the same fields;
- the sensor node and the stage node publish, for the same needle states, exactly the records a
  simulated run writes for them (the same bytes);
- the command pump gives the supervisor the same answers, and the stage the same commands,
  whether the stage answers at once (the simulated runner) or later (the action, as the node
  sees it).
"""

import math
import sys
import time
from pathlib import Path

import pytest

from cell_injection import messages, topics
from cell_injection.analysis.live import LiveEstimate
from cell_injection.motion import StageSimulator
from cell_injection.recording import cdr
from cell_injection.sensing import CellResponse, SensorSample
from cell_injection.supervision import simulate
from cell_injection.supervision.state_machine import (Phase, SupervisorStatus, Transition)

sys.path.insert(0, str(Path(__file__).parent))

T_NS = 1_700_000_123_456_789_012


def _moving_sample():
    """A stage sample in the middle of a move (every field non-trivial)."""
    stage = StageSimulator(position_m=(1e-3, -2e-3, 2e-3))
    stage.start_move((1.5e-3, -2e-3, 1e-3), velocity_m_s=1e-3, acceleration_m_s2=1e-2)
    for _ in range(37):
        sample = stage.step(1e-3)
    assert sample.motion != 0 and sample.move_id > 0 and sample.velocity_m_s[2] < 0
    return sample


def _status():
    return SupervisorStatus(time_s=1.25, phase=Phase.PIERCE, reason="contact at 3 uN",
                            contact_position_m=-1.5e-6, puncture_position_m=math.nan,
                            puncture_force_N=math.nan, peak_force_N=4.5e-5,
                            baseline_force_N=1e-7, noise_force_N=2e-7)


def _estimate(ok=True):
    if not ok:
        return LiveEstimate("no contact yet", 0.5, 12, message="no contact yet")
    return LiveEstimate("ok", 0.75, 420, c1_Pa=1.9e5, c1_ci95_Pa=(1.7e5, 2.1e5),
                        contact_position_m=-2e-6, contact_ci95_m=(-4e-6, 1e-7),
                        deformation_m=8e-5, puncture_deformation_m=2.1e-4,
                        puncture_deformation_ci95_m=(1.9e-4, 2.3e-4), puncture_force_N=3e-4,
                        puncture_force_ci95_N=(2.8e-4, 3.3e-4), puncture_position_m=-2.12e-4,
                        puncture_position_ci95_m=(-2.3e-4, -1.9e-4), puncture_probability=0.02)


def _cases():
    """(type name, builder's dict) of every recorded type, with representative inputs."""
    sample = _moving_sample()
    response = CellResponse(2.5e-4, 1.2e-4, 1.9e5, 3.3e4, True, False, "")
    reading = SensorSample(2.5e-4, 0.0245, 0.0241, 0.0243, 0.0239, 2.44e-4)
    status = _status()
    tr = Transition(1.2, Phase.CONTACT, Phase.PIERCE, "the pierce move starts")
    return [
        ("needle_state", messages.needle_state(T_NS, sample)),
        ("injection_force", messages.injection_force(T_NS, reading)),
        ("simulation_truth", messages.simulation_truth(T_NS, response, reading)),
        ("supervisor_status", messages.supervisor_status(T_NS, status)),
        ("supervisor_status", messages.supervisor_status(T_NS, status, tr)),
        ("puncture_estimate", messages.puncture_estimate(T_NS, _estimate())),
        ("puncture_estimate", messages.puncture_estimate(T_NS, _estimate(ok=False))),
    ]


_TYPES = {t.name: t.type_name for t in topics.RECORDED}


def _field_names(type_name):
    pkg, _, name = type_name.split("/")
    return [f[0] for f in cdr._fields(pkg, name)], {f[0]: f[1] for f in cdr._fields(pkg, name)}


def _check_complete(type_name, fields):
    names, kinds = _field_names(type_name)
    assert sorted(fields) == sorted(names), (type_name, sorted(fields), sorted(names))
    for name in names:
        if isinstance(fields[name], dict):
            _check_complete(kinds[name].replace("/", "/msg/", 1), fields[name])


@pytest.mark.parametrize("topic,fields", _cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_every_builder_fills_every_field_of_its_type(topic, fields):
    _check_complete(_TYPES[topic], fields)


def test_a_transition_names_its_own_phase_and_reason():
    status = _status()
    tr = Transition(1.2, Phase.CONTACT, Phase.PIERCE, "the pierce move starts")
    own = messages.supervisor_status(T_NS, status)
    of_tr = messages.supervisor_status(T_NS, status, tr)
    assert (of_tr["phase"], of_tr["phase_name"], of_tr["reason"]) == (
        int(Phase.PIERCE), "pierce", "the pierce move starts")
    assert own["reason"] == "contact at 3 uN" and own["phase_name"] == "pierce"
    rest = [k for k in own if k not in ("phase", "phase_name", "reason")]
    assert all(_same(own[k], of_tr[k]) for k in rest)


def _as_fields(msg, like):
    """The rclpy message's fields, in the shape of ``like``."""
    return {k: _as_fields(getattr(msg, k), v) if isinstance(v, dict) else getattr(msg, k)
            for k, v in like.items()}


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b and type(a) is type(b)


def _rclpy_type(type_name):
    import importlib

    pkg, sub, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


@pytest.mark.parametrize("topic,fields", _cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_the_node_message_and_the_simulated_record_are_the_same_bytes(topic, fields):
    pytest.importorskip("rclpy")
    from cell_injection.nodes.messages import fill

    type_name = _TYPES[topic]
    msg = fill(_rclpy_type(type_name)(), fields)
    _check_same(msg, type_name, fields)
    # a reused message (the stage node's) takes every field anew
    other = messages.needle_state(T_NS + 10**6, StageSimulator().sample())
    if topic == "needle_state":
        _check_same(fill(msg, other), type_name, other)
        _check_same(fill(msg, fields), type_name, fields)


def _check_same(msg, type_name, fields):
    """
    ``msg`` (an rclpy message) and ``fields`` (the record of a simulated run) agree field by
    field through both serialisations: rclpy's bytes decoded by the log reader's decoder
    (mcap_ros2) are ``fields``; the log writer's bytes decoded by rclpy are ``msg``; both have
    the same length (the padding bytes rclpy leaves are not compared).
    """
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message, serialize_message

    from cell_injection.recording.schemas import ros2msg_schema

    data, written = serialize_message(msg), cdr.encoder(type_name)(fields)
    assert len(data) == len(written)
    assert written == cdr.reference_encoder(type_name)(fields)
    schema = Schema(id=1, name=type_name, encoding="ros2msg",
                    data=ros2msg_schema(type_name).encode())
    decoded = DecoderFactory().decoder_for("cdr", schema)(data)
    assert _same(_as_fields(decoded, fields), fields), (decoded, fields)
    back = deserialize_message(written, type(msg))
    assert _same(_as_fields(back, fields), _as_fields(msg, fields))


# --- the nodes publish what the simulated runner writes ------------------------------------------

def test_the_sensor_node_publishes_the_records_of_a_simulated_run(ros_context):
    """
    For the same needle states, the sensor node's WrenchStamped and SimulationTruth are the
    bytes of the simulated runner's records made by the same step (sense) on a twin cell and chain.
    """
    from rclpy.serialization import deserialize_message, serialize_message
    from sensing_fakes import FakeCellModel

    from cell_injection.nodes import sensor_parameters as sp
    from cell_injection.nodes.messages import fill
    from cell_injection.nodes.sensor_node import SensorNode
    from cell_injection.sensing.simulated_sensor import sense
    from cell_injection_msgs.msg import NeedleState, SimulationTruth
    from geometry_msgs.msg import WrenchStamped

    node = SensorNode(context=ros_context, model_factory=lambda values: FakeCellModel(),
                      cli_args=["--ros-args", "-p", "seed:=11", "-p", "cell_top_z_m:=0.0"])
    try:
        published = []

        def keep(name, kind):        # the node publishes CDR bytes
            return lambda data: published.append((name, deserialize_message(data, kind)))

        node._pub.publish = keep("injection_force", WrenchStamped)
        node._truth_pub.publish = keep("simulation_truth", SimulationTruth)
        twin = sp.build(node._setup.values, lambda values: FakeCellModel())
        stage = StageSimulator(position_m=(0.0, 0.0, 60e-6))
        stage.start_move((0.0, 0.0, -150e-6), velocity_m_s=1e-3, acceleration_m_s2=0.05)
        expected = []
        frame = node._setup.values["frame_id"]
        for k in range(400):
            s = stage.step(1e-3)
            t_ns = simulate.EPOCH_NS + int(round(s.time_s * 1e9))
            # what the node receives: rclpy's bytes of the stage's message
            node._on_needle_states([serialize_message(
                fill(NeedleState(), messages.needle_state(t_ns, s)))])
            r, reading = sense(twin.cell, twin.chain, s.position_m[2], s.velocity_m_s[2],
                               s.acceleration_m_s2[2], s.motion,
                               time_s=t_ns // 10**9 + 1e-9 * (t_ns % 10**9))
            expected += [("injection_force", messages.injection_force(t_ns, reading, frame)),
                         ("simulation_truth", messages.simulation_truth(t_ns, r, reading, frame))]
        assert len(published) == len(expected) == 800
        truth = [f for name, f in expected if name == "simulation_truth"]
        assert any(f["in_contact"] for f in truth) and any(f["true_force_n"] > 0 for f in truth)
        for (name, msg), (want, fields) in zip(published, expected):
            assert name == want
            _check_same(msg, _TYPES[name], fields)
    finally:
        node.close()
        node.destroy_node()


def test_the_stage_node_publishes_the_needle_state_record_of_its_sample(ros_context):
    from rclpy.serialization import deserialize_message

    from cell_injection.nodes.stage_node import StageNode
    from cell_injection_msgs.msg import NeedleState

    from rclpy.parameter import Parameter

    # a timer never run (the node is not spun): only the test publishes
    node = StageNode(context=ros_context,
                     parameter_overrides=[Parameter("publish_mode", value="timer")])
    try:
        published = []
        node._state_pub.publish = lambda data: published.append(deserialize_message(
            data, NeedleState))
        samples = []                 # the stage samples the node publishes, in order
        publish_sample = node._publish_sample
        node._publish_sample = lambda s, frame_id: (samples.append(s),
                                                    publish_sample(s, frame_id))
        with node._lock:
            node._sim.start_move((1e-3, 2e-3, 3e-3), velocity_m_s=1e-3)
        for _ in range(5):
            node._publish_state()
            time.sleep(0.003)
        assert len(published) == len(samples) >= 5
        for msg, sample in zip(published, samples):
            fields = messages.needle_state(int(round(sample.time_s * 1e9)), sample,
                                           node._values["frame_id"])
            _check_same(msg, _TYPES["needle_state"], fields)
    finally:
        node.close()
        node.destroy_node()


# --- the command pump, answered at once or later ----------------------------------------------

class _LaterStage(simulate._SimulatedStage):
    """The simulated stage answering as the action does: after the pump has moved on."""

    def __init__(self, stage):
        super().__init__(stage)
        self.answers = []
        self.sent = []

    def stop(self, reason):
        self.sent.append(("stop", reason))
        self.stage.stop()
        self.move_id = None
        self.answers.append(lambda: self.pump.stop_answered())
        return False

    def move(self, cmd):
        self.sent.append(("move", cmd))
        real = self.pump
        answers = []

        class Later:
            def __getattr__(self, name):
                return lambda *a: answers.append(lambda: getattr(real, name)(*a))

        self.pump = Later()
        try:
            super().move(cmd)
        finally:
            self.pump = real
        self.answers += answers

    def deliver(self):
        while self.answers:
            self.answers.pop(0)()


class _AtOnceStage(simulate._SimulatedStage):
    def __init__(self, stage):
        super().__init__(stage)
        self.sent = []

    def stop(self, reason):
        self.sent.append(("stop", reason))
        return super().stop(reason)

    def move(self, cmd):
        self.sent.append(("move", cmd))
        super().move(cmd)


def _run(monkeypatch, port_class, **kwargs):
    from supervision_fakes import fake_cell

    ports = []

    def make(stage):
        ports.append(port_class(stage))
        return ports[-1]

    monkeypatch.setattr(simulate, "_SimulatedStage", make)
    real_step = simulate._Run.step

    def step(self, dt):
        real_step(self, dt)
        if hasattr(self.port, "deliver"):
            self.port.deliver()             # the answers arrive before the next sample

    monkeypatch.setattr(simulate._Run, "step", step)
    real_start = simulate._Run.start

    def start(self):
        real_start(self)
        if hasattr(self.port, "deliver"):
            self.port.deliver()

    monkeypatch.setattr(simulate._Run, "start", start)
    run = simulate.simulate_injection(cell=fake_cell(), seed=5, max_duration_s=8.0, **kwargs)
    monkeypatch.undo()
    return run, ports[0].sent


@pytest.mark.parametrize("case", [dict(pierce_velocity_m_s=1e-3),
                                  dict(pierce_acceleration_m_s2=5e-3),
                                  dict(pierce_velocity_m_s=1e-3, force_dropout_s=1.0)],
                         ids=["velocity", "acceleration", "force lost"])
def test_the_pump_gives_the_same_commands_answered_at_once_or_later(monkeypatch, case):
    at_once, sent_at_once = _run(monkeypatch, _AtOnceStage, **case)
    later, sent_later = _run(monkeypatch, _LaterStage, **case)
    assert sent_at_once == sent_later
    assert [m for m in sent_at_once if m[0] == "move"], "the run sent no move"
    assert at_once.transitions == later.transitions
    assert at_once.events == later.events
    assert at_once.final_phase is later.final_phase
    if "force_dropout_s" in case:
        assert at_once.final_phase is Phase.ABORTED and any(m[0] == "stop" for m in sent_later)
    else:
        assert at_once.final_phase is Phase.DONE


def test_a_stop_holds_the_commands_behind_it_until_it_is_answered():
    from cell_injection.supervision.commands import CommandPump
    from cell_injection.supervision.state_machine import MoveCommand, StopCommand

    sent = []

    class Stage:
        def stop(self, reason):
            sent.append(reason)
            return False

        def move(self, cmd):
            sent.append(cmd.move_id)

    class Supervisor:
        def on_move_accepted(self, t, move_id):
            return [StopCommand("answer")] if move_id == 1 else []

    pump = CommandPump(Supervisor(), Stage())
    move = MoveCommand(1, "pierce", 1, (0.0, 0.0, 0.0), 1e-3, 0.0)
    pump.execute([StopCommand("first"), move, MoveCommand(2, "retract", 1, (0, 0, 1e-3), 1e-3,
                                                          0.0)])
    assert sent == ["first"] and not pump.idle
    pump.stop_answered()
    assert sent == ["first", 1, 2] and pump.idle
    pump.accepted(0.1, 1)                   # the answer's commands run next
    assert sent == ["first", 1, 2, "answer"] and not pump.idle


def test_a_rejection_is_paired_with_its_reason_before_or_after_it():
    from cell_injection.supervision import commands

    got = []

    class Supervisor:
        def on_move_rejected(self, t, move_id, reason):
            got.append((t, move_id, reason))
            return []

    pump = commands.CommandPump(Supervisor(), None)
    pump.rejection_reason(1.0, "target below the dish")
    pump.goal_rejected(1.1, 3)                                   # reason came first
    pump.goal_rejected(5.0, 4)
    pump.rejection_reason(5.05, "too fast")                      # reason came after
    pump.goal_rejected(9.0, 5)
    pump.tick(9.0 + commands.REJECTION_REASON_WAIT_S / 2)        # still waiting
    pump.tick(9.0 + 2 * commands.REJECTION_REASON_WAIT_S)        # no reason ever came
    assert got == [(1.1, 3, "target below the dish"), (5.05, 4, "too fast"),
                   (9.0 + 2 * commands.REJECTION_REASON_WAIT_S, 5, commands.NO_REASON)]
    pump.goal_rejected(20.0, 6)              # an old reason is not this rejection's
    assert len(got) == 3
