"""The injection planner (cell_injection.motion.planning) on small fast cases."""

import math

import numpy as np
import pytest
from scipy import signal

from cell_injection.analysis.live import PunctureCriterion
from cell_injection.errors import ParameterError
from cell_injection.mechanics import CellModel
from cell_injection.motion.planning import (KIND_CONSTANT_ACCELERATION, KIND_CONSTANT_VELOCITY,
                                            InjectionPlanner, PlanLimits, SCurve,
                                            VibrationMode)
from cell_injection.motion.profiles import Motion
from cell_injection.sensing.cell_contact import (SimulatedCell,
                                                 rate_law_acceleration)

SMALL = dict(n_velocity=8, n_acceleration=4, n_jerk=3)


@pytest.fixture(scope="module")
def model():
    return CellModel.preset("zebrafish")


def planner(model, **kw):
    cell = SimulatedCell(model, cell_top_z_m=0.0)
    return InjectionPlanner(model, PunctureCriterion.of_cell(cell), time_step_s=1e-3, **kw)


@pytest.fixture(scope="module")
def planned(model):
    p = planner(model)
    return p, p.plan(**SMALL), p.best_constant_velocity(n=16), p.best_constant_acceleration(n=16)


@pytest.mark.parametrize("zeta", [0.02, 0.3])
def test_vibration_step_response_is_the_analytic_one(zeta):
    """
    A step of the stage acceleration: the discretised mode at the sample times against the
    closed form, and against the static deflection and first overshoot of a second-order mode.
    """
    mode = VibrationMode(37.0, zeta)
    dt = 7.3e-4                                   # not commensurate with the period
    t = np.arange(0.0, 0.6, dt)
    a0 = 0.03
    x = mode.response_m(np.full(t.size, a0), dt)
    w = 2 * math.pi * 37.0
    wd = w * math.sqrt(1 - zeta ** 2)
    exact = -a0 / w ** 2 * (1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / math.sqrt(
        1 - zeta ** 2) * np.sin(wd * t)))
    assert np.max(np.abs(x - exact)) < 1e-9 * a0 / w ** 2
    # first peak at pi / wd: overshoot exp(-zeta pi / sqrt(1 - zeta^2)) of the static deflection
    fine = np.linspace(0.0, 2 * math.pi / wd, 20001)
    y = mode.step_response_m(fine, a0)
    static = a0 / w ** 2
    assert -y.min() == pytest.approx(static * (1 + math.exp(-zeta * math.pi / math.sqrt(
        1 - zeta ** 2))), rel=1e-6)
    assert mode.step_response_m(60.0, a0) == pytest.approx(-static, rel=1e-9)


def test_vibration_of_a_jerk_ramp_converges_at_second_order():
    """
    Midpoint-sampled input (the planner's use) for a ramp of the acceleration: the error
    against scipy's continuous-time simulation with a fine first-order hold falls as dt^2.
    """
    mode = VibrationMode(40.0, 0.05)
    w, z = mode.omega_rad_s, mode.damping_ratio
    sys = signal.lti([-1.0], [1.0, 2 * z * w, w * w])
    T = 0.1
    tf = np.linspace(0.0, T, 200001)
    ref = signal.lsim(sys, 2.0 * tf, tf)[1][-1]
    errs = []
    for dt in (2e-3, 1e-3, 5e-4):
        t = np.arange(0.0, T + dt / 2, dt)
        x = mode.response_m(2.0 * (t + 0.5 * dt), dt)
        errs.append(abs(x[-1] - ref))
    assert errs[1] / errs[0] == pytest.approx(0.25, abs=0.06)
    assert errs[2] / errs[1] == pytest.approx(0.25, abs=0.06)


def test_plan_never_violates_the_limits(planned):
    p, plan, cv, ca = planned
    lim = p.limits
    for r in (plan, cv, ca):
        assert r.feasible, r.reason
        s = r.samples
        # the profile's own kinematics, checked by finite differences of a fine resampling
        t = np.linspace(0.0, r.puncture_time_s, 20001)
        pos = r.profile.state(t)[0]
        h = t[1] - t[0]
        v = np.gradient(pos, h)
        a = np.gradient(v, h)
        jerk = np.diff(a[2:-2]) / h
        assert v.max() <= lim.max_velocity_m_s * (1 + 1e-6)
        assert np.abs(a[2:-2]).max() <= lim.max_acceleration_m_s2 * (1 + 1e-3)
        assert np.abs(jerk).max() <= lim.max_jerk_m_s3 * (1 + 1e-2)
        assert np.all(np.diff(pos) >= 0)
        # the vibration in the cell, recomputed by scipy's continuous simulation
        w, z = p.mode.omega_rad_s, p.mode.damping_ratio
        sys = signal.lti([-1.0], [1.0, 2 * z * w, w * w])
        acc = r.profile.state(t)[2]
        x = signal.lsim(sys, acc, t)[1]
        in_cell = pos >= p.standoff_m - p.contact_margin_m
        assert np.abs(x[in_cell]).max() <= p.max_vibration_m * 1.01
        assert r.max_vibration_m == pytest.approx(np.abs(x[in_cell]).max(), rel=0.03)
        assert s["time_s"][-1] <= r.puncture_time_s + p.time_step_s


