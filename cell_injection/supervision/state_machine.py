"""
The injection supervisor as a plain state machine: approach, contact, pierce, puncture, retract.

Inputs are plain numbers (time, needle z, force samples, the stage's answers to moves); outputs
are plain commands (:class:`MoveCommand`, :class:`StopCommand`).  Nothing here knows about ROS
or about the cell model: the same object runs inside the simulated-time runner and behind the
supervisor node.

Sequence (stage frame: the needle pierces towards -z): the paper's protocol (Section 5.1, Fig. 9),
one constant motion through approach and pierce; contact B and puncture C are found from the
force record afterwards (the analysis), the online detections here are status events and safety
checks that never change the motion.

- ``approach``: a fast trapezoidal move to ``standoff_m`` above the expected cell top (ending at
  rest), then the one pierce move from there: constant velocity (a short ramp at
  ``pierce_ramp_acceleration_m_s2`` that must end above the cell, then ``pierce_velocity_m_s``)
  or constant acceleration from rest (``pierce_acceleration_m_s2``, up to the speed cap), down to
  at most ``search_depth_m + max_pierce_depth_m`` below the expected top.  The force baseline and
  its noise are estimated from the samples of the fast approach (topped up at the start of the
  pierce move if there are fewer than ``baseline_min_samples``), then frozen.
- ``contact``: the force rose above the baseline by ``contact_k_sigma`` noise deviations (at least
  ``contact_force_floor_N``) for ``contact_samples`` consecutive samples: a status event, followed
  at once by ``pierce`` (the same move goes on).
- ``punctured``: the force above the baseline fell below ``puncture_drop_fraction`` of its running
  peak (a peak above the contact threshold), by more than ``puncture_drop_k_sigma`` noise
  deviations, for ``puncture_samples`` samples (the membrane broke, the force collapses); also
  when the membrane breaks before the online contact fired.  The needle is stopped and a retract
  is sent; ``retract`` once accepted, ``done`` once it completes.  With ``early_stop`` the pierce
  also ends as soon as the live estimate (:meth:`InjectionSupervisor.on_estimate`: the predicted
  puncture position and its interval) gives the tip a probability of at least
  ``early_stop_probability`` of having passed the puncture while the force has fallen
  ``early_stop_drop_k_sigma`` noise deviations from its running peak: the stop comes before the
  full drop that the filtered force needs to confirm alone.
- The run's label: over the whole contact interval (every needle state of the pierce move from
  ``contact_window_k_sigma`` x ``cell_top_std_m`` above the expected cell top, where the cell may
  first be touched, down to the puncture) the motion must be what the run is labelled (constant
  velocity within ``label_tolerance`` of the commanded, or the commanded constant acceleration).
  Checked when the puncture is detected; otherwise the run ends ``aborted`` with the reason.
- ``aborted``: any safety condition (needle state or force signal lost, force above
  ``max_force_N``, a move rejected or failed by the stage, no answer from the stage, no online
  contact within ``search_depth_m`` below the expected top, pierce overrun
  ``max_pierce_depth_m`` below the online contact, a motion not as labelled).  The needle is
  stopped and retracted to the safe height.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import List, Optional, Tuple, Union

from ..analysis.live import passed_probability
from ..errors import ParameterError
from ..motion.profiles import Motion, Profile, along_injection
from ..validation import finite
from .parameters import SupervisorParameters


class Phase(enum.IntEnum):
    """Values of SupervisorStatus.PHASE_* (msg_defs/msg/SupervisorStatus.msg)."""

    IDLE = 0
    APPROACH = 1
    CONTACT = 2
    PIERCE = 3
    PUNCTURED = 4
    RETRACT = 5
    DONE = 6
    ABORTED = 7

    @property
    def label(self) -> str:
        return self.name.lower()


# : Phases in which the needle is heading for, or is inside, the cell: watched by every safety
# check.
NEAR_CELL = frozenset({Phase.APPROACH, Phase.CONTACT, Phase.PIERCE, Phase.PUNCTURED})
#: the phases in which the run drives the needle towards the cell (inputs must be fresh)
ACTIVE = frozenset({Phase.APPROACH, Phase.CONTACT, Phase.PIERCE})
TERMINAL = frozenset({Phase.DONE, Phase.ABORTED})


@dataclass(frozen=True)
class MoveCommand:
    """Ask the stage for one move (the fields of a MoveStage goal)."""

    move_id: int
    purpose: str                 # "approach_fast", "pierce", "retract"
    profile: Profile
    target_m: Tuple[float, float, float]
    velocity_m_s: float
    acceleration_m_s2: float
    stop_at_target: bool = True


@dataclass(frozen=True)
class StopCommand:
    """Stop the stage at once (the stage's ``~/stop`` service)."""

    reason: str


Command = Union[MoveCommand, StopCommand]


@dataclass(frozen=True)
class Transition:
    time_s: float
    from_phase: Phase
    to_phase: Phase
    reason: str


@dataclass(frozen=True)
class Event:
    """Something worth logging that is not a phase change (a move finished, a late answer...)."""

    time_s: float
    phase: Phase
    message: str


@dataclass(frozen=True)
class SupervisorStatus:
    """The fields of SupervisorStatus.msg (plus the baseline estimate)."""

    time_s: float
    phase: Phase
    reason: str
    contact_position_m: float
    puncture_position_m: float
    puncture_force_N: float
    peak_force_N: float
    baseline_force_N: float
    noise_force_N: float

    @property
    def phase_name(self) -> str:
        return self.phase.label


class _RunningStats:
    """Welford's running mean and variance (one pass, no cancellation)."""

    def __init__(self):
        self.n, self.mean, self._m2 = 0, 0.0, 0.0

    def add(self, x: float):
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self._m2 += d * (x - self.mean)

    @property
    def std(self) -> float:
        return math.sqrt(self._m2 / (self.n - 1)) if self.n > 1 else 0.0


class InjectionSupervisor:
    """Drive one injection.  Every ``on_*`` method returns the commands to execute, in order."""

    def __init__(self, parameters: Optional[SupervisorParameters] = None, **overrides):
        if parameters is None:
            parameters = SupervisorParameters(**overrides)
        elif overrides:
            parameters = parameters.replace(**overrides)
        self.p = parameters
        self.phase = Phase.IDLE
        self.reason = ""
        self.transitions: List[Transition] = []
        self.events: List[Event] = []
        self._time = -math.inf
        self._move_seq = 0
        self._active: Optional[MoveCommand] = None
        self._active_accepted = False
        self._active_sent_s = 0.0
        self._needle: Optional[Tuple[float, float, float]] = None   # x, y, z [m]
        self._force_z = math.nan             # needle z of the latest force sample [m]
        self._last_force_s = -math.inf
        self._last_needle_s = -math.inf
        self._baseline = _RunningStats()
        self._streak = 0
        self._streak_z = math.nan
        self._peak_rel = -math.inf           # running peak of force - baseline since contact [N]
        self._peak_z = math.nan
        self._drop_streak = 0
        self._predicted = None               # latest live estimate: puncture z and its interval
        self.contact_position_m = math.nan
        self.contact_time_s = math.nan
        self.puncture_position_m = math.nan  # needle z at the force peak that preceded the drop
        self.puncture_force_N = math.nan     # force at that peak
        self.puncture_time_s = math.nan      # when the drop was detected
        self.peak_force_N = 0.0
        self.safe_retract_complete = False
        self._pierce_started = False
        self._label_fault: Optional[Tuple[float, str]] = None   # (z, what) of the first mismatch

    # ------------------------------------------------------------------ state queries
    @property
    def baseline_force_N(self) -> float:
        return self._baseline.mean if self._baseline.n else math.nan

    @property
    def noise_force_N(self) -> float:
        return self._baseline.std if self._baseline.n > 1 else math.nan

    @property
    def contact_threshold_N(self) -> float:
        """
        Force above which a sample counts towards contact (NaN until the baseline is trusted).
        """
        if self._baseline.n < self.p.baseline_min_samples:
            return math.nan
        return self._baseline.mean + max(self.p.contact_k_sigma * self._baseline.std,
                                         self.p.contact_force_floor_N)

    @property
    def active_move(self) -> Optional[MoveCommand]:
        return self._active

    @property
    def finished(self) -> bool:
        return self.phase in TERMINAL

    def status(self) -> SupervisorStatus:
        return SupervisorStatus(time_s=self._time, phase=self.phase, reason=self.reason,
                                contact_position_m=self.contact_position_m,
                                puncture_position_m=self.puncture_position_m,
                                puncture_force_N=self.puncture_force_N,
                                peak_force_N=self.peak_force_N,
                                baseline_force_N=self.baseline_force_N,
                                noise_force_N=self.noise_force_N)

    # ------------------------------------------------------------------ inputs
    def start(self, time_s: float) -> List[Command]:
        """Begin the run.  Only valid in ``idle``; raises RuntimeError otherwise."""
        t = self._clock(time_s)
        if self.phase is not Phase.IDLE:
            raise RuntimeError(f"cannot start: supervisor is {self.phase.label}, not idle")
        self._last_force_s = t       # the force timeout counts from the start
        if self._needle is None:
            return self._abort(t, "no needle state received before start")
        self._enter(t, Phase.APPROACH, "start")
        z = self._needle[2]
        standoff_z = self.p.expected_cell_top_z_m + self.p.standoff_m
        if z > standoff_z:
            return [self._move(t, "approach_fast", Profile.TRAPEZOID, standoff_z,
                               self.p.approach_velocity_m_s, self.p.approach_acceleration_m_s2)]
        self._event(t, "needle already below the standoff height: the pierce starts here")
        return self._pierce_move(t)

    def on_needle_state(self, time_s: float, z_m: float, vz_m_s: float = 0.0,
                        az_m_s2: float = 0.0, x_m: float = 0.0, y_m: float = 0.0,
                        motion: Optional[int] = None,
                        sample_time_s: Optional[float] = None) -> List[Command]:
        """
        One needle state; ``motion``: the stage's motion code (NeedleState.MOTION_*), if known
        (the run's label is then checked against it too); ``sample_time_s``: when the stage took
        it (its header stamp, on this clock), if known: a run aborts on a state older than
        ``max_input_age_s``.
        """
        t = self._clock(time_s)
        self._needle = (finite("x_m", x_m, "m"), finite("y_m", y_m, "m"), finite("z_m", z_m, "m"))
        self._last_needle_s = t
        vz = finite("vz_m_s", vz_m_s, "m/s")
        az = finite("az_m_s2", az_m_s2, "m/s^2")
        cmds = self._check_timeouts(t) or self._check_age(t, sample_time_s, "needle state")
        if cmds or self.phase not in (Phase.APPROACH, Phase.CONTACT, Phase.PIERCE):
            return cmds
        if not self._piercing():
            return []
        self._check_label(self._needle[2], along_injection(vz), along_injection(az), motion)
        # the search depth and the overrun are judged from the force samples (on_force), where
        # they were taken; the pierce move's own end bounds how deep the needle can go
        return []

    def on_estimate(self, time_s: float, puncture_position_m: float, low_m: float,
                    high_m: float) -> List[Command]:
        """
        The live estimate's predicted puncture position and its 95 % interval (the early stop
        judges each later force sample against it).  NaN: no prediction (ignored).
        """
        t = self._clock(time_s)
        values = (puncture_position_m, low_m, high_m)
        if all(math.isfinite(v) for v in values) and low_m <= puncture_position_m <= high_m:
            self._predicted = values
        return self._check_timeouts(t) if self.phase in NEAR_CELL else []

    def on_force(
        self, time_s: float, force_N: float, z_m: Optional[float] = None,
        sample_time_s: Optional[float] = None,
    ) -> List[Command]:
        """
        One force sample.  ``z_m``: the needle z when the sample was taken, if known (a sample
        that arrives late over a network then still places contact and puncture right); else the
        latest needle state's.  ``sample_time_s``: when it was taken (its header stamp, on this
        clock), if known: a run aborts on a sample older than ``max_input_age_s``.
        """
        t = self._clock(time_s)
        f = finite("force_N", force_N, "N")
        if z_m is not None:
            self._force_z = finite("z_m", z_m, "m")
        elif self._needle is not None:
            self._force_z = self._needle[2]
        self._last_force_s = t
        if self.phase not in NEAR_CELL:
            return self._check_timeouts(t)
        self.peak_force_N = max(self.peak_force_N, f)
        if f > self.p.max_force_N:
            return self._abort(t, f"force {f:.4g} N above the safety limit "
                                  f"max_force_N = {self.p.max_force_N:g} N")
        cmds = self._check_timeouts(t) or self._check_age(t, sample_time_s, "force sample")
        if cmds:
            return cmds
        if self.phase is Phase.APPROACH:
            cmds = self._approach_force(t, f)
        if self.phase in (Phase.APPROACH, Phase.CONTACT, Phase.PIERCE) and self._piercing():
            cmds += self._puncture_force(t, f)
        if cmds or not self._piercing():
            return cmds
        # judged where this force sample was taken, not where the needle is now: a force stream
        # that lags the needle states must not turn a contact into a "no contact", nor a late
        # puncture into an overrun
        z = self._force_z
        bottom = self.p.expected_cell_top_z_m - self.p.search_depth_m
        if self.phase is Phase.APPROACH and z < bottom:
            return self._abort(t, f"no contact detected within search_depth_m = "
                                  f"{self.p.search_depth_m:g} m below the expected cell top")
        if self.phase is Phase.PIERCE and self.contact_position_m - z > self.p.max_pierce_depth_m:
            depth = self.contact_position_m - z
            return self._abort(t, f"pierce overrun: {depth * 1e6:.1f} um below contact without "
                                  f"puncture (max_pierce_depth_m = "
                                  f"{self.p.max_pierce_depth_m:g} m)")
        return cmds

    def on_move_accepted(self, time_s: float, move_id: int) -> List[Command]:
        t = self._clock(time_s)
        if not self._is_active(move_id):
            return self._check_timeouts(t)
        self._active_accepted = True
        purpose = self._active.purpose
        if purpose == "pierce":
            self._pierce_started = True
            self._event(t, f"stage accepted the constant-{self.p.pierce_mode} pierce move")
        elif purpose == "retract" and self.phase is Phase.PUNCTURED:
            self._enter(t, Phase.RETRACT, "stage accepted the retract move")
        return self._check_timeouts(t)

    def _end_active(self, time_s: float, move_id: int):
        """(t, the active move, now ended) or (t, None) when ``move_id`` is not the active one."""
        t = self._clock(time_s)
        if not self._is_active(move_id):
            return t, None
        move, self._active = self._active, None
        return t, move

    def on_move_rejected(self, time_s: float, move_id: int, message: str = "") -> List[Command]:
        t, move = self._end_active(time_s, move_id)
        if move is None:
            return self._check_timeouts(t)
        if self.phase is Phase.ABORTED:
            self._event(t, f"stage rejected the safe retract: {message}")
            return [StopCommand("safe retract rejected")]
        return self._abort(t, f"stage rejected the {move.purpose} move: {message}".rstrip(": "))

    def on_move_finished(self, time_s: float, move_id: int, success: bool,
                         message: str = "") -> List[Command]:
        t, move = self._end_active(time_s, move_id)
        if move is None:
            return self._check_timeouts(t)
        if self.phase is Phase.ABORTED:
            if success:
                self.safe_retract_complete = True
                self._event(t, "safe retract complete")
                return []
            self._event(t, f"safe retract failed: {message}")
            return [StopCommand("safe retract failed")]
        if not success:
            return self._abort(t, f"stage failed the {move.purpose} move: {message}".rstrip(": "))
        if move.purpose == "approach_fast":
            self._event(t, "standoff reached: the pierce move starts")
            return self._pierce_move(t)
        if move.purpose == "pierce":
            # the needle is at rest at the end of the move (search_depth_m + max_pierce_depth_m
            # below the expected top); the force samples still to come (a loaded machine delivers
            # them late) decide: a puncture, or no contact / an overrun where they were taken
            self._event(t, "the pierce move ended: the force samples still to come decide")
            return []
        if move.purpose == "retract":
            self._enter(t, Phase.DONE, "retract complete")
            return []
        raise AssertionError(move.purpose)

    def abort(self, time_s: float, reason: str) -> List[Command]:
        """Abort for a reason seen outside the state machine (a second stage): stop, retract."""
        return self._abort(self._clock(time_s), reason)

    def tick(self, time_s: float) -> List[Command]:
        """Advance the clock with no new data (checks the timeouts)."""
        return self._check_timeouts(self._clock(time_s))

    # ------------------------------------------------------------------ internals
    def _clock(self, time_s) -> float:
        t = finite("time_s", time_s, "s")
        if t < self._time:
            raise ParameterError("time_s", time_s, "s",
                                 f"must not go backwards (last input at {self._time:.9g} s)")
        self._time = t
        return t

    def _enter(self, t: float, phase: Phase, reason: str):
        self.transitions.append(Transition(t, self.phase, phase, reason))
        self.phase, self.reason = phase, reason

    def _event(self, t: float, message: str):
        self.events.append(Event(t, self.phase, message))

    def _is_active(self, move_id) -> bool:
        """Answers about moves that were replaced are stale: logged, otherwise ignored."""
        if self._active is not None and move_id == self._active.move_id:
            return True
        self._event(self._time, f"ignored a late answer about move {move_id}")
        return False

    def _move(self, t, purpose, profile, z, velocity, acceleration, stop_at_target=True):
        self._move_seq += 1
        x, y, _ = self._needle
        self._active = MoveCommand(self._move_seq, purpose, profile, (x, y, float(z)),
                                   float(velocity), float(acceleration), stop_at_target)
        self._active_accepted = False
        self._active_sent_s = t
        return self._active

    def _piercing(self) -> bool:
        """The pierce move has been accepted and the run is still in it."""
        return self._pierce_started and self.phase in (Phase.APPROACH, Phase.CONTACT,
                                                       Phase.PIERCE)

    def _pierce_move(self, t) -> List[Command]:
        """The one constant-velocity or constant-acceleration move through contact and puncture."""
        # never aimed below the dish
        target = max(self.p.expected_cell_top_z_m - self.p.search_depth_m
                     - self.p.max_pierce_depth_m, self.p.dish_z_m)
        if self.p.pierce_mode == "velocity":
            v, a = self.p.pierce_velocity_m_s, self.p.pierce_ramp_acceleration_m_s2
            ramp_end_z = self._needle[2] - v * v / (2 * a)
            if ramp_end_z < self._window_top_z():
                return self._abort(t, f"the ramp to the pierce velocity would end "
                                      f"{(self._window_top_z() - ramp_end_z) * 1e6:.1f} um below "
                                      f"where the cell may be touched: raise standoff_m or "
                                      f"pierce_ramp_acceleration_m_s2")
            return [self._move(t, "pierce", Profile.CONSTANT_VELOCITY, target, v, a)]
        # from rest, no braking towards the target: the stage would brake at the commanded
        # acceleration over the second half of the path, and the pierce would not be accelerated
        return [self._move(t, "pierce", Profile.CONSTANT_ACCELERATION, target,
                           self.p.pierce_max_velocity_m_s, self.p.pierce_acceleration_m_s2,
                           stop_at_target=False)]

    def _window_top_z(self) -> float:
        """Highest needle z at which the cell may be touched: the contact interval starts here."""
        return self.p.expected_cell_top_z_m + self.p.contact_window_k_sigma * self.p.cell_top_std_m

    def _check_label(self, z: float, speed: float, acc: float, motion: Optional[int]):
        """
        Remember the first needle state of the contact window whose motion is not the run's
        label (checked against the puncture position once it is known).
        """
        if self._label_fault is not None or z > self._window_top_z():
            return
        tol = self.p.label_tolerance
        if self.p.pierce_mode == "velocity":
            v = self.p.pierce_velocity_m_s
            ok = abs(speed - v) <= tol * v and motion in (None, Motion.CONSTANT_VELOCITY)
            what = f"velocity {speed * 1e3:.4g} mm/s (commanded {v * 1e3:.4g} mm/s)"
        else:
            a = self.p.pierce_acceleration_m_s2
            ok = abs(acc - a) <= tol * a and motion in (None, Motion.CONSTANT_ACCELERATION)
            what = f"acceleration {acc * 1e3:.4g} mm/s^2 (commanded {a * 1e3:.4g} mm/s^2)"
        if not ok:
            code = "" if motion is None else f", motion code {motion}"
            self._label_fault = (z, f"{what}{code} at z = {z * 1e6:.1f} um")

    def _retract(self, t) -> MoveCommand:
        return self._move(t, "retract", Profile.TRAPEZOID,
                          self.p.expected_cell_top_z_m + self.p.retract_height_m,
                          self.p.retract_velocity_m_s, self.p.approach_acceleration_m_s2)

    def _abort(self, t: float, reason: str) -> List[Command]:
        if self.phase in TERMINAL:
            self._event(t, f"after {self.phase.label}: {reason}")
            return []
        self._enter(t, Phase.ABORTED, reason)
        cmds: List[Command] = [StopCommand(reason)]
        self._active = None
        if self._needle is None:
            return cmds
        if self._needle[2] >= self.p.expected_cell_top_z_m + self.p.retract_height_m:
            # already at or above the safe height: a retract would move the needle down
            self.safe_retract_complete = True
            self._event(t, "needle already above the safe retract height: stopped only")
            return cmds
        cmds.append(self._retract(t))
        return cmds

    def _check_timeouts(self, t: float) -> List[Command]:
        if self.phase in NEAR_CELL and t - self._last_needle_s > self.p.needle_timeout_s:
            return self._abort(t, f"needle state lost: no needle state for "
                                  f"{t - self._last_needle_s:.3f} s (needle_timeout_s = "
                                  f"{self.p.needle_timeout_s:g} s)")
        if self.phase in NEAR_CELL and t - self._last_force_s > self.p.force_timeout_s:
            return self._abort(t, f"force signal lost: no force sample for "
                                  f"{t - self._last_force_s:.3f} s (force_timeout_s = "
                                  f"{self.p.force_timeout_s:g} s)")
        if (self.phase not in TERMINAL and self._active is not None and not self._active_accepted
                and t - self._active_sent_s > self.p.move_response_timeout_s):
            purpose = self._active.purpose
            return self._abort(
                t,
                f"stage did not accept the {purpose} move within "
                f"move_response_timeout_s = {self.p.move_response_timeout_s:g} s",
            )
        return []

    def input_late(self, t: float, sample_time_s: float) -> bool:
        """True when a run moves the needle and an input taken at ``sample_time_s`` is too old."""
        return (self.phase in ACTIVE and math.isfinite(sample_time_s)
                and t - sample_time_s > self.p.max_input_age_s)

    def _check_age(self, t: float, sample_time_s: Optional[float], what: str) -> List[Command]:
        """
        Abort when the input judged now is older than max_input_age_s: a supervisor that falls
        behind its streams judges the past (contact, puncture and the stop come late).
        """
        # (None or NaN: the age is unknown, the timeouts judge)
        if sample_time_s is None or not self.input_late(t, sample_time_s):
            return []
        return self._abort(t, f"inputs late: the {what} judged now was taken "
                              f"{t - sample_time_s:.3f} s ago (max_input_age_s = "
                              f"{self.p.max_input_age_s:g} s): the supervisor is not keeping up "
                              f"with its streams")

    def _approach_force(self, t: float, f: float) -> List[Command]:
        threshold = self.contact_threshold_N
        if not f > threshold:          # also while the baseline is not trusted yet (NaN)
            # The baseline learns from the fast approach, which ends above the expected cell top,
            # and is frozen in the pierce move as soon as it has enough samples: a force that
            # rises slowly at contact must not be absorbed into it.
            if not self._pierce_started or self._baseline.n < self.p.baseline_min_samples:
                self._baseline.add(f)
            self._streak = 0
            return []
        self._streak += 1
        if self._streak == 1:
            self._streak_z = self._force_z
        if self._streak < self.p.contact_samples:
            return []
        # contact is placed at the first sample of the run above the threshold
        self.contact_position_m, self.contact_time_s = self._streak_z, t
        self._enter(t, Phase.CONTACT,
                    f"force {f:.4g} N above baseline {self._baseline.mean:.4g} N + threshold "
                    f"{threshold - self._baseline.mean:.3g} N for {self._streak} samples")
        if self._pierce_started:
            self._enter(t, Phase.PIERCE, f"the constant-{self.p.pierce_mode} pierce move goes on "
                                         f"through the contact")
            return []
        # contact while the fast approach still runs (the cell is far above its expected top):
        # the protocol cannot be run as labelled
        return self._abort(t, "contact during the fast approach, above the standoff: the cell is "
                              "higher than expected_cell_top_z_m")

    def _early_stop(self, rel: float, min_peak: float, sigma: float) -> float:
        """
        The probability that the tip has passed the predicted puncture, when the early stop is on
        and the force confirms it (fallen early_stop_drop_k_sigma deviations from a real peak);
        else 0.
        """
        if not self.p.early_stop or self._predicted is None or self.phase is not Phase.PIERCE:
            return 0.0
        if not (self._peak_rel >= min_peak
                and self._peak_rel - rel > self.p.early_stop_drop_k_sigma * sigma):
            return 0.0
        p = passed_probability(self._force_z, *self._predicted)
        return p if p >= self.p.early_stop_probability else 0.0

    def _puncture_force(self, t: float, f: float) -> List[Command]:
        if self._baseline.n < self.p.baseline_min_samples:
            return []
        rel = f - self._baseline.mean
        if rel > self._peak_rel:
            self._peak_rel, self._peak_z, self._drop_streak = rel, self._force_z, 0
            return []
        sigma = self.noise_force_N if math.isfinite(self.noise_force_N) else 0.0
        # the peak must be a real rise (above the contact threshold, and puncture_min_peak_k_sigma
        # noise deviations: a noise excursion that tripped the contact is not a loaded membrane)
        min_peak = max(self.p.puncture_min_peak_N, self.contact_threshold_N - self._baseline.mean,
                       self.p.puncture_min_peak_k_sigma * sigma)
        if (self._peak_rel >= min_peak and rel < self.p.puncture_drop_fraction * self._peak_rel
                and self._peak_rel - rel > self.p.puncture_drop_k_sigma * sigma):
            self._drop_streak += 1
        else:
            self._drop_streak = 0
        early = self._early_stop(rel, min_peak, sigma)
        if self._drop_streak < self.p.puncture_samples and not early:
            return []
        self.puncture_position_m = self._peak_z
        self.puncture_force_N = self._peak_rel + self._baseline.mean
        self.puncture_time_s = t
        how = (f"{self._drop_streak} samples" if not early else
               f"{self._drop_streak} samples, early stop: the tip passed the predicted puncture "
               f"with probability {early:.4f}")
        early = "" if self.phase is not Phase.APPROACH else " (before the online contact fired)"
        if self._label_fault is not None and self._label_fault[0] >= self.puncture_position_m:
            return self._abort(t, f"motion over the contact interval not as labelled "
                                  f"(constant {self.p.pierce_mode}): {self._label_fault[1]}, "
                                  f"above the puncture at z = "
                                  f"{self.puncture_position_m * 1e6:.1f} um")
        self._enter(t, Phase.PUNCTURED,
                    f"force fell to {rel / self._peak_rel:.0%} of its peak "
                    f"{self.puncture_force_N:.4g} N for {how}{early}")
        return [StopCommand("punctured"), self._retract(t)]
