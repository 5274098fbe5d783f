"""Full injections in simulated time: stage + cell + PVDF chain + supervisor, and the MCAP log."""

import json

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.sensing import SensorParameters
from cell_injection.supervision.parameters import SupervisorParameters
from cell_injection.supervision.simulate import simulate_injection
from cell_injection.supervision.state_machine import Phase

from cell_injection.mechanics import CellModel
from cell_injection.sensing.cell_contact import SimulatedCell, default_critical_stress_Pa

SENSOR = SensorParameters()
DEFAULTS = SupervisorParameters()


def make_cell():
    """The simulated zebrafish cell over the real default model (its master curve is cached)."""
    return SimulatedCell(CellModel.preset("zebrafish"), cell_top_z_m=0.0,
                         critical_stress_Pa=default_critical_stress_Pa())


@pytest.fixture(scope="module")
def run_1mm_s():
    return simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=1)


@pytest.fixture(scope="module")
def run_2mm_s():
    return simulate_injection(cell=make_cell(), pierce_velocity_m_s=2e-3, seed=1)


def contact_bound_m(run, model, v_slow):
    """
    How far below the true contact the supervisor may place it, from the model and the sensor.

    The force must first exceed the threshold (k sigma of the estimated noise, at least the floor)
    plus a few noise deviations; the 20 Hz filter then delays it by its group delay.
    """
    sigma = run.status.noise_force_N
    need = max(DEFAULTS.contact_k_sigma * sigma, DEFAULTS.contact_force_floor_N) + 4 * sigma
    lo, hi = 0.0, 200e-6
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if model.force_N(mid, v_slow) < need else (lo, mid)
    return hi + v_slow * (SENSOR.lowpass_delay_s() + 0.01)


def test_full_injection_at_1mm_s_reaches_done(run_1mm_s):
    r = run_1mm_s
    assert r.final_phase is Phase.DONE and not r.timed_out
    assert [tr.to_phase for tr in r.transitions] == [
        Phase.APPROACH, Phase.CONTACT, Phase.PIERCE, Phase.PUNCTURED, Phase.RETRACT, Phase.DONE]
    # the needle is back at the retract height, at rest
    assert r.tip_z_m[-1] == pytest.approx(DEFAULTS.retract_height_m, abs=1e-6)
    assert r.velocity_m_s[-1] == 0.0


def test_contact_is_detected_just_below_the_true_contact(run_1mm_s):
    r = run_1mm_s
    i = r.true_contact_index
    true_z = 0.0                       # cell top
    assert r.time_s[i] < r.transition_time_s(Phase.CONTACT)
    z = r.status.contact_position_m
    # one constant velocity from the standoff: the cell is touched at the pierce velocity
    bound = contact_bound_m(r, make_cell().model, DEFAULTS.pierce_velocity_m_s)
    assert true_z - bound <= z < true_z


def test_puncture_is_detected_after_the_true_breakage(run_1mm_s):
    r = run_1mm_s
    i = r.true_puncture_index
    assert i is not None
    t_true, t_seen = r.time_s[i], r.transition_time_s(Phase.PUNCTURED)
    assert t_true < t_seen < t_true + 5 * SENSOR.lowpass_delay_s() + 0.02
    # the reported puncture (the force peak) is at the breakage, late by the filter lag at most
    d_seen = r.status.contact_position_m - r.status.puncture_position_m
    d_true = r.true_puncture_deformation_m
    lag_m = 1e-3 * (SENSOR.lowpass_delay_s() + 0.01)
    contact_err = -r.status.contact_position_m
    assert d_true - contact_err - 2e-6 <= d_seen <= d_true + lag_m
    # the filtered peak trails the true force at breakage by the force gained over the filter
    # delay, give or take a few noise deviations
    model = make_cell().model
    trail = model.force_N(d_true, 1e-3) - model.force_N(
        d_true - 1e-3 * SENSOR.lowpass_delay_s(), 1e-3
    )
    sigma = r.status.noise_force_N
    assert r.true_puncture_force_N - trail - 4 * sigma <= r.status.puncture_force_N \
        <= r.true_puncture_force_N + 4 * sigma


def test_pierce_runs_at_the_commanded_velocity(run_1mm_s):
    r = run_1mm_s
    pierce = r.phase == int(Phase.PIERCE)
    v = -r.velocity_m_s[pierce]
    # after the short ramp from rest at the standoff (above the cell), it cruises at 1 mm/s
    assert np.median(v) == pytest.approx(1e-3, rel=1e-9)
    assert np.all(v <= 1e-3 * (1 + 1e-9))


def _contact_interval(r):
    i, k = r.true_contact_index, r.true_puncture_index
    assert i is not None and k is not None and i < k
    return slice(i, k)