def test_plan_is_no_worse_than_the_constant_profiles(planned):
    p, plan, cv, ca = planned
    assert plan.puncture_deformation_m <= cv.puncture_deformation_m
    assert plan.puncture_deformation_m <= ca.puncture_deformation_m
    # the constant velocity is one speed over the whole contact; the constant acceleration
    # breaks while still accelerating
    assert cv.kind == KIND_CONSTANT_VELOCITY and cv.profile.ramp_end_s < cv.contact_time_s
    assert ca.kind == KIND_CONSTANT_ACCELERATION
    assert ca.puncture_acceleration_m_s2 == pytest.approx(ca.profile.peak_acceleration_m_s2)


def test_predicted_puncture_is_where_the_simulated_cell_breaks(model, planned):
    """
    The simulated cell (its own step function) pressed along the plan breaks at the planned
    deformation and force.
    """
    p, plan, cv, ca = planned
    for r in (plan, cv, ca):
        cell = SimulatedCell(model, cell_top_z_m=0.0)
        dt = 2e-6
        t = np.arange(0.0, r.puncture_time_s * 1.05, dt)
        s, v, a, _ = r.profile.state(t)
        # the needle descends from the standoff above the cell top (z = 0); the acceleration
        # enters the rate law (the planner's default), as in a constant-acceleration pierce
        for k in np.flatnonzero(s >= p.standoff_m):
            acc = rate_law_acceleration(max(a[k], 0.0), Motion.CONSTANT_ACCELERATION)
            if cell.step(p.standoff_m - s[k], v[k], acc, time_s=t[k]).punctured:
                break
        assert cell.punctured
        assert cell.puncture_deformation_m == pytest.approx(r.puncture_deformation_m, rel=2e-3)
        assert cell.puncture_force_N == pytest.approx(r.puncture_force_N, rel=5e-3)


def test_a_tighter_vibration_bound_never_helps(model):
    loose = planner(model, max_vibration_m=0.8e-6).plan(**SMALL)
    tight = planner(model, max_vibration_m=0.2e-6).plan(**SMALL)
    assert loose.feasible and tight.feasible
    assert tight.max_vibration_m <= 0.2e-6
    assert tight.puncture_deformation_m >= loose.puncture_deformation_m


def test_bad_input_is_named(model):
    with pytest.raises(ParameterError, match="damping_ratio"):
        VibrationMode(40.0, 1.0)
    with pytest.raises(ParameterError, match="max_jerk_m_s3"):
        PlanLimits(max_jerk_m_s3=0.0)
    with pytest.raises(ParameterError, match="contact_margin_m"):
        planner(model, standoff_m=10e-6, contact_margin_m=20e-6)
    p = planner(model)
    r = p.evaluate(SCurve(10e-3, 0.01, 1.0))
    assert not r.feasible and "limit" in r.reason


def test_plan_command(capsys):
    """
    `cell-injection plan --json`: three profiles, the plan first and least deforming; a bad
    mode is refused with its name.
    """
    import json

    from cell_injection.cli import main

    assert main(["plan", "--mode-damping", "1.5"]) == 2
    assert "damping_ratio" in capsys.readouterr().err
    assert main(["plan", "--json", "--max-vibration-um", "0.4"]) == 0
    doc = json.loads(capsys.readouterr().out)
    kinds = [p["kind"] for p in doc["plans"]]
    assert kinds == ["planned", KIND_CONSTANT_VELOCITY, KIND_CONSTANT_ACCELERATION]
    d = [p["puncture_deformation_um"] for p in doc["plans"]]
    assert d[0] <= min(d[1:])
    assert all(p["max_vibration_um"] <= 0.4 for p in doc["plans"])


def test_of_equal_deformations_the_plan_ends_its_ramp_longest_before_the_puncture(planned):
    """
    Many ramps reach the same cruise before the puncture (a tie in the deformation): the plan
    is the one whose acceleration has died out longest before it; a smaller deformation still
    wins whatever its margin.
    """
    from cell_injection.motion.planning import _better

    p, plan, _, _ = planned
    prof = plan.profile
    assert plan.puncture_time_s > prof.ramp_end_s and plan.puncture_acceleration_m_s2 == 0.0

    def rec(d, t_p, ramp_end_s):
        return {"puncture_deformation_m": d, "puncture_time_s": t_p,
                "profile": SCurve(3e-3, 3e-3 * 2 / ramp_end_s, 1e6)}   # ramp ~ ramp_end_s

    early, late = rec(1e-4, 0.2, 0.05), rec(1e-4, 0.2, 0.15)
    assert _better(early, late, "planned") and not _better(late, early, "planned")
    assert _better(rec(0.99e-4, 0.2, 0.15), early, "planned")
    assert not _better(early, late, KIND_CONSTANT_ACCELERATION)
    # the grid's tied profiles at the plan's cruise speed: none ends its ramp earlier
    lim = p.limits
    vc = prof.cruise_velocity_m_s
    for a in np.geomspace(lim.max_acceleration_m_s2 / 50, lim.max_acceleration_m_s2, 4):
        for j in np.geomspace(lim.max_jerk_m_s3 / 20, lim.max_jerk_m_s3, 3):
            o = p.evaluate(SCurve(vc, a, j))
            if o.feasible and abs(o.puncture_deformation_m / plan.puncture_deformation_m - 1) \
                    <= 1e-6:
                assert o.puncture_time_s - o.profile.ramp_end_s <= \
                    plan.puncture_time_s - prof.ramp_end_s + 1e-9
