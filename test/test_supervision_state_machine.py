"""Every transition and every abort of the injection supervisor, driven by plain inputs."""

import math

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.supervision.parameters import (SUPERVISOR_PARAMETERS, SupervisorParameters)
from cell_injection.supervision.state_machine import (InjectionSupervisor, MoveCommand,
                                                      Profile, Phase, StopCommand)

DT = 1e-3
TOP = 0.0                 # expected cell top [m]
START_Z = 2e-3            # the needle starts 2 mm above it
NOISE = 0.2e-6            # force noise of the scripted sensor [N]


def moves(cmds):
    return [c for c in cmds if isinstance(c, MoveCommand)]


def stops(cmds):
    return [c for c in cmds if isinstance(c, StopCommand)]


class Rig:
    """
    A scripted rig: needle z and force are set by the test, time advances 1 ms per sample.

    Once the pierce move is accepted the scripted needle state reports the commanded motion (the
    velocity, or the acceleration, and its motion code) unless the test says otherwise.
    """

    def __init__(self, seed=0, **params):
        params.setdefault("expected_cell_top_z_m", TOP)
        self.sm = InjectionSupervisor(**params)
        self.t, self.z = 0.0, START_Z
        self.vz, self.az, self.motion = 0.0, 0.0, 0
        self.rng = np.random.default_rng(seed)
        self.log = []
        self.sm.on_needle_state(self.t, self.z)

    def step(self, force_N, z=None, noise=NOISE):
        self.t += DT
        if z is not None:
            self.z = z
        cmds = self.sm.on_needle_state(self.t, self.z, self.vz, self.az, motion=self.motion)
        cmds += self.sm.on_force(self.t, force_N + noise * self.rng.standard_normal())
        self.log += cmds
        return cmds

    def run_start(self):
        cmds = self.sm.start(self.t)
        self.log += cmds
        return cmds

    def accept(self, cmds):
        """Accept every move in ``cmds`` as the stage would."""
        out = []
        for m in moves(cmds):
            out += self.sm.on_move_accepted(self.t, m.move_id)
            if m.purpose == "pierce":
                p = self.sm.p
                if p.pierce_mode == "velocity":
                    self.vz, self.az, self.motion = -p.pierce_velocity_m_s, 0.0, 1
                else:
                    self.vz, self.az, self.motion = -1e-4, -p.pierce_acceleration_m_s2, 2
        self.log += out
        return out

    def finish(self, move, success=True, message=""):
        cmds = self.sm.on_move_finished(self.t, move.move_id, success, message)
        self.log += cmds
        return cmds

    def to_pierce_move(self, baseline_samples=100, noise=NOISE):
        """
        Start, reach the standoff, start the pierce move and collect a baseline above the
        cell (force noise ``noise``): returns the pierce move.
        """
        fast = moves(self.run_start())[0]
        self.accept([fast])
        for _ in range(baseline_samples // 2):
            self.step(0.0, noise=noise)
        self.z = TOP + self.sm.p.standoff_m
        pierce = moves(self.finish(fast))[0]
        self.accept([pierce])
        for _ in range(baseline_samples - baseline_samples // 2):
            self.step(0.0, noise=noise)
        return pierce

    def to_contact(self):
        """Through the online contact: returns the pierce move (still the one in progress)."""
        pierce = self.to_pierce_move()
        self.z = TOP
        for _ in range(self.sm.p.contact_samples):
            self.step(20e-6, z=self.z - 0.1e-6)
        return pierce

    def to_pierce(self):
        return self.to_contact()

    def to_punctured(self, peak=200e-6):
        pierce = self.to_pierce()
        cmds = []
        for f in np.linspace(30e-6, peak, 50):
            cmds += self.step(f, z=self.z - 1e-6)
        while self.sm.phase is Phase.PIERCE:
            cmds += self.step(5e-6, z=self.z - 1e-6)
        return pierce, cmds


def assert_safe_abort(rig, cmds, *words):
    sm = rig.sm
    assert sm.phase is Phase.ABORTED
    for w in words:
        assert w in sm.reason
    assert isinstance(cmds[0], StopCommand)
    assert sm.transitions[-1].to_phase is Phase.ABORTED and sm.transitions[-1].reason == sm.reason
    retract = moves(cmds)
    safe_z = TOP + sm.p.retract_height_m
    if rig.z >= safe_z:               # above the safe height already: stop, never move down
        assert retract == [] and sm.safe_retract_complete
    else:
        assert len(retract) == 1 and retract[0].purpose == "retract"
        assert retract[0].target_m[2] == pytest.approx(safe_z)
        assert not sm.safe_retract_complete
        # the safe retract completes, and nothing afterwards restarts the run
        assert rig.finish(retract[0]) == []
        assert sm.safe_retract_complete
    assert rig.step(sm.p.max_force_N * 2) == []
    assert sm.phase is Phase.ABORTED


# ---------------------------------------------------------------- the parameter table
def test_defaults_are_inside_their_own_bounds():
    for p in SUPERVISOR_PARAMETERS:
        assert p.check(p.default) == p.default
        assert p.description and (p.unit or p.choices or isinstance(p.default, (str, bool)))
    assert len({p.name for p in SUPERVISOR_PARAMETERS}) == len(SUPERVISOR_PARAMETERS)


@pytest.mark.parametrize("name, value", [("max_force_N", -1.0), ("force_timeout_s", math.nan),
                                         ("contact_samples", 2.5), ("pierce_mode", "jerk"),
                                         ("standoff_m", 1.0), ("contact_k_sigma", "five")])
def test_bad_parameter_names_the_parameter_and_its_unit(name, value):
    with pytest.raises(ParameterError) as exc:
        SupervisorParameters(**{name: value})
    assert exc.value.name == name
    spec = {p.name: p for p in SUPERVISOR_PARAMETERS}[name]
    assert spec.unit in str(exc.value)


def test_unknown_parameter_is_rejected():
    with pytest.raises(ParameterError, match="unknown"):
        InjectionSupervisor(max_force_mN=3.0)


def test_parameters_are_immutable_and_replace_validates():
    p = SupervisorParameters(max_force_N=1e-3)
    with pytest.raises(AttributeError):
        p.max_force_N = 2.0
    assert p.replace(contact_samples=7).contact_samples == 7
    with pytest.raises(ParameterError):
        p.replace(contact_samples=0)
    assert p.as_dict()["max_force_N"] == 1e-3


# ---------------------------------------------------------------- normal transitions
def test_start_goes_to_approach_with_a_fast_move_to_the_standoff():
    rig = Rig()
    assert rig.sm.phase is Phase.IDLE
    cmds = rig.run_start()
    assert rig.sm.phase is Phase.APPROACH and rig.sm.reason == "start"
    (fast,) = moves(cmds)
    assert fast.purpose == "approach_fast" and fast.profile is Profile.TRAPEZOID
    assert fast.target_m[2] == pytest.approx(TOP + rig.sm.p.standoff_m)
    assert fast.velocity_m_s == rig.sm.p.approach_velocity_m_s
    with pytest.raises(RuntimeError, match="not idle"):
        rig.sm.start(rig.t)


def test_standoff_reached_starts_the_one_pierce_move():
    rig = Rig()
    pierce = rig.to_pierce_move()
    p = rig.sm.p
    assert rig.sm.phase is Phase.APPROACH
    assert pierce.purpose == "pierce" and pierce.profile is Profile.CONSTANT_VELOCITY
    assert pierce.velocity_m_s == p.pierce_velocity_m_s
    assert pierce.acceleration_m_s2 == p.pierce_ramp_acceleration_m_s2
    # through contact and puncture, down to the deepest point the safety checks allow
    assert pierce.target_m[2] == pytest.approx(TOP - p.search_depth_m - p.max_pierce_depth_m)


def test_acceleration_mode_accelerates_from_rest_at_the_standoff():
    rig = Rig(pierce_mode="acceleration", pierce_acceleration_m_s2=3e-3)
    pierce = rig.to_pierce_move()
    assert pierce.profile is Profile.CONSTANT_ACCELERATION
    assert pierce.acceleration_m_s2 == 3e-3
    assert pierce.velocity_m_s == rig.sm.p.pierce_max_velocity_m_s
    assert not pierce.stop_at_target      # no braking half-way: accelerated all the way


def test_needle_already_below_the_standoff_pierces_from_where_it_is():
    rig = Rig()
    rig.z = TOP + 80e-6
    rig.sm.on_needle_state(rig.t, rig.z)
    (move,) = moves(rig.run_start())
    assert move.purpose == "pierce"


def test_a_ramp_that_cannot_end_above_the_cell_is_refused_before_moving():
    # 1 mm/s at 0.05 m/s^2 needs 10 um; from 10 um above the expected top it would end inside the
    # contact window (5 x 5 um above the top)
    rig = Rig()
    rig.z = TOP + 10e-6
    rig.sm.on_needle_state(rig.t, rig.z)
    cmds = rig.run_start()
    assert_safe_abort(rig, cmds, "ramp", "standoff_m")


def test_baseline_and_noise_are_estimated_during_the_approach():
    rig = Rig(seed=3, contact_k_sigma=10.0)   # 10 sigma is above the force floor
    rig.to_pierce_move(baseline_samples=2000)
    assert abs(rig.sm.baseline_force_N) < 5 * NOISE / math.sqrt(2000)
    assert rig.sm.noise_force_N == pytest.approx(NOISE, rel=0.1)
    assert rig.sm.contact_threshold_N == pytest.approx(
        rig.sm.baseline_force_N + rig.sm.p.contact_k_sigma * rig.sm.noise_force_N)


def test_noise_free_signal_uses_the_force_floor():
    rig = Rig()
    rig.run_start()
    for _ in range(100):
        rig.step(3e-6, noise=0.0)
    assert rig.sm.noise_force_N == 0.0
    assert rig.sm.contact_threshold_N == pytest.approx(3e-6 + rig.sm.p.contact_force_floor_N)


def test_contact_needs_m_consecutive_samples_above_threshold_and_does_not_change_the_motion():
    rig = Rig(contact_samples=4)
    rig.to_pierce_move()
    for _ in range(3):
        rig.step(20e-6)
    rig.step(0.0)                     # the run is broken: no contact
    assert rig.sm.phase is Phase.APPROACH
    z_first = rig.z - 1e-6
    cmds = rig.step(20e-6, z=z_first)
    for _ in range(3):
        cmds += rig.step(20e-6, z=rig.z - 1e-6)
    assert rig.sm.contact_position_m == z_first
    # a status event: contact, then at once the pierce phase of the same move; no command
    assert [tr.to_phase for tr in rig.sm.transitions[-2:]] == [Phase.CONTACT, Phase.PIERCE]
    assert rig.sm.transitions[-1].time_s == rig.sm.transitions[-2].time_s
    assert "goes on" in rig.sm.reason
    assert cmds == []
    assert rig.sm.active_move.purpose == "pierce"


def test_no_contact_before_the_baseline_is_trusted():
    rig = Rig(baseline_min_samples=200)
    rig.run_start()
    for _ in range(50):
        rig.step(0.0)
    for _ in range(20):
        rig.step(50e-6)
    assert rig.sm.phase is Phase.APPROACH


def test_contact_during_the_fast_approach_aborts_naming_it():
    rig = Rig()
    rig.run_start()
    for _ in range(100):
        rig.step(0.0)
    cmds = []
    for _ in range(rig.sm.p.contact_samples):
        cmds += rig.step(20e-6)
    assert_safe_abort(rig, cmds, "fast approach", "expected_cell_top_z_m")


def test_puncture_detected_from_the_force_drop_then_retract_then_done():
    rig = Rig()
    pierce = rig.to_pierce()
    zs, fs = [], np.linspace(30e-6, 300e-6, 80)
    for f in fs:
        rig.step(f, z=rig.z - 1e-6)
        zs.append(rig.z)
    assert rig.sm.phase is Phase.PIERCE       # a rising force never punctures
    z_peak = rig.z
    cmds = []
    n = 0
    while rig.sm.phase is Phase.PIERCE:
        cmds += rig.step(10e-6, z=rig.z - 1e-6)
        n += 1
    assert n == rig.sm.p.puncture_samples
    assert rig.sm.phase is Phase.PUNCTURED
    assert rig.sm.puncture_position_m == pytest.approx(z_peak)
    assert rig.sm.puncture_force_N == pytest.approx(300e-6, abs=5 * NOISE)
    assert rig.sm.peak_force_N >= rig.sm.puncture_force_N
    assert isinstance(cmds[0], StopCommand)
    (retract,) = moves(cmds)
    assert retract.purpose == "retract" and retract.target_m[2] > z_peak
    # the pierce move's own end arrives late: it is stale and ignored
    assert rig.finish(pierce, success=False, message="preempted") == []
    assert rig.sm.phase is Phase.PUNCTURED
    rig.accept([retract])
    assert rig.sm.phase is Phase.RETRACT
    rig.finish(retract)
    assert rig.sm.phase is Phase.DONE
    assert [tr.to_phase for tr in rig.sm.transitions] == [
        Phase.APPROACH, Phase.CONTACT, Phase.PIERCE, Phase.PUNCTURED, Phase.RETRACT, Phase.DONE]
    assert all(tr.reason for tr in rig.sm.transitions)


def test_a_small_wobble_or_a_drop_before_a_real_peak_is_not_a_puncture():
    rig = Rig(puncture_min_peak_N=100e-6)
    rig.to_pierce()
    for f in np.linspace(20e-6, 60e-6, 20):
        rig.step(f)
    for _ in range(10):               # below half the peak, but the peak is under the minimum
        rig.step(10e-6)
    assert rig.sm.phase is Phase.PIERCE
    for f in np.linspace(60e-6, 200e-6, 20):
        rig.step(f)
    for _ in range(10):               # a 20 % dip is not a drop to 50 %
        rig.step(160e-6)
    assert rig.sm.phase is Phase.PIERCE


def test_a_membrane_that_breaks_before_the_online_contact_fires_is_a_normal_run():
    rig = Rig(contact_samples=20)
    rig.to_pierce_move()
    for f in np.linspace(5e-6, 60e-6, 15):     # above the threshold for 15 < 20 samples
        rig.step(f, z=rig.z - 1e-6)
    z_peak = rig.z
    cmds = []
    while rig.sm.phase is Phase.APPROACH:
        cmds += rig.step(2e-6, z=rig.z - 1e-6)
    assert rig.sm.phase is Phase.PUNCTURED and "before the online contact" in rig.sm.reason
    assert math.isnan(rig.sm.contact_position_m)
    assert rig.sm.puncture_position_m == pytest.approx(z_peak)
    (retract,) = moves(cmds)
    rig.accept([retract])
    rig.finish(retract)
    assert rig.sm.phase is Phase.DONE
    assert [tr.to_phase for tr in rig.sm.transitions] == [
        Phase.APPROACH, Phase.PUNCTURED, Phase.RETRACT, Phase.DONE]


def test_a_noise_excursion_below_the_contact_threshold_is_no_puncture():
    rig = Rig()
    rig.to_pierce_move()
    threshold = rig.sm.contact_threshold_N - rig.sm.baseline_force_N
    for _ in range(3):
        rig.step(0.9 * threshold, noise=0.0)
    for _ in range(20):                        # a deep dip after a sub-threshold peak
        rig.step(-0.5 * threshold, noise=0.0)
    assert rig.sm.phase is Phase.APPROACH


@pytest.mark.parametrize("mode, fault", [
    ("velocity", {"vz": -0.98e-3}),                      # 2 % slow
    ("velocity", {"motion": 3}),                         # still ramping
    ("acceleration", {"az": -2.5e-3}),                   # not the commanded 2 mm/s^2
    ("acceleration", {"motion": 1, "az": 0.0}),          # at the speed cap: constant velocity
])
def test_a_motion_not_as_labelled_over_the_contact_interval_ends_the_run_naming_it(mode, fault):
    rig = Rig(pierce_mode=mode, pierce_acceleration_m_s2=2e-3)
    rig.to_contact()
    for key, value in fault.items():           # from here on, the stage does not do the label
        setattr(rig, key, value)
    for f in np.linspace(30e-6, 200e-6, 50):
        rig.step(f, z=rig.z - 1e-6)
    cmds = []
    while rig.sm.phase is Phase.PIERCE:
        cmds += rig.step(5e-6, z=rig.z - 1e-6)
    assert_safe_abort(rig, cmds, "not as labelled", f"constant {mode}")
    assert not math.isnan(rig.sm.puncture_position_m)      # the puncture itself was seen


def test_the_ramp_above_the_cell_and_the_motion_after_the_puncture_are_outside_the_label():
    rig = Rig()
    fast = moves(rig.run_start())[0]
    rig.accept([fast])
    for _ in range(50):
        rig.step(0.0)
    rig.z = TOP + rig.sm.p.standoff_m
    pierce = moves(rig.finish(fast))[0]
    rig.accept([pierce])
    rig.vz, rig.motion = -0.5e-3, 3            # ramping, well above the contact window
    for _ in range(50):
        rig.step(0.0, z=rig.z - 0.5e-6)
    rig.vz, rig.motion = -1e-3, 1
    rig.z = TOP
    for _ in range(rig.sm.p.contact_samples):
        rig.step(20e-6, z=rig.z - 0.1e-6)
    for f in np.linspace(30e-6, 200e-6, 50):
        rig.step(f, z=rig.z - 1e-6)
    rig.vz, rig.motion = -0.2e-3, 4            # braking after the breakage, below the peak
    while rig.sm.phase is Phase.PIERCE:
        rig.step(5e-6, z=rig.z - 0.2e-6)
    assert rig.sm.phase is Phase.PUNCTURED, rig.sm.reason


def test_status_carries_the_message_fields():
    rig = Rig()
    rig.to_punctured()
    st = rig.sm.status()
    assert st.phase is Phase.PUNCTURED and st.phase_name == "punctured"
    assert st.contact_position_m == rig.sm.contact_position_m
    assert st.puncture_force_N == rig.sm.puncture_force_N
    assert st.time_s == rig.t


# ---------------------------------------------------------------- aborts
def test_abort_on_force_timeout():
    rig = Rig(force_timeout_s=0.05)
    rig.to_pierce()
    cmds = []
    for _ in range(60):              # needle states keep coming, the force does not
        rig.t += DT
        cmds += rig.sm.on_needle_state(rig.t, rig.z)
    assert_safe_abort(rig, cmds, "timeout")


def test_force_timeout_counts_from_start_and_is_checked_by_tick():
    rig = Rig(force_timeout_s=0.05)
    rig.run_start()
    assert rig.sm.tick(0.04) == []
    cmds = rig.sm.tick(0.06)
    rig.t = 0.06
    assert_safe_abort(rig, cmds, "timeout")


def test_no_force_timeout_while_retracting():
    rig = Rig(force_timeout_s=0.05)
    _, cmds = rig.to_punctured()
    rig.accept(cmds)
    assert rig.sm.phase is Phase.RETRACT
    assert rig.sm.tick(rig.t + 1.0) == []
    assert rig.sm.phase is Phase.RETRACT


@pytest.mark.parametrize("stage", ["approach", "pierce"])
def test_abort_on_force_above_the_safety_limit(stage):
    rig = Rig(max_force_N=1e-3)
    if stage == "approach":
        rig.to_pierce_move()
    else:
        rig.to_pierce()
    cmds = rig.step(1.5e-3, noise=0.0)
    assert_safe_abort(rig, cmds, "safety limit")
    assert rig.sm.peak_force_N == pytest.approx(1.5e-3)


@pytest.mark.parametrize("which", ["approach_fast", "pierce"])
def test_abort_when_the_stage_rejects_a_move(which):
    rig = Rig()
    fast = moves(rig.run_start())[0]
    if which == "approach_fast":
        move = fast
    else:
        rig.accept([fast])
        move = moves(rig.finish(fast))[0]
    assert move.purpose == which
    cmds = rig.sm.on_move_rejected(rig.t, move.move_id, "velocity above the stage limit")
    assert_safe_abort(rig, cmds, "rejected", which, "velocity above the stage limit")


def test_abort_when_the_stage_fails_a_move_midway():
    rig = Rig()
    pierce = rig.to_pierce()
    cmds = rig.finish(pierce, success=False, message="range limit")
    assert_safe_abort(rig, cmds, "failed", "pierce", "range limit")


def test_abort_when_the_stage_never_answers():
    rig = Rig(move_response_timeout_s=0.02)
    rig.run_start()                  # the fast move is never accepted
    cmds = []
    for _ in range(30):
        cmds += rig.step(0.0)
    assert_safe_abort(rig, cmds, "did not accept", "approach_fast")


def test_abort_on_pierce_overrun_from_the_needle_position():
    rig = Rig(max_pierce_depth_m=50e-6)
    rig.to_pierce()
    cmds = []
    for _ in range(100):             # the force keeps rising: no puncture
        cmds += rig.step(30e-6 + 1e-6 * len(cmds), z=rig.z - 1e-6)
        if rig.sm.phase is Phase.ABORTED:
            break
    depth = rig.sm.contact_position_m - rig.z
    assert depth > 50e-6 and depth < 52e-6
    assert_safe_abort(rig, cmds, "overrun")


def test_abort_on_pierce_overrun_when_the_pierce_move_ends():
    rig = Rig()
    pierce = rig.to_pierce()
    assert rig.finish(pierce) == [] and rig.sm.phase is Phase.PIERCE
    # the samples taken at the end of the move (the stage at rest) decide
    rig.vz, rig.motion = 0.0, 0
    cmds = rig.step(40e-6, z=pierce.target_m[2])
    assert_safe_abort(rig, cmds, "overrun")


def test_abort_when_no_contact_within_the_search_depth():
    rig = Rig()
    rig.to_pierce_move()
    cmds = []
    for _ in range(400):
        cmds += rig.step(0.0, z=rig.z - 2e-6)
        if rig.sm.finished:
            break
    assert_safe_abort(rig, cmds, "no contact", "search_depth_m")
    assert rig.z < TOP - rig.sm.p.search_depth_m < rig.z + 2.1e-6


def test_a_force_stream_lagging_the_needle_is_judged_where_its_samples_were_taken():
    """
    On a loaded machine the force samples can arrive well after the needle states: the search
    depth and the overrun are judged where each force sample was taken.
    """
    rig = Rig()
    rig.to_pierce_move()
    p = rig.sm.p
    rig.t += DT
    deep = TOP - p.search_depth_m - 50e-6         # the needle is already below the search depth
    assert rig.sm.on_needle_state(rig.t, deep, rig.vz, motion=rig.motion) == []
    for k in range(p.contact_samples):              # ... while these samples come from above it
        rig.t += DT
        assert rig.sm.on_force(rig.t, 30e-6, z_m=TOP - 10e-6 - 1e-6 * k) == []
    assert rig.sm.phase is Phase.PIERCE
    rig.t += DT
    assert rig.sm.on_needle_state(rig.t, deep - p.max_pierce_depth_m, rig.vz,
                                  motion=rig.motion) == []
    rig.t += DT
    assert rig.sm.on_force(rig.t, 40e-6, z_m=TOP - 100e-6) == []
    assert rig.sm.phase is Phase.PIERCE
    # a sample taken beyond the overrun depth below the contact does end the run
    rig.t += DT
    rig.z = deep - p.max_pierce_depth_m
    cmds = rig.sm.on_force(rig.t, 40e-6, z_m=TOP - 10e-6 - p.max_pierce_depth_m - 1e-6)
    assert_safe_abort(rig, cmds, "overrun")


def test_abort_when_the_pierce_move_ends_before_any_contact():
    rig = Rig()
    pierce = rig.to_pierce_move()
    assert rig.finish(pierce) == [] and rig.sm.phase is Phase.APPROACH
    rig.vz, rig.motion = 0.0, 0
    cmds = rig.step(0.0, z=pierce.target_m[2])
    assert_safe_abort(rig, cmds, "no contact")


def test_a_puncture_seen_only_after_the_pierce_move_ended_is_a_normal_run():
    rig = Rig()
    pierce = rig.to_pierce()
    for f in np.linspace(30e-6, 200e-6, 50):       # late samples from above the move's end
        rig.step(f, z=rig.z - 1e-6)
    assert rig.finish(pierce) == []
    cmds = []
    while rig.sm.phase is Phase.PIERCE:
        cmds += rig.step(5e-6, z=rig.z - 1e-6)
    assert rig.sm.phase is Phase.PUNCTURED
    (retract,) = moves(cmds)
    rig.accept([retract])
    rig.finish(retract)
    assert rig.sm.phase is Phase.DONE


def test_start_without_a_needle_state_aborts_with_a_stop():
    sm = InjectionSupervisor()
    cmds = sm.start(0.0)
    assert sm.phase is Phase.ABORTED and "needle state" in sm.reason
    assert [type(c) for c in cmds] == [StopCommand]


def test_failed_safe_retract_stops_and_stays_aborted():
    rig = Rig()
    rig.to_pierce_move()
    cmds = rig.step(1.0, noise=0.0)
    (retract,) = moves(cmds)
    again = rig.sm.on_move_rejected(rig.t, retract.move_id, "out of range")
    assert [type(c) for c in again] == [StopCommand]
    assert rig.sm.phase is Phase.ABORTED and not rig.sm.safe_retract_complete


# ---------------------------------------------------------------- input checks
def test_time_must_not_go_backwards():
    sm = InjectionSupervisor()
    sm.on_needle_state(1.0, 0.0)
    with pytest.raises(ParameterError) as exc:
        sm.on_force(0.5, 0.0)
    assert exc.value.name == "time_s" and exc.value.unit == "s"


@pytest.mark.parametrize("kwargs", [dict(z_m=math.nan), dict(z_m=0.0, vz_m_s=math.inf)])
def test_bad_needle_state_is_rejected(kwargs):
    with pytest.raises(ParameterError):
        InjectionSupervisor().on_needle_state(0.0, **kwargs)


def test_bad_force_is_rejected():
    with pytest.raises(ParameterError) as exc:
        InjectionSupervisor().on_force(0.0, "lots")
    assert exc.value.name == "force_N"


def test_a_late_force_sample_is_placed_where_the_needle_was_when_it_was_taken():
    rig = Rig()
    rig.to_pierce_move()
    z_taken = rig.z - 2e-6
    rig.z = z_taken - 30e-6                # the needle moved on before the samples arrived
    rig.sm.on_needle_state(rig.t, rig.z)
    for _ in range(rig.sm.p.contact_samples):
        rig.t += DT
        rig.sm.on_force(rig.t, 20e-6, z_m=z_taken)
    assert rig.sm.phase is Phase.PIERCE
    assert rig.sm.contact_position_m == z_taken


@pytest.mark.parametrize("passed", [False, True])
def test_early_stop_needs_the_prediction_passed_and_a_force_drop(passed):
    """
    With early_stop a drop of a few noise deviations (far from the full drop to half the peak)
    ends the pierce only when the live estimate puts the puncture above the tip with 99 %; the
    same drop with the prediction still ahead of the tip, or the option off, goes on.
    """
    for early in (False, True):
        rig = Rig(early_stop=early)
        rig.to_pierce()
        for f in np.linspace(30e-6, 200e-6, 80):
            rig.step(f, z=rig.z - 1e-6)
        z_tip = rig.z
        # predicted puncture 3 um above the tip (interval +-1 um) or 3 um below it
        z_p = z_tip + (3e-6 if passed else -3e-6)
        assert rig.sm.on_estimate(rig.t, z_p, z_p - 1e-6, z_p + 1e-6) == []
        sigma = rig.sm.noise_force_N
        cmds = []
        for _ in range(5):             # 10 noise deviations below the peak, 95 % of it
            cmds += rig.step(200e-6 - 10 * sigma, z=rig.z, noise=0.0)
        stopped = rig.sm.phase is Phase.PUNCTURED
        assert stopped == (early and passed)
        if stopped:
            assert "early stop" in rig.sm.reason and isinstance(cmds[0], StopCommand)
            assert rig.sm.puncture_position_m == pytest.approx(z_tip)
    # NaN (no prediction) is ignored
    rig = Rig(early_stop=True)
    assert rig.sm.on_estimate(0.0, math.nan, math.nan, math.nan) == []
    assert rig.sm._predicted is None


@pytest.mark.parametrize("what", ["force sample", "needle state"])
def test_a_run_that_judges_old_inputs_aborts_and_names_the_limit(what):
    # a supervisor that falls behind its 1 kHz streams would judge samples taken long ago (a
    # backlog): contact, puncture and the stop would all come late; it aborts instead
    rig = Rig()
    rig.to_contact()
    limit = rig.sm.p.max_input_age_s
    rig.t += DT
    fresh = rig.t - 0.5 * limit
    assert rig.sm.on_needle_state(rig.t, rig.z, rig.vz, motion=rig.motion,
                                  sample_time_s=fresh) == []
    assert rig.sm.on_force(rig.t, 25e-6, z_m=rig.z, sample_time_s=fresh) == []
    assert rig.sm.phase is Phase.PIERCE
    old = rig.t - 1.5 * limit
    if what == "force sample":
        cmds = rig.sm.on_force(rig.t, 25e-6, z_m=rig.z, sample_time_s=old)
    else:
        cmds = rig.sm.on_needle_state(rig.t, rig.z, rig.vz, motion=rig.motion,
                                      sample_time_s=old)
    assert_safe_abort(rig, cmds, "inputs late", what, "max_input_age_s")
    assert any(m.purpose.startswith("retract") for m in moves(cmds))
    # once aborted (the retract runs), old inputs are no reason for anything more
    assert not rig.sm.input_late(rig.t, old)


def test_old_inputs_are_judged_only_while_the_run_drives_the_needle():
    rig = Rig()
    assert not rig.sm.input_late(10.0, 0.0)           # idle: nothing is commanded
    rig.to_pierce_move()
    assert rig.sm.input_late(rig.t, rig.t - 2 * rig.sm.p.max_input_age_s)
    assert not rig.sm.input_late(rig.t, rig.t - 0.5 * rig.sm.p.max_input_age_s)
    assert not rig.sm.input_late(rig.t, math.nan)    # no stamp known: the timeouts judge


def test_a_noise_excursion_over_the_contact_threshold_is_not_a_puncture():
    # a bump of the filtered noise just over the contact threshold trips the online contact;
    # when it falls back (and dips below the baseline) the membrane has not broken: no peak
    # that small (relative to the noise) is a loaded membrane
    rig = Rig(seed=3)
    rig.to_pierce_move(baseline_samples=400, noise=1.5e-6)      # the demo's sensor noise
    sigma = rig.sm.noise_force_N
    threshold = rig.sm.contact_threshold_N - rig.sm.baseline_force_N
    # the case the k-sigma rule is for: the bump clears every other floor of the peak
    assert rig.sm.p.puncture_min_peak_N < threshold < rig.sm.p.puncture_min_peak_k_sigma * sigma
    bump = threshold + 0.5 * sigma
    k = rig.sm.p.contact_samples + 3
    shape = np.concatenate([np.full(k, bump), np.linspace(bump, -2 * sigma, 10),
                            np.full(20, -2 * sigma)])
    for f in shape:
        rig.step(f, z=rig.z - 1e-6, noise=0.0)
    assert math.isfinite(rig.sm.contact_position_m)       # the contact fired
    assert rig.sm.phase is Phase.PIERCE and not math.isfinite(rig.sm.puncture_position_m)
    # a real loading of the membrane well above the noise, then its breakage, is a puncture
    for f in np.linspace(0.0, 30 * sigma, 60):
        rig.step(f, z=rig.z - 1e-6, noise=0.0)
    for _ in range(rig.sm.p.puncture_samples + 1):
        rig.step(0.0, z=rig.z - 1e-6, noise=0.0)
    assert rig.sm.phase is not Phase.PIERCE and math.isfinite(rig.sm.puncture_position_m)
    assert rig.sm.puncture_force_N == pytest.approx(30 * sigma)     # the peak sample