@pytest.mark.parametrize("kw", [{"pierce_velocity_m_s": 0.2e-3}, {"pierce_velocity_m_s": 2e-3},
                                {"pierce_acceleration_m_s2": 1e-3},
                                {"pierce_acceleration_m_s2": 10e-3}])
def test_the_motion_over_the_whole_contact_interval_is_the_label(kw):
    """
    The paper's protocol: one constant velocity (or acceleration) through the contact and the
    puncture; the online contact detection changes nothing in the motion.
    """
    r = simulate_injection(cell=make_cell(), seed=4, **kw)
    assert r.final_phase is Phase.DONE, r.status.reason
    w = _contact_interval(r)
    if "pierce_velocity_m_s" in kw:
        v = kw["pierce_velocity_m_s"]
        np.testing.assert_allclose(-r.velocity_m_s[w], v, rtol=1e-9)
        assert np.all(r.motion[w] == 1)
    else:
        a = kw["pierce_acceleration_m_s2"]
        np.testing.assert_allclose(-r.acceleration_m_s2[w], a, rtol=1e-9)
        assert np.all(r.motion[w] == 2)
        # from rest at the standoff: v^2 = 2 a s over the path from the standoff
        s = DEFAULTS.standoff_m - r.true_tip_z_m[w]
        np.testing.assert_allclose(r.velocity_m_s[w] ** 2, 2 * a * s, rtol=1e-9)
    # the needle state the supervisor saw at the online contact is the same motion
    t_c = r.transition_time_s(Phase.CONTACT)
    j = int(np.searchsorted(r.time_s, t_c))
    assert w.start < j < w.stop


def test_a_speed_cap_reached_before_the_puncture_ends_the_run_with_its_reason():
    r = simulate_injection(cell=make_cell(), pierce_acceleration_m_s2=10e-3, seed=1,
                           supervisor={"pierce_max_velocity_m_s": 0.8e-3})
    assert r.final_phase is Phase.ABORTED
    assert "not as labelled" in r.status.reason and "motion code 1" in r.status.reason


def test_a_faster_pierce_breaks_at_a_smaller_deformation(run_1mm_s, run_2mm_s):
    assert run_2mm_s.final_phase is Phase.DONE
    assert run_2mm_s.true_puncture_deformation_m < 0.8 * run_1mm_s.true_puncture_deformation_m
    seen = [
        r.status.contact_position_m - r.status.puncture_position_m for r in (run_1mm_s, run_2mm_s)
    ]
    assert seen[1] < seen[0]


def test_constant_acceleration_pierce():
    r = simulate_injection(cell=make_cell(), pierce_acceleration_m_s2=5e-3, seed=2)
    assert r.final_phase is Phase.DONE
    pierce = r.phase == int(Phase.PIERCE)
    a = -r.acceleration_m_s2[pierce]
    assert np.median(a) == pytest.approx(5e-3, rel=1e-9)
    v = -r.velocity_m_s[pierce]
    assert np.all(np.diff(v) > 0)         # speeding up all through the pierce


def test_same_seed_same_run_other_seed_other_noise():
    a = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=5, max_duration_s=2.0)
    b = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=5, max_duration_s=2.0)
    c = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=6, max_duration_s=2.0)
    assert np.array_equal(a.force_N, b.force_N) and np.array_equal(a.phase, b.phase)
    n = min(len(a.force_N), len(c.force_N))
    assert not np.array_equal(a.force_N[:n], c.force_N[:n])


def test_abort_on_force_timeout_retracts():
    base = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=1)
    t_drop = base.transition_time_s(Phase.CONTACT) + 0.05     # mid-pierce
    r = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=1,
                           force_dropout_s=t_drop)
    assert r.final_phase is Phase.ABORTED and "timeout" in r.status.reason
    t_abort = r.transition_time_s(Phase.ABORTED)
    assert t_abort == pytest.approx(t_drop + DEFAULTS.force_timeout_s, abs=2e-3)
    assert r.tip_z_m[-1] == pytest.approx(DEFAULTS.retract_height_m, abs=1e-6)
    # stopped within the timeout's travel plus the braking distance
    deepest = r.tip_z_m.min()
    z_drop = r.tip_z_m[np.searchsorted(r.time_s, t_drop)]
    assert (
        z_drop - deepest
        <= 1e-3 * (DEFAULTS.force_timeout_s + 2e-3) + (1e-3) ** 2 / (2 * 5e-2) + 1e-6
    )


