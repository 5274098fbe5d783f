"""
Simulated-time injection: stage, cell, sensor chain and supervisor coupled at a fixed step.

One call of :func:`simulate_injection` runs a whole injection without ROS, deterministically for
a given seed, in a fraction of the real time.  It runs the logic the nodes run, without their
message passing: each step (1 kHz by default)

1. advances the stage (:class:`cell_injection.motion.StageSimulator`, exact kinematics: what the
   stage node advances on its clock);
2. gives the supervisor the needle state (encoder position, velocity, acceleration);
3. presses the simulated cell with the true tip position and runs its true force through the
   PVDF chain (:func:`cell_injection.sensing.simulated_sensor.sense`, what the sensor node runs
   for every needle state);
4. gives the supervisor the measured force, and executes its commands on the stage through the
   supervisor node's :class:`~cell_injection.supervision.commands.CommandPump`, the stage
   answering at once (a move the stage refuses is answered as rejected, as the stage node does).

The run returns every signal as arrays (:class:`SimulatedInjection`) and can write the same MCAP
log the supervisor node writes: the topics of :data:`cell_injection.topics.RECORDED`
(``/needle_state``, ``/injection_force`` as geometry_msgs/WrenchStamped, ``/simulation_truth``,
``/supervisor_status``, ``/puncture_estimate``) with the same types and the same fields (the dicts
of :mod:`cell_injection.messages`, from which the nodes fill their messages), and the parameters
of every node as the supervisor records them (``supervisor``, ``stage``, ``sensor``, ``model``).
Faults for the reliability tests: the force signal can stop at a given time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from .. import messages, topics
from ..errors import ParameterError
from ..sensing.simulated_sensor import sense
from ..validation import finite, positive
from .commands import CommandPump
from .live_feed import ESTIMATED_PHASES
from .parameters import NODE_TABLE, SupervisorParameters
from .run_log import extra_metadata_json
from .state_machine import InjectionSupervisor, Phase


#: how long the simulated sensor runs (unlogged, no load) before the injection starts [s]
SENSOR_WARMUP_S = 0.5

#: start of the simulated clock in the log (2023-11-14T22:13:20Z), so stamps look like ROS time
EPOCH_NS = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class SimulatedInjection:
    """Every signal of one simulated injection, one entry per step (SI units)."""

    time_s: np.ndarray
    tip_z_m: np.ndarray              # encoder reading (what the supervisor and the log see)
    true_tip_z_m: np.ndarray
    velocity_m_s: np.ndarray         # z component (negative while piercing)
    acceleration_m_s2: np.ndarray
    motion: np.ndarray
    true_force_N: np.ndarray
    force_N: np.ndarray              # calibrated sensor output
    voltage_V: np.ndarray            # raw amplifier output
    filtered_voltage_V: np.ndarray
    deformation_m: np.ndarray
    c1_Pa: np.ndarray
    max_stress_Pa: np.ndarray
    in_contact: np.ndarray
    punctured: np.ndarray
    force_delivered: np.ndarray      # False where the force sample was lost (fault injection)
    phase: np.ndarray                # supervisor phase after the step
    transitions: tuple
    events: tuple
    status: object                   # final SupervisorStatus
    metadata: dict
    log_path: Optional[str] = None
    timed_out: bool = False
    #: the live estimates, (time [s], LiveEstimate), if the run estimated (simulate_injection)
    estimates: tuple = ()

    @property
    def final_phase(self) -> Phase:
        return self.status.phase

    @property
    def true_contact_index(self) -> Optional[int]:
        idx = np.flatnonzero(self.in_contact)
        return int(idx[0]) if idx.size else None

    @property
    def true_puncture_index(self) -> Optional[int]:
        """First step at which the membrane is broken."""
        idx = np.flatnonzero(self.punctured)
        return int(idx[0]) if idx.size else None

    @property
    def true_puncture_deformation_m(self) -> float:
        """Deformation at the last step before the membrane broke (NaN if it never did)."""
        i = self.true_puncture_index
        return float(self.deformation_m[i - 1]) if i else math.nan

    @property
    def true_puncture_force_N(self) -> float:
        i = self.true_puncture_index
        return float(self.true_force_N[i - 1]) if i else math.nan

    def transition_time_s(self, phase: Phase) -> float:
        for tr in self.transitions:
            if tr.to_phase is phase:
                return tr.time_s
        return math.nan


#: the per-step arrays of SimulatedInjection, in the order the loop records them
_COLUMNS = ("time_s", "tip_z_m", "true_tip_z_m", "velocity_m_s", "acceleration_m_s2", "motion",
            "true_force_N", "force_N", "voltage_V", "filtered_voltage_V", "deformation_m", "c1_Pa",
            "max_stress_Pa", "in_contact", "punctured", "force_delivered", "phase")


#: the supervisor node's default estimate_rate_Hz
_NODE_ESTIMATE_RATE_HZ = NODE_TABLE.defaults()["estimate_rate_Hz"]


def simulate_injection(*, model=None, cell=None, pierce_velocity_m_s: Optional[float] = None,
                       pierce_acceleration_m_s2: Optional[float] = None, supervisor=None,
                       sensor=None, stage_limits=None, cell_top_z_m: float = 0.0,
                       start_z_m: float = 2e-3, critical_stress_Pa: Optional[float] = None,
                       seed: int = 0, rate_Hz: float = 1000.0, max_duration_s: float = 30.0,
                       status_period_s: float = 0.1, tail_s: float = 0.05,
                       force_dropout_s: Optional[float] = None, log_path=None,
                       extra_metadata: Optional[dict] = None,
                       model_record: Optional[dict] = None,
                       estimate_rate_Hz: Optional[float] = None) -> SimulatedInjection:
    """
    Run one injection in simulated time.

    - ``model``: a :class:`cell_injection.mechanics.CellModel` (default: the zebrafish preset);
      ``cell``: a ready ``SimulatedCell`` instead (then ``model`` and ``critical_stress_Pa`` are
      not used).
    - ``pierce_velocity_m_s`` / ``pierce_acceleration_m_s2``: the pierce (the paper's two modes;
      give at most one; default: the supervisor parameters' mode), the supervisor's parameters of
      the same names.
    - ``supervisor``: a SupervisorParameters or a dict of overrides; ``expected_cell_top_z_m``
      defaults to ``cell_top_z_m``.
    - ``sensor``: a SensorParameters (its seed is replaced by ``seed``); ``stage_limits``: a
      motion.StageLimits.
    - ``force_dropout_s``: from this time on no force sample reaches the supervisor (fault).
    - ``log_path``: write the log there, a rosbag2 bag folder (it must not exist;
      its parent must), with the metadata records the supervisor node
      writes (:mod:`cell_injection.supervision.log_records`): ``supervisor``, ``stage``,
      ``sensor`` (the simulated cell: the truth) and ``model`` (the model the lab runs; default:
      the simulated cell's own, ``model_record``: other model-node values), plus
      ``extra_metadata`` records (as the node's ``extra_metadata_json``).
    - ``estimate_rate_Hz``: run the live estimate of the puncture as the supervisor node does
      (:mod:`.live_feed`, one estimate per 1 / rate of the samples' time, logged on
      ``/puncture_estimate``, given to the supervisor for its ``early_stop``); default: the
      supervisor node's rate when a log is written or the early stop is on, none otherwise.
    """
    from ..motion import StageSimulator

    dt = 1.0 / positive("rate_Hz", rate_Hz, "Hz")
    positive("max_duration_s", max_duration_s, "s")
    positive("status_period_s", status_period_s, "s")
    cell_top_z_m = finite("cell_top_z_m", cell_top_z_m, "m")
    start_z_m = finite("start_z_m", start_z_m, "m")
    if start_z_m <= cell_top_z_m:
        raise ParameterError(
            "start_z_m",
            start_z_m,
            "m",
            f"the needle must start above the cell top cell_top_z_m = {cell_top_z_m:g} m",
        )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError("seed", seed, "", "must be a non-negative integer")
    if force_dropout_s is not None:
        force_dropout_s = finite("force_dropout_s", force_dropout_s, "s")

    sup_params = _supervisor_parameters(supervisor, cell_top_z_m, pierce_velocity_m_s,
                                        pierce_acceleration_m_s2)
    if cell is None:
        cell = _simulated_cell(model, cell_top_z_m, critical_stress_Pa)
    sensor, chain = _warm_sensor(sensor, int(seed), dt)
    stage = StageSimulator(stage_limits, position_m=(0.0, 0.0, start_z_m))
    if estimate_rate_Hz is None:
        wanted = log_path is not None or sup_params.early_stop
        estimate_rate_Hz = _NODE_ESTIMATE_RATE_HZ if wanted else 0.0
    feed = _live_feed(estimate_rate_Hz, cell, sensor, sup_params)
    metadata = _metadata(cell, sensor, stage, sup_params, 1.0 / dt, start_z_m, model_record,
                         log_path, extra_metadata)
    writer = None
    if log_path is not None:
        from ..recording.bag import BagWriter
        writer = BagWriter(Path(log_path), metadata)

    run = _Run(stage, cell, chain, InjectionSupervisor(sup_params), feed, writer,
               status_period_s, force_dropout_s)
    timed_out = True
    try:
        run.start()
        for _ in range(int(math.ceil(max_duration_s / dt))):
            run.step(dt)
            if run.ended(tail_s):
                timed_out = False
                break
    finally:
        run.close()

    sm = run.sm
    columns = list(zip(*run.rows)) if run.rows else [()] * len(_COLUMNS)
    arrays = {k: np.asarray(v) for k, v in zip(_COLUMNS, columns)}
    return SimulatedInjection(**arrays, transitions=tuple(sm.transitions), events=tuple(sm.events),
                              status=sm.status(), metadata=metadata,
                              log_path=str(log_path) if log_path is not None else None,
                              timed_out=timed_out, estimates=tuple(run.estimates))


def _supervisor_parameters(supervisor, cell_top_z_m, pierce_velocity_m_s,
                           pierce_acceleration_m_s2):
    """The supervisor's parameters: given, or overrides of the defaults, and the pierce mode."""
    if supervisor is None:
        supervisor = {}
    if isinstance(supervisor, SupervisorParameters):
        sup_params = supervisor
    else:
        overrides = dict(supervisor)
        overrides.setdefault("expected_cell_top_z_m", cell_top_z_m)
        sup_params = SupervisorParameters(**overrides)
    if pierce_velocity_m_s is not None and pierce_acceleration_m_s2 is not None:
        raise ParameterError("pierce_acceleration_m_s2", pierce_acceleration_m_s2, "m/s^2",
                             "give either pierce_velocity_m_s or pierce_acceleration_m_s2, "
                             "not both")
    if pierce_velocity_m_s is not None:
        v = positive("pierce_velocity_m_s", pierce_velocity_m_s, "m/s")
        sup_params = sup_params.replace(pierce_mode="velocity", pierce_velocity_m_s=v)
    if pierce_acceleration_m_s2 is not None:
        a = positive("pierce_acceleration_m_s2", pierce_acceleration_m_s2, "m/s^2")
        sup_params = sup_params.replace(pierce_mode="acceleration", pierce_acceleration_m_s2=a)
    return sup_params


def _simulated_cell(model, cell_top_z_m, critical_stress_Pa):
    """The simulated cell of ``model`` (default: the zebrafish preset)."""
    from ..sensing.cell_contact import SimulatedCell
    if model is None:
        from ..mechanics import CellModel
        model = CellModel.preset("zebrafish")
    kw = {} if critical_stress_Pa is None else {"critical_stress_Pa": critical_stress_Pa}
    return SimulatedCell(model, cell_top_z_m=cell_top_z_m, **kw)


def _warm_sensor(sensor, seed: int, dt: float):
    """
    The sensor's parameters (with the run's seed) and its chain in steady state: the sensor of a
    rig runs long before an injection starts, so its filters have settled (noise at its full
    level) when the supervisor learns the baseline.
    """
    from ..sensing import SensorChain, SensorParameters

    sensor = SensorParameters() if sensor is None else sensor
    if not isinstance(sensor, SensorParameters):
        raise ParameterError("sensor", sensor, "", "must be a SensorParameters")
    sensor = _with_seed(sensor, seed, 1.0 / dt)
    chain = SensorChain(sensor)
    for _ in range(int(round(SENSOR_WARMUP_S / dt))):
        chain.step(0.0)
    return sensor, chain


def _live_feed(estimate_rate_Hz, cell, sensor, sup_params):
    """The live estimate's feed, as the supervisor node runs it (None for a rate of 0)."""
    if not estimate_rate_Hz > 0:
        return None
    from .live_feed import LiveFeed, rig_estimator
    try:
        estimator = rig_estimator(cell.model, cell, sensor, sup_params)
    except AttributeError:               # a stand-in model without a master curve
        estimator = None
    return LiveFeed(1.0 / positive("estimate_rate_Hz", estimate_rate_Hz, "Hz"), estimator)


class _SimulatedStage:
    """
    A StageSimulator as the command pump's stage: every answer at once; a move the stage
    refuses is answered as rejected (as the stage node does), and a move ends when the stage is
    at rest at the end of the plan the supervisor asked for.
    """

    def __init__(self, stage):
        self.stage = stage
        self.pump = None
        self.move_id = None           # the supervisor's id of the move being executed

    def stop(self, _reason) -> bool:
        self.stage.stop()
        self.move_id = None
        return True

    def move(self, cmd):
        from ..motion import MoveRejected

        t = self.stage.time_s
        try:
            self.stage.start_move(cmd.target_m, int(cmd.profile), cmd.velocity_m_s,
                                  cmd.acceleration_m_s2, cmd.stop_at_target,
                                  trajectory=cmd.trajectory)
        except MoveRejected as exc:
            self.pump.rejected(t, cmd.move_id, str(exc))
            return
        self.move_id = cmd.move_id
        self.pump.accepted(t, cmd.move_id)

    def finished_move(self) -> Optional[int]:
        """The supervisor's id of the move that has just ended (None: none did)."""
        if self.move_id is None or self.stage.moving:
            return None
        move_id, self.move_id = self.move_id, None
        return move_id


class _Run:
    """The coupled parts of one simulated injection, stepped at a fixed rate."""

    def __init__(self, stage, cell, chain, sm, feed, writer, status_period_s, force_dropout_s):
        self.stage, self.cell, self.chain, self.sm = stage, cell, chain, sm
        self.feed, self.writer = feed, writer
        self.status_period_s, self.force_dropout_s = status_period_s, force_dropout_s
        self.port = _SimulatedStage(stage)
        self.pump = CommandPump(sm, self.port)
        self.port.pump = self.pump
        self.rows = []               # one tuple of the _COLUMNS per step
        self.estimates = []          # (time [s], LiveEstimate)
        self._n_transitions = 0
        self._next_status_s = 0.0
        self._end_s = None

    def start(self):
        """The supervisor sees the needle at rest and starts the run at t = 0."""
        sample = self.stage.sample()
        self.sm.on_needle_state(0.0, sample.position_m[2], sample.velocity_m_s[2],
                                sample.acceleration_m_s2[2], x_m=sample.position_m[0],
                                y_m=sample.position_m[1])
        self.pump.execute(self.sm.start(0.0))

    def step(self, dt):
        """One step: stage, supervisor, cell and sensor, the commands, the estimate, the log."""
        sm, sample = self.sm, self.stage.step(dt)
        t = sample.time_s
        t_ns = EPOCH_NS + int(round(t * 1e9))
        vz, az = sample.velocity_m_s[2], sample.acceleration_m_s2[2]
        cmds = sm.on_needle_state(t, sample.position_m[2], vz, az, x_m=sample.position_m[0],
                                  y_m=sample.position_m[1], motion=int(sample.motion))
        finished = self.port.finished_move()
        if finished is not None:
            cmds += sm.on_move_finished(t, finished, True, "target reached")
        response, reading = sense(self.cell, self.chain, sample.true_position_m[2], vz, az,
                                  sample.motion)
        delivered = self.force_dropout_s is None or t < self.force_dropout_s
        cmds += sm.on_force(t, reading.force_N) if delivered else sm.tick(t)
        self.pump.execute(cmds)
        if self.feed is not None:
            self._estimate(t, t_ns, sample, reading, delivered)
        if self.writer is not None:
            self._log_step(t, t_ns, sample, response, reading, delivered)
        self._n_transitions = len(sm.transitions)
        self.rows.append((t, sample.position_m[2], sample.true_position_m[2], vz, az,
                          int(sample.motion), response.true_force_N, reading.force_N,
                          reading.raw_voltage_V, reading.filtered_voltage_V,
                          response.deformation_m, response.c1_Pa, response.max_stress_Pa,
                          bool(response.in_contact), bool(response.punctured), delivered,
                          int(sm.phase)))

    def _estimate(self, t, t_ns, sample, reading, delivered):
        """The live estimate: the sample pushed, each finished block estimated, used, logged."""
        if delivered and self.sm.phase in ESTIMATED_PHASES:
            self.feed.push(t_ns, sample.position_m[2], sample.velocity_m_s[2],
                           sample.acceleration_m_s2[2], reading.force_N, int(sample.motion))
        for stamp_ns, estimate in self.feed.update():
            self.estimates.append(((stamp_ns - EPOCH_NS) * 1e-9, estimate))
            if estimate.ok:
                self.pump.execute(self.sm.on_estimate(t, estimate.puncture_position_m,
                                                      *estimate.puncture_position_ci95_m))
            if self.writer is not None:
                self._log(topics.PUNCTURE_ESTIMATE,
                          messages.puncture_estimate(stamp_ns, estimate), t_ns)

    def _log(self, topic, fields, t_ns):
        self.writer.write(topic.log_name, topic.type_name, fields, t_ns)

    def _log_step(self, t, t_ns, sample, response, reading, delivered):
        """The step's messages, as the nodes publish them; a status per phase change and period."""
        self._log(topics.NEEDLE_STATE, messages.needle_state(t_ns, sample), t_ns)
        if delivered:
            self._log(topics.INJECTION_FORCE, messages.injection_force(t_ns, reading), t_ns)
            self._log(topics.SIMULATION_TRUTH, messages.simulation_truth(t_ns, response, reading),
                      t_ns)
        sm = self.sm
        if len(sm.transitions) > self._n_transitions or t >= self._next_status_s:
            status = sm.status()
            for tr in sm.transitions[self._n_transitions:]:
                self._log(topics.SUPERVISOR_STATUS, messages.supervisor_status(t_ns, status, tr),
                          t_ns)
                self._next_status_s = t + self.status_period_s
            if t >= self._next_status_s:
                self._log(topics.SUPERVISOR_STATUS, messages.supervisor_status(t_ns, status), t_ns)
                self._next_status_s = t + self.status_period_s

    def ended(self, tail_s) -> bool:
        """The run ends ``tail_s`` after the supervisor is done and the stage rests."""
        if self.sm.finished and not self.stage.moving:
            if self._end_s is None:
                self._end_s = self.stage.time_s
            return self.stage.time_s - self._end_s >= tail_s
        self._end_s = None
        return False

    def close(self):
        """The log closed, with the last status of a run that did not finish."""
        if self.writer is None:
            return
        if not self.sm.finished:
            t_ns = EPOCH_NS + int(round(self.stage.time_s * 1e9))
            self._log(topics.SUPERVISOR_STATUS,
                      messages.supervisor_status(t_ns, self.sm.status()), t_ns)
        self.writer.close()


def _with_seed(sensor, seed: int, rate_Hz: float):
    from dataclasses import replace

    if abs(sensor.sample_rate_Hz - rate_Hz) > 1e-9 * rate_Hz:
        raise ParameterError("sensor.sample_rate_Hz", sensor.sample_rate_Hz, "Hz",
                             f"must equal the simulation rate rate_Hz = {rate_Hz:g} Hz")
    return replace(sensor, seed=seed)


def _metadata(cell, sensor, stage, sup_params, rate_Hz, start_z_m, model_record=None,
              log_path=None, extra=None) -> dict:
    """The log's metadata records, as the supervisor node writes them (see log_records)."""
    from . import log_records as lr

    own = lr.model_values(cell.model)
    if model_record is None:       # the lab's model node runs the simulated cell's own model
        model_vals = {**own, "cell_top_z_m": cell.cell_top_z_m,
                      "critical_stress_Pa": cell.critical_stress_Pa}
    else:
        model_vals = dict(model_record)
    node = {"autostart": True, "extra_metadata_json": extra_metadata_json(extra)}
    if log_path is not None:
        node.update(log_dir=str(Path(log_path).parent), log_name=Path(log_path).name)
    return lr.log_records(
        supervisor=lr.supervisor_values(sup_params, **node),
        stage=lr.stage_values(stage.limits, start_z_m, rate_Hz),
        sensor=lr.sensor_values(own, cell, sensor), model=model_vals, extra=extra)


def simulate_campaign(log_dir, velocities_mm_s=(), accelerations_mm_s2=(), *, seed: int = 0,
                      **kwargs) -> list:
    """
    One logged injection per pierce velocity and per pierce acceleration (a synthetic campaign).

    The bags are named ``v<V>mm_s`` and ``a<A>mm_s2`` in ``log_dir``; run ``i`` uses the
    sensor seed ``seed + i``.  ``kwargs`` go to :func:`simulate_injection` (a ``cell`` given there
    is reset before each run).
    """
    folder = Path(log_dir)
    if not folder.is_dir():
        raise ParameterError("log_dir", str(log_dir), "", "must be an existing directory")
    runs = []
    plan = [("pierce_velocity_m_s", 1e-3 * v, f"v{v:g}mm_s") for v in velocities_mm_s]
    plan += [("pierce_acceleration_m_s2", 1e-3 * a, f"a{a:g}mm_s2") for a in accelerations_mm_s2]
    for i, (key, value, name) in enumerate(plan):
        cell = kwargs.get("cell")
        if cell is not None:
            cell.reset()
        runs.append(
            simulate_injection(**{key: value}, seed=seed + i, log_path=folder / name, **kwargs)
        )
    return runs
