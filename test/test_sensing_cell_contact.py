"""The simulated cell: contact, rate law policy, stress-criterion breakage, relaxation, reach."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.sensing.cell_contact import (
    DEFAULT_BREAK_DEFORMATION_M,
    REASON_CRITICAL_STRESS,
    REASON_OUT_OF_REACH,
    SimulatedCell,
    critical_stress_for,
    injection_rate,
    rate_law_acceleration,
)

sys.path.insert(0, str(Path(__file__).parent))
from sensing_fakes import FakeCellModel  # noqa: E402

TOP = 1.0e-3          # cell top z [m]
DT = 1e-3


def press(cell, speed_m_s, start_gap_m=20e-6, max_steps=20000):
    """Drive the needle down at constant speed until the membrane breaks (bounded)."""
    out = []
    for k in range(max_steps):
        z = TOP + start_gap_m - speed_m_s * k * DT
        r = cell.step(z, speed_m_s, 0.0)
        out.append((z, r))
        if r.punctured:
            break
    return out


def test_no_force_before_contact_and_model_force_after():
    model = FakeCellModel()
    cell = SimulatedCell(model, TOP, critical_stress_Pa=1e9)
    r = cell.step(TOP + 5e-6, 1e-3, 0.0)
    assert r.true_force_N == 0.0 and not r.in_contact and r.deformation_m == 0.0
    assert r.c1_Pa == pytest.approx(model.c1_Pa(1e-3, 0.0))
    r = cell.step(TOP, 1e-3, 0.0)                 # touching is not pressing
    assert r.true_force_N == 0.0 and not r.in_contact
    d = 100e-6
    r = cell.step(TOP - d, 1e-3, 0.0)
    assert r.in_contact and r.deformation_m == pytest.approx(d)
    assert r.true_force_N == pytest.approx(model.force_N(d, 1e-3, 0.0), rel=1e-12)
    assert r.max_stress_Pa == pytest.approx(model.max_stress_Pa(d, 1e-3, 0.0), rel=1e-12)
    assert r.true_force_N > cell.step(TOP - d / 2, 1e-3, 0.0).true_force_N > 0


def test_membrane_breaks_where_the_stress_reaches_the_criterion():
    model = FakeCellModel()
    critical = 0.5e6
    run = press(SimulatedCell(model, TOP, critical_stress_Pa=critical), 1e-3)
    z_break, r_break = run[-1]
    assert r_break.punctured and r_break.puncture_reason == REASON_CRITICAL_STRESS
    d_break = TOP - z_break
    # the criterion holds at the breaking sample and not one sample earlier
    assert model.max_stress_Pa(d_break, 1e-3) >= critical
    assert model.max_stress_Pa(d_break - 1e-3 * DT, 1e-3) < critical
    # the breaking sample still carries the full force (the peak); nothing broke before it
    assert r_break.true_force_N == pytest.approx(model.force_N(d_break, 1e-3), rel=1e-12)
    assert not any(r.punctured for _, r in run[:-1])


def test_faster_injection_breaks_at_smaller_deformation():
    model = FakeCellModel()
    depth = {}
    for v in (0.2e-3, 1e-3, 2e-3):
        cell = SimulatedCell(model, TOP, critical_stress_Pa=0.5e6)
        press(cell, v)
        assert cell.punctured
        depth[v] = cell.puncture_deformation_m
    assert depth[2e-3] < depth[1e-3] < depth[0.2e-3]


def test_force_relaxes_to_the_residual_and_stays_broken_until_reset():
    model = FakeCellModel()
    frac, tau = 0.1, 0.005
    cell = SimulatedCell(model, TOP, critical_stress_Pa=0.5e6, post_puncture_force_fraction=frac,
                         relaxation_time_s=tau)
    run = press(cell, 1e-3)
    z_b = run[-1][0]
    f_b = cell.puncture_force_N
    t_b = cell.puncture_time_s
    # hold the needle where it broke; the force relaxes as f_b (frac + (1 - frac) exp(-t / tau))
    forces = [cell.step(z_b, 0.0, 0.0, time_s=t_b + k * DT).true_force_N for k in range(1, 60)]
    t = np.arange(1, 60) * DT
    np.testing.assert_allclose(forces, f_b * (frac + (1 - frac) * np.exp(-t / tau)), rtol=1e-12)
    assert forces[-1] == pytest.approx(frac * f_b, rel=1e-4)
    # retract out of the cell: no force; go back in: still broken, only the residual
    out = cell.step(TOP + 10e-6, -1e-3, 0.0, time_s=t_b + 0.1)
    assert out.true_force_N == 0.0 and out.punctured and not out.in_contact
    back = cell.step(z_b - 20e-6, 1e-3, 0.0, time_s=t_b + 0.2)
    assert back.punctured and back.true_force_N == pytest.approx(frac * f_b, rel=1e-6)
    cell.reset()
    fresh = cell.step(z_b + 50e-6, 1e-3, 0.0)
    assert not fresh.punctured and fresh.true_force_N == pytest.approx(
        model.force_N(TOP - z_b - 50e-6, 1e-3), rel=1e-12)


def test_deformation_beyond_reach_is_breakage_not_a_crash():
    model = FakeCellModel(delta_max=0.3)
    cell = SimulatedCell(model, TOP, critical_stress_Pa=1e12)     # the stress never breaks it
    r = cell.step(TOP - 1.2 * model.max_deformation_m, 1e-3, 0.0)
    assert r.punctured and r.puncture_reason.startswith(REASON_OUT_OF_REACH)
    assert r.true_force_N == pytest.approx(model.force_N(model.max_deformation_m, 1e-3), rel=1e-12)
    again = cell.step(TOP - 1.5 * model.max_deformation_m, 1e-3, 0.0)
    assert again.punctured and math.isfinite(again.true_force_N)


def test_rate_law_policy_speed_and_clipped_acceleration():
    model = FakeCellModel()
    cell = SimulatedCell(model, TOP, critical_stress_Pa=1e12)
    d = 50e-6
    c_const = cell.step(TOP - d, 1e-3, 0.0).c1_Pa
    c_accel = cell.step(TOP - d, 1e-3, 0.2).c1_Pa
    c_brake = cell.step(TOP - d, 1e-3, -0.2).c1_Pa
    # speeding up lowers C1 (epsilon < 1 for a > 0); braking is treated as a = 0
    assert c_accel == pytest.approx(model.c1_Pa(1e-3, 0.2)) and c_accel < c_const
    assert c_brake == c_const
    # the rate law sees the speed into the cell: a withdrawn needle does not stiffen the cell
    assert injection_rate(1e-3, 0.2) == (1e-3, 0.2)
    assert injection_rate(-1e-3, 0.2) == (0.0, 0.2)
    assert injection_rate(0.0, 0.3) == (0.0, 0.3)      # from rest, into the cell
    assert injection_rate(1e-3, -0.2) == (1e-3, 0.0)   # braking: not calibrated, clipped
    # only a constant-acceleration injection feeds its acceleration to Eq. (27)
    assert rate_law_acceleration(0.05, 2) == 0.05
    for motion in (0, 1, 3, 4):                        # idle, cruise, ramp, stopping
        assert rate_law_acceleration(0.05, motion) == 0.0


def test_critical_stress_for_inverts_the_breakage():
    model = FakeCellModel()
    s = critical_stress_for(model, 180e-6, 1e-3)
    cell = SimulatedCell(model, TOP, critical_stress_Pa=s)
    press(cell, 1e-3)
    # one sample of travel
    assert cell.puncture_deformation_m == pytest.approx(180e-6, abs=1.01e-6)


@pytest.mark.parametrize("kw, name", [
    ({"critical_stress_Pa": -1.0}, "critical_stress_Pa"),
    ({"post_puncture_force_fraction": 1.5}, "post_puncture_force_fraction"),
    ({"relaxation_time_s": -0.1}, "relaxation_time_s"),
    ({"cell_top_z_m": float("nan")}, "cell_top_z_m"),
])
def test_bad_parameters_are_named(kw, name):
    args = {"cell_top_z_m": TOP, "critical_stress_Pa": 1e6, **kw}
    with pytest.raises(ParameterError) as e:
        SimulatedCell(FakeCellModel(), **args)
    assert e.value.name == name


def test_bad_step_inputs_are_named():
    cell = SimulatedCell(FakeCellModel(), TOP, critical_stress_Pa=1e6)
    with pytest.raises(ParameterError, match="tip_z_m"):
        cell.step(float("nan"), 0.0, 0.0)
    with pytest.raises(ParameterError, match="velocity_m_s"):
        cell.step(0.0, float("inf"), 0.0)
    with pytest.raises(ParameterError, match="model"):
        SimulatedCell(object(), TOP)


# --- with the real cell model (the zebrafish preset's master curve, built once) ------------------

@pytest.fixture(scope="module")
def zebrafish():
    from cell_injection.mechanics import CellModel

    return CellModel.preset("zebrafish")


def press_accelerating(cell, accel_m_s2, start_gap_m=20e-6, max_steps=20000):
    for k in range(max_steps):
        t = k * DT
        r = cell.step(TOP + start_gap_m - 0.5 * accel_m_s2 * t * t, accel_m_s2 * t, accel_m_s2)
        if r.punctured:
            return r
    return r


def test_default_critical_stress_breaks_the_zebrafish_preset_in_the_paper_range(zebrafish):
    depth = {}
    for v in (0.5e-3, 1e-3, 2e-3):
        cell = SimulatedCell(zebrafish, TOP)              # the default criterion
        press(cell, v)
        assert cell.punctured and cell.puncture_reason == REASON_CRITICAL_STRESS
        depth[v] = cell.puncture_deformation_m
    assert 150e-6 <= depth[1e-3] <= 250e-6
    # the real model's stress grows with C1, so the faster injection breaks earlier
    assert depth[2e-3] < depth[1e-3] < depth[0.5e-3]
    # the force at breakage is the model's at that deformation and speed
    cell = SimulatedCell(zebrafish, TOP)
    press(cell, 1e-3)
    assert cell.puncture_force_N == pytest.approx(
        zebrafish.force_N(cell.puncture_deformation_m, 1e-3), rel=1e-12
    )


def test_accelerated_injections_break_earlier_the_harder_they_accelerate(zebrafish):
    depth = []
    for a in (2e-3, 5e-3, 10e-3):
        cell = SimulatedCell(zebrafish, TOP)
        r = press_accelerating(cell, a)
        assert r.punctured and cell.puncture_reason == REASON_CRITICAL_STRESS
        depth.append(cell.puncture_deformation_m)
    assert depth[0] > depth[1] > depth[2]


# --- the rate-dependent strength: the paper's Fig. 11 ------------------------------------------
FIG11_SPEEDS_M_S = (0.3e-3, 0.5e-3, 1e-3, 1.5e-3, 2e-3)


def puncture_by_speed(model, **kw):
    out = []
    for v in FIG11_SPEEDS_M_S:
        cell = SimulatedCell(model, TOP, **kw)
        press(cell, v)
        assert cell.punctured and cell.puncture_reason == REASON_CRITICAL_STRESS, v
        out.append((cell.puncture_deformation_m, cell.puncture_force_N, cell))
    return out


def test_default_criterion_gives_both_trends_of_fig11(zebrafish):
    """Faster: a smaller deformation AND a larger force at breakage, of the paper's order."""
    runs = puncture_by_speed(zebrafish)
    d = np.array([r[0] for r in runs])
    f = np.array([r[1] for r in runs])
    assert np.all(np.diff(d) < 0), d
    assert np.all(np.diff(f) > 0), f
    # the calibration point, and deformations and forces of the paper's order over 0.3-2 mm/s
    assert d[2] == pytest.approx(DEFAULT_BREAK_DEFORMATION_M, abs=1.5e-6)
    assert np.all((100e-6 < d) & (d < 300e-6)) and np.all((20e-6 < f) & (f < 100e-6))
    # the breaking sample is where the stress first reaches the rate-dependent strength
    for (dd, _, cell), v in zip(runs, FIG11_SPEEDS_M_S):
        strength = cell.strength_Pa(zebrafish.c1_Pa(v))
        # (the previous sample to rounding: 1 mm/s steps on the calibration point itself)
        assert zebrafish.max_stress_Pa(dd, v) >= strength
        assert zebrafish.max_stress_Pa(dd - v * DT, v) < strength * (1 + 1e-9)