def test_abort_on_force_above_the_safety_limit_before_puncture():
    cell = make_cell()
    limit = 0.5 * cell.model.force_N(220e-6, 1e-3)     # half the puncture force at 1 mm/s
    r = simulate_injection(cell=cell, pierce_velocity_m_s=1e-3, seed=1,
                           supervisor={"max_force_N": limit})
    assert r.final_phase is Phase.ABORTED and "safety limit" in r.status.reason
    # the membrane did not break: the stop came first (a withdrawn needle does not stiffen the
    # simulated cell, so the retract cannot break it either)
    assert r.true_puncture_index is None
    i = np.searchsorted(r.time_s, r.transition_time_s(Phase.ABORTED))
    assert r.force_N[i] > limit and np.all(r.force_N[:i] <= limit)
    # the true force overshoots the limit only by the filter lag and the braking distance
    assert r.true_force_N.max() < 1.5 * limit
    assert r.tip_z_m[-1] == pytest.approx(DEFAULTS.retract_height_m, abs=1e-6)


def test_abort_when_the_stage_rejects_the_pierce():
    # stage max: 5 mm/s (a steep ramp, so that the supervisor's own ramp check passes)
    r = simulate_injection(cell=make_cell(), pierce_velocity_m_s=10e-3, seed=1,
                           supervisor={"pierce_ramp_acceleration_m_s2": 1.0})
    assert r.final_phase is Phase.ABORTED
    assert "rejected" in r.status.reason and "velocity_m_s" in r.status.reason
    assert not r.punctured.any()
    assert r.tip_z_m[-1] == pytest.approx(DEFAULTS.retract_height_m, abs=1e-6)


def test_bad_arguments_are_parameter_errors():
    with pytest.raises(ParameterError, match="start_z_m"):
        simulate_injection(cell=make_cell(), start_z_m=-1e-3)
    with pytest.raises(ParameterError, match="pierce_acceleration_m_s2"):
        simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3,
                           pierce_acceleration_m_s2=1e-3)
    with pytest.raises(ParameterError, match="pierce_velocity_m_s"):
        simulate_injection(cell=make_cell(), pierce_velocity_m_s=-1e-3)


def test_mcap_log_matches_the_run(tmp_path):
    pytest.importorskip("mcap_ros2")
    from cell_injection.recording.reader import read_log

    path = tmp_path / "sim"
    r = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=3, log_path=path)
    log = read_log(path)
    assert not log.recovered
    assert len(log.needle) == len(r.time_s) and len(log.force) == len(r.time_s)
    assert np.array_equal(log.needle.z_m, r.tip_z_m)
    assert np.array_equal(log.force.force_N, r.force_N)
    assert log.topics["/injection_force"].type_name == "geometry_msgs/msg/WrenchStamped"
    np.testing.assert_array_equal(log.truth.stamp_ns, log.force.stamp_ns)
    assert np.array_equal(log.truth.true_force_N, r.true_force_N)
    assert np.array_equal(log.truth.deformation_m, r.deformation_m)
    assert np.array_equal(log.truth.filtered_voltage_V, r.filtered_voltage_V)
    assert log.truth.punctured.any() and log.truth.in_contact.any()
    phases = list(log.status.phase_name)
    for name in ("approach", "contact", "pierce", "punctured", "retract", "done"):
        assert name in phases
    assert log.status.phase[-1] == int(Phase.DONE)
    # the records of the supervisor node's log: its own and one per peer node
    assert set(log.metadata) == {"supervisor", "stage", "sensor", "model"}
    assert json.loads(log.metadata["sensor"]["cell_top_z_m"]) == 0.0
    assert json.loads(log.metadata["sensor"]["cell_radius_um"]) == pytest.approx(500.0)
    assert json.loads(log.metadata["stage"]["initial_position_m"])[2] == pytest.approx(2e-3)
    assert json.loads(log.metadata["supervisor"]["pierce_velocity_m_s"]) == pytest.approx(1e-3)
    assert json.loads(log.metadata["sensor"]["seed"]) == 3
    assert json.loads(log.metadata["sensor"]["sensitivity_N_per_V"]) == SENSOR.sensitivity_N_per_V