def test_a_fixed_critical_stress_gives_the_falling_force_the_paper_does_not_see(zebrafish):
    """The option kept: exponent 0 breaks at one stress; the force at breakage then falls."""
    critical = SimulatedCell(zebrafish, TOP).critical_stress_Pa
    runs = puncture_by_speed(zebrafish, strength_rate_exponent=0.0)
    for (d, _, _), v in zip(runs, FIG11_SPEEDS_M_S):
        assert zebrafish.max_stress_Pa(d, v) >= critical
        assert zebrafish.max_stress_Pa(d - v * DT, v) < critical * (1 + 1e-9)
    d = np.array([r[0] for r in runs])
    f = np.array([r[1] for r in runs])
    assert np.all(np.diff(d) < 0) and np.all(np.diff(f) < 0)


def test_exponent_one_is_a_critical_stretch(zebrafish):
    """
    Strength proportional to C1: the stress at a deformation is C1 times a function of the
    deformation, so every speed breaks at the same deformation and F at breakage scales as C1.
    """
    runs = puncture_by_speed(zebrafish, strength_rate_exponent=1.0)
    d = np.array([r[0] for r in runs])
    # one needle step (v dt, at most 2 um) of discretisation between the speeds
    assert d.max() - d.min() <= max(FIG11_SPEEDS_M_S) * DT + 1e-9
    c1 = np.array([zebrafish.c1_Pa(v) for v in FIG11_SPEEDS_M_S])
    f_at_common_d = np.array([zebrafish.force_N(d.min(), v) for v in FIG11_SPEEDS_M_S])
    np.testing.assert_allclose(f_at_common_d / c1, f_at_common_d[0] / c1[0], rtol=1e-9)