def test_campaign_writes_one_log_per_run(tmp_path):
    from cell_injection.supervision.simulate import simulate_campaign

    runs = simulate_campaign(tmp_path, velocities_mm_s=(1.0, 2.0), accelerations_mm_s2=(8.0,),
                             cell=make_cell(), seed=10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a8mm_s2", "v1mm_s", "v2mm_s"]
    assert all(r.final_phase is Phase.DONE for r in runs)
    assert [r.metadata["sensor"]["seed"] for r in runs] == [10, 11, 12]
    # the slower injection breaks deeper (Eq. (27): C1 grows with v)
    assert runs[0].true_puncture_deformation_m > runs[1].true_puncture_deformation_m


# --- planned injections (pierce_mode "planned") ------------------------------------------------
def _planned(profile):
    return {"pierce_mode": "planned", "planned_velocity_m_s": profile.cruise_velocity_m_s,
            "planned_acceleration_m_s2": profile.acceleration_m_s2,
            "planned_jerk_m_s3": profile.jerk_m_s3}


@pytest.mark.parametrize("vc, acc, jerk", [(3.0868e-3, 40.467e-3, 0.75427),   # cruise at breakage
                                           (3e-3, 20e-3, 0.3)])                # still speeding up
def test_planned_pierce_breaks_the_cell_where_the_plan_predicts(vc, acc, jerk):
    """
    The supervisor sends the S-curve as a sampled trajectory, the stage simulator executes it:
    over the contact interval the needle moves at the plan's speed for its travel, and the cell
    breaks at the planner's deformation, less at most one sample's travel (the 1 kHz loop sees
    the breakage at the first sample past it); the force at puncture as the planner's within
    the same travel's worth of the force curve.
    """
    from cell_injection.analysis.live import PunctureCriterion
    from cell_injection.motion.planning import InjectionPlanner, SCurve

    cell = make_cell()
    profile = SCurve(vc, acc, jerk)
    planner = InjectionPlanner(cell.model, PunctureCriterion.of_cell(cell),
                               standoff_m=DEFAULTS.standoff_m)
    pred = planner.evaluate(profile)
    assert pred.puncture_deformation_m > 0
    r = simulate_injection(cell=cell, supervisor=_planned(profile), seed=2)
    assert r.final_phase is Phase.DONE, r.status.reason
    w = _contact_interval(r)
    travel = DEFAULTS.standoff_m - r.true_tip_z_m[w]
    t, s, v = profile.sampled(DEFAULTS.standoff_m + DEFAULTS.search_depth_m
                              + DEFAULTS.max_pierce_depth_m, 1e-5)
    np.testing.assert_allclose(-r.velocity_m_s[w], np.interp(travel, s, v), rtol=1e-6)
    accelerating = -r.acceleration_m_s2[w] > 1e-7      # (rounding of the cubic in the cruise)
    assert np.all(r.motion[w][accelerating] == 2) and np.all(r.motion[w][~accelerating] == 1)
    if acc == 20e-3:
        assert pred.puncture_acceleration_m_s2 > 0 and accelerating[-1]
    d_sim, d_pred = r.true_puncture_deformation_m, pred.puncture_deformation_m
    step = pred.puncture_velocity_m_s * 1e-3
    assert d_pred * (1 - 2e-3) - step <= d_sim <= d_pred * (1 + 2e-3)
    assert abs(d_sim / d_pred - 1) < 0.05
    f_slope = (cell.model.force_N(d_pred, pred.puncture_velocity_m_s)
               - cell.model.force_N(d_pred - step, pred.puncture_velocity_m_s))
    assert pred.puncture_force_N * (1 - 5e-3) - 2 * f_slope <= r.true_puncture_force_N \
        <= pred.puncture_force_N * (1 + 5e-3)


def test_planned_pierce_too_long_for_the_pierce_move_aborts_naming_it():
    """A ramp (and its mirror braking to rest) longer than the pierce move: no move, a reason."""
    from cell_injection.motion.planning import SCurve

    r = simulate_injection(cell=make_cell(), seed=1, supervisor=_planned(SCurve(5e-3, 1e-3, 0.01)))
    assert r.final_phase is Phase.ABORTED
    assert "planned pierce does not fit" in r.status.reason and "length_m" in r.status.reason
    assert r.true_contact_index is None


def test_status_carries_the_live_estimate_summary():
    """
    Before any estimate with numbers the summary is NaN; once the puncture is predicted the
    status carries it, and the probability of having passed it follows the tip: about 0 while
    the tip is far above the predicted puncture, about 1 well below it.
    """
    r = simulate_injection(cell=make_cell(), pierce_velocity_m_s=1e-3, seed=1, estimate_rate_Hz=50)
    assert r.final_phase is Phase.DONE
    ok = [e for _, e in r.estimates if e.ok]
    assert ok
    st = r.status
    assert st.predicted_puncture_position_m == ok[-1].puncture_position_m
    assert 0.0 <= st.puncture_probability <= 1.0
    from cell_injection.supervision.state_machine import InjectionSupervisor
    sm = InjectionSupervisor(expected_cell_top_z_m=0.0)
    assert np.isnan(sm.status().predicted_puncture_position_m)
    assert np.isnan(sm.status().puncture_probability)
    sm.on_needle_state(0.0, 1e-4)
    sm.on_force(0.0, 0.0, z_m=1e-4)
    sm.on_estimate(0.0, -1e-4, -1.1e-4, -0.9e-4)
    assert sm.status().predicted_puncture_position_m == -1e-4
    assert sm.status().puncture_probability < 1e-6
    sm.on_force(0.001, 0.0, z_m=-1.2e-4)       # 20 um below, the lower half-interval 10 um
    from scipy.stats import norm
    expected = norm.cdf(20 / (10 / 1.96))
    assert sm.status().puncture_probability == pytest.approx(expected, rel=1e-6)