def test_a_rate_independent_law_has_a_rate_independent_strength():
    from cell_injection.mechanics.rate_law import ConstantRateLaw

    model = FakeCellModel(rate_law=ConstantRateLaw(1.5e5))
    cells = [SimulatedCell(model, TOP, critical_stress_Pa=0.5e6) for _ in range(2)]
    for cell, v in zip(cells, (0.2e-3, 2e-3)):
        press(cell, v)
        assert cell.punctured
    assert cells[0].puncture_deformation_m == pytest.approx(cells[1].puncture_deformation_m,
                                                            abs=2e-3 * DT + 1e-9)


def test_critical_stress_for_inverts_the_rate_dependent_breakage(zebrafish):
    s = critical_stress_for(zebrafish, 150e-6, 2e-3, strength_rate_exponent=0.5)
    cell = SimulatedCell(zebrafish, TOP, critical_stress_Pa=s, strength_rate_exponent=0.5)
    press(cell, 2e-3)
    assert cell.puncture_deformation_m == pytest.approx(150e-6, abs=2e-3 * DT + 1e-9)


def test_a_stage_sample_is_pressed_along_minus_z():
    # the stage frame's rule, once: a needle moving towards -z at 1 mm/s presses the cell at
    # +1 mm/s; its acceleration counts for Eq. (27) only in a constant-acceleration injection
    from cell_injection.motion.profiles import Motion

    a, b = SimulatedCell(FakeCellModel(), TOP), SimulatedCell(FakeCellModel(), TOP)
    for k in range(1, 40):
        z = TOP - 2e-6 * k
        for motion, acc in ((Motion.CONSTANT_ACCELERATION, 0.2), (Motion.RAMP, 0.0)):
            got = a.step_stage(z, -1e-3, -0.2, motion, time_s=k * DT)
            want = b.step(z, 1e-3, acc, time_s=k * DT)
            assert got == want
