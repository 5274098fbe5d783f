"""Stage kinematics against closed forms, limits, braking, encoder quantisation."""

import math

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.motion import Motion, MoveRejected, Profile, StageLimits, StageSimulator

LIM = StageLimits()                    # +-15 mm travel, 5 mm/s, 50 mm/s^2, 0.25 um
START = (0.0, 0.0, 0.005)


def stage(**kw):
    return StageSimulator(StageLimits(**kw) if kw else LIM, position_m=START)


def run_to_end(st, dt=1e-3, n_max=10_000_000):
    samples = [st.sample()]
    for _ in range(n_max):
        if not st.moving:
            break
        samples.append(st.step(dt))
    assert not st.moving
    return samples


def z_target(dz):
    return (START[0], START[1], START[2] + dz)


# --- closed forms -----------------------------------------------------------------------------
def test_trapezoid_matches_closed_form():
    v, a, L = 2e-3, 2e-2, 1e-3                 # cruise reached: L > v^2/a = 0.2 mm
    st = stage()
    plan = st.start_move(z_target(-L), Profile.TRAPEZOID, v, a)
    t1 = v / a                                  # end of acceleration
    T = L / v + v / a                           # classic trapezoid duration
    assert plan.duration_s == pytest.approx(T, rel=1e-12)

    def z_exact(t):                             # distance travelled along -z
        if t < t1:
            return 0.5 * a * t * t
        if t < T - t1:
            return 0.5 * a * t1 * t1 + v * (t - t1)
        return L - 0.5 * a * (T - t) ** 2

    for t in np.linspace(0, T, 37):
        p, vel, acc, _ = plan.state(t)
        assert START[2] - p[2] == pytest.approx(z_exact(t), abs=1e-15)
        assert p[0] == START[0] and p[1] == START[1]
    assert plan.state(0.5 * t1)[3] == Motion.RAMP
    assert plan.state(T / 2)[3] == Motion.CONSTANT_VELOCITY and plan.state(T / 2)[1][
        2
    ] == pytest.approx(-v)
    assert plan.state(T - 0.5 * t1)[3] == Motion.STOPPING
    assert plan.state(T - 0.5 * t1)[2][2] == pytest.approx(a)   # braking a downward motion: +z


def test_short_trapezoid_becomes_a_triangle():
    a, L = 5e-2, 1e-4                          # sqrt(a L) = 2.2 mm/s < 5 mm/s
    plan = stage().start_move(z_target(L), Profile.TRAPEZOID, 5e-3, a)
    assert plan.duration_s == pytest.approx(2 * math.sqrt(L / a), rel=1e-12)
    peak = max(abs(plan.state(t)[1][2]) for t in np.linspace(0, plan.duration_s, 2001))
    assert peak == pytest.approx(math.sqrt(a * L), rel=1e-3)
    assert peak <= math.sqrt(a * L) * (1 + 1e-12)


def test_constant_velocity_move_cruises_at_the_commanded_velocity():
    v, a, L = 1e-4, 1e-2, 4e-5                 # the paper's slow injection speeds
    st = stage()
    plan = st.start_move(z_target(-L), Profile.CONSTANT_VELOCITY, v, a, stop_at_target=True)
    assert plan.duration_s == pytest.approx(L / v + v / a, rel=1e-12)
    cruise = [s for s in run_to_end(st, dt=1e-3) if s.motion == Motion.CONSTANT_VELOCITY]
    assert len(cruise) > 300
    assert all(s.velocity_m_s[2] == pytest.approx(-v, rel=1e-12) for s in cruise)
    assert all(s.acceleration_m_s2 == (0.0, 0.0, 0.0) for s in cruise)
    assert st.sample().true_position_m == pytest.approx(z_target(-L), abs=1e-15)


def test_constant_velocity_without_braking_stops_hard_at_the_target():
    v, a, L = 1e-3, 5e-2, 1e-3
    st = stage()
    plan = st.start_move(z_target(-L), Profile.CONSTANT_VELOCITY, v, a, stop_at_target=False)
    ramp = v / a
    assert plan.duration_s == pytest.approx(ramp + (L - 0.5 * a * ramp ** 2) / v, rel=1e-12)
    just_before = plan.state(plan.t_end_s - 1e-6)
    assert just_before[1][2] == pytest.approx(-v) and just_before[3] == Motion.CONSTANT_VELOCITY
    end = st.advance_to(plan.t_end_s)
    assert end.velocity_m_s == (0.0, 0.0, 0.0) and end.motion == Motion.IDLE
    assert end.true_position_m[2] == pytest.approx(START[2] - L, abs=1e-15)


def test_constant_acceleration_starts_from_the_current_velocity():
    v1, a1, a2 = 1e-3, 5e-2, 1e-2
    st = stage()
    st.start_move(z_target(-5e-3), Profile.CONSTANT_VELOCITY, v1, a1, stop_at_target=False)
    st.advance_to(0.1)                           # cruising at v1 after a 20 ms ramp
    z0 = st.sample().true_position_m[2]
    assert st.sample().velocity_m_s[2] == pytest.approx(-v1)
    plan = st.start_move(
        z_target(-5e-3), Profile.CONSTANT_ACCELERATION, 4e-3, a2, stop_at_target=False
    )
    for tau in (0.0, 0.05, 0.1, 0.2):
        p, vel, acc, motion = plan.state(0.1 + tau)
        assert motion == Motion.CONSTANT_ACCELERATION
        assert vel[2] == pytest.approx(-(v1 + a2 * tau), rel=1e-12)
        assert p[2] == pytest.approx(z0 - (v1 * tau + 0.5 * a2 * tau * tau), abs=1e-15)
        assert acc[2] == pytest.approx(-a2)
    # speed cap 4 mm/s reached after (4 - 1)/10 s = 0.3 s, then cruise
    assert plan.state(0.1 + 0.35)[3] == Motion.CONSTANT_VELOCITY
    assert plan.state(0.1 + 0.35)[1][2] == pytest.approx(-4e-3)


def test_diagonal_move_follows_a_straight_line_and_respects_the_speed_limit():
    st = stage()
    target = (0.001, -0.001, 0.006)
    plan = st.start_move(target, Profile.TRAPEZOID)
    d = np.subtract(target, START)
    for t in np.linspace(0, plan.duration_s, 51):
        p, vel, _, _ = plan.state(t)
        assert np.linalg.norm(np.cross(p - START, d)) < 1e-15      # on the segment
        assert np.linalg.norm(vel) <= LIM.max_velocity_m_s * (1 + 1e-12)
    assert st.advance_to(plan.t_end_s).true_position_m == pytest.approx(target, abs=1e-15)


def test_states_do_not_depend_on_the_step_size():
    def positions(dt, n):
        st = stage()
        st.start_move(z_target(-2e-4), Profile.TRAPEZOID, 1e-3, 1e-2)
        return [st.step(dt).true_position_m[2] for _ in range(n)][-1]

    # 0.1 s reached with 1000 steps of 0.1 ms and with 7 steps of 1/70 s
    assert positions(1e-4, 1000) == pytest.approx(positions(1 / 70, 7), abs=1e-16)


# --- limits -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, name, unit", [
    (dict(velocity_m_s=6e-3), "velocity_m_s", "m/s"),
    (dict(acceleration_m_s2=0.2), "acceleration_m_s2", "m/s^2"),
    (dict(velocity_m_s=-1e-3), "velocity_m_s", "m/s"),
    (dict(acceleration_m_s2=float("nan")), "acceleration_m_s2", "m/s^2"),
    (dict(target_m=(0.0, 0.0, 0.0151)), "target_m[z]", "m"),
    (dict(target_m=(-0.016, 0.0, 0.005)), "target_m[x]", "m"),
    (dict(profile=7), "profile", ""),
])
def test_moves_breaking_limits_are_rejected_naming_parameter_and_unit(kw, name, unit):
    st = stage()
    args = dict(target_m=z_target(-1e-3), profile=Profile.TRAPEZOID, velocity_m_s=1e-3,
                acceleration_m_s2=1e-2)
    args.update(kw)
    with pytest.raises(ParameterError) as err:
        st.start_move(**args)
    assert err.value.name == name and err.value.unit == unit
    assert name in str(err.value)
    assert not st.moving and st.sample().true_position_m == START


def test_constant_velocity_too_short_to_reach_velocity_is_rejected():
    with pytest.raises(MoveRejected) as err:
        stage().start_move(z_target(-1e-5), Profile.CONSTANT_VELOCITY, 5e-3, 5e-2)  # needs 0.5 mm
    assert err.value.name == "target_m" and "cruise velocity" in err.value.why


def test_rejected_move_leaves_the_running_move_untouched():
    st = stage()
    plan = st.start_move(z_target(-1e-3), Profile.TRAPEZOID, 1e-3, 1e-2)
    st.step(0.05)
    with pytest.raises(MoveRejected):
        st.start_move(z_target(-1e-3), Profile.TRAPEZOID, 1.0, 1e-2)
    with pytest.raises(MoveRejected):
        st.start_move((0.0, 0.0, 0.02), Profile.TRAPEZOID, 1e-3, 1e-2)   # out of travel
    assert st.plan is plan
    assert st.step(0.05).true_position_m == pytest.approx(tuple(plan.state(0.1)[0]), abs=0)


def test_limits_validate_themselves():
    with pytest.raises(ParameterError, match="encoder_resolution_m"):
        StageLimits(encoder_resolution_m=0.0)
    with pytest.raises(ParameterError, match=r"upper_m\[y\]"):
        StageLimits(upper_m=(0.03, -1.0, 0.03))
    with pytest.raises(ParameterError, match=r"position_m\[z\]"):
        StageSimulator(LIM, position_m=(0.01, 0.01, 0.5))
    with pytest.raises(ParameterError, match="dt_s"):
        stage().step(0.0)


# --- braking ----------------------------------------------------------------------------------
def test_emergency_stop_brakes_at_max_deceleration():
    v = 4e-3
    st = stage()
    st.start_move(z_target(-0.01), Profile.CONSTANT_VELOCITY, v, 5e-2, stop_at_target=False)
    st.advance_to(0.5)
    z0 = st.sample().true_position_m[2]
    assert st.sample().speed_m_s == pytest.approx(v)
    expected = v * v / (2 * LIM.max_acceleration_m_s2)
    assert st.braking_distance_m() == pytest.approx(expected)
    plan = st.stop()
    assert plan.duration_s == pytest.approx(v / LIM.max_acceleration_m_s2)
    mid = st.step(plan.duration_s / 2)
    assert mid.motion == Motion.STOPPING and mid.acceleration_m_s2[2] == pytest.approx(
        LIM.max_acceleration_m_s2
    )
    end = st.advance_to(plan.t_end_s)
    assert z0 - end.true_position_m[2] == pytest.approx(expected, rel=1e-12)
    assert end.velocity_m_s == (0.0, 0.0, 0.0) and not st.moving
    assert st.stop() is None                                 # at rest: nothing to do


def test_emergency_stop_near_the_end_of_travel_stops_at_the_limit():
    bottom = LIM.lower_m[2]
    st = StageSimulator(LIM, position_m=(0.0, 0.0, bottom + 0.0012))
    st.start_move((0.0, 0.0, bottom), Profile.CONSTANT_VELOCITY, 5e-3, 5e-2, stop_at_target=False)
    st.advance_to(0.27)            # ramp 0.25 mm in 0.1 s, then 0.85 mm: 0.1 mm above the end
    assert st.sample().true_position_m[2] == pytest.approx(bottom + 1e-4, abs=1e-12)
    assert st.braking_distance_m() == pytest.approx(2.5e-4)     # more than the room left
    plan = st.stop()
    end = st.advance_to(plan.t_end_s)
    assert end.true_position_m[2] == pytest.approx(bottom, abs=1e-12)
    assert end.true_position_m[2] >= bottom - 1e-15 and end.velocity_m_s == (0.0, 0.0, 0.0)


def test_reversing_move_brakes_to_rest_first_then_starts_from_the_rest_point():
    v, a_max = 2e-3, LIM.max_acceleration_m_s2
    st = stage()
    st.start_move(z_target(-5e-3), Profile.CONSTANT_VELOCITY, v, a_max, stop_at_target=False)
    st.advance_to(0.5)
    z_brake_start = st.sample().true_position_m[2]
    retract = z_target(1e-3)
    plan = st.start_move(retract, Profile.TRAPEZOID, 1e-3, 1e-2)
    t_rest = 0.5 + v / a_max
    assert plan.t_start_s == pytest.approx(t_rest)
    assert plan.start_m[2] == pytest.approx(z_brake_start - v * v / (2 * a_max), abs=1e-15)
    mid_brake = st.advance_to(0.5 + v / a_max / 2)
    assert mid_brake.motion == Motion.STOPPING and mid_brake.velocity_m_s[2] == pytest.approx(
        -v / 2
    )
    assert st.moving and mid_brake.move_id == plan.move_id
    end = st.advance_to(plan.t_end_s)
    assert end.true_position_m == pytest.approx(retract, abs=1e-15) and not st.moving


# --- encoder ----------------------------------------------------------------------------------
def test_reported_position_is_quantised_to_the_encoder_resolution():
    res = 0.25e-6
    st = StageSimulator(LIM, position_m=(0.0, 0.0, 0.0))
    plan = st.start_move((0.0, 0.0, 1e-5), Profile.TRAPEZOID, 1e-4, 1e-2)
    for t in np.linspace(0, plan.duration_s, 97):
        s = st.advance_to(t)
        steps = s.position_m[2] / res
        assert steps == pytest.approx(round(steps), abs=1e-6)
        assert abs(s.position_m[2] - s.true_position_m[2]) <= res / 2 + 1e-18
    st2 = StageSimulator(LIM, position_m=(0.0, 0.0, 1.1e-6))
    assert st2.sample().position_m[2] == pytest.approx(1.0e-6, abs=1e-18)
    coarse = StageSimulator(StageLimits(encoder_resolution_m=1e-6), position_m=(0.0, 0.0, 1.6e-6))
    assert coarse.sample().position_m[2] == pytest.approx(2e-6, abs=1e-18)


def test_no_move_stop_or_interruption_takes_the_tip_below_the_dish():
    """
    The hard floor: random moves (every profile, braking or not), interruptions by moves in
    other directions and emergency stops, sampled every 0.2 ms: z never goes below dish_z_m.
    """
    import numpy as np

    from cell_injection.motion import MoveRejected, Profile, StageLimits, StageSimulator

    dish = -1e-3
    rng = np.random.default_rng(13)
    lowest = np.inf
    for _ in range(12):
        stage = StageSimulator(StageLimits(dish_z_m=dish), position_m=(0.0, 0.0, 0.5e-3))
        for _ in range(6):
            target = (rng.uniform(-1e-3, 1e-3), 0.0, rng.uniform(dish, 1e-3))
            profile = Profile(int(rng.integers(0, 3)))
            try:
                stage.start_move(target, profile, velocity_m_s=rng.uniform(1e-4, 5e-3),
                                 acceleration_m_s2=rng.uniform(1e-3, 5e-2),
                                 stop_at_target=bool(rng.integers(0, 2)))
            except MoveRejected:
                pass                          # infeasible as commanded: refused, nothing moves
            for _ in range(int(rng.integers(1, 2000))):
                lowest = min(lowest, stage.step(2e-4).true_position_m[2])
            if rng.random() < 0.3:
                stage.stop()
        for _ in range(5000):                 # let everything come to rest
            lowest = min(lowest, stage.step(2e-4).true_position_m[2])
    assert lowest >= dish - 1e-12, lowest


def test_targets_below_the_dish_are_refused_and_brakes_end_on_it():
    from cell_injection.motion import MoveRejected, Profile, StageLimits, StageSimulator

    stage = StageSimulator(StageLimits(dish_z_m=-1e-3), position_m=(0.0, 0.0, 0.0))
    with pytest.raises(MoveRejected) as err:
        stage.start_move((0.0, 0.0, -1.001e-3))
    assert "dish_z_m" in str(err.value) and err.value.name == "target_m[z]"
    # full speed straight down, 5 um above the dish: a brake from 5 mm/s needs 250 um, so the
    # stop ends on the dish (as on an end-of-travel switch), not below it
    stage.start_move((0.0, 0.0, -0.995e-3), Profile.CONSTANT_VELOCITY, velocity_m_s=5e-3,
                     acceleration_m_s2=5e-2, stop_at_target=False)
    while stage.sample().true_position_m[2] > -0.990e-3:
        stage.step(1e-5)
    stage.stop()
    zs = [stage.step(1e-5).true_position_m[2] for _ in range(2000)]
    assert min(zs) >= -1e-3 - 1e-12 and not stage.moving


def test_samples_are_the_plan_vectors_bit_for_bit():
    """
    A sample's vectors are start + s * direction, v * direction, a * direction, evaluated
    element by element in float64 (the stage computes them without numpy): the same bits as
    the vector formula, signed zeros included, over oblique moves of every profile.
    """
    rng = np.random.default_rng(4)
    for k in range(12):
        st = stage()
        target = tuple(np.asarray(START) + rng.uniform(-2e-3, 2e-3, 3) * (k % 3 > 0))
        profile = [Profile.TRAPEZOID, Profile.CONSTANT_VELOCITY, Profile.CONSTANT_ACCELERATION][
            k % 3]
        plan = st.start_move(target, profile, float(rng.uniform(1e-4, 2e-3)),
                             float(rng.uniform(1e-3, 2e-2)), True)
        for _ in range(int(rng.integers(50, 400))):
            smp = st.step(1e-3)
            s, v, a, motion = plan.path_state(smp.time_s)
            if smp.time_s - plan.t_start_s >= plan.duration_s:
                expect = (plan.target_m, np.zeros(3), np.zeros(3))
            else:
                expect = (plan.start_m + s * plan.direction, v * plan.direction,
                          a * plan.direction)
            for got, want in zip((smp.true_position_m, smp.velocity_m_s,
                                  smp.acceleration_m_s2), expect):
                assert np.asarray(got).tobytes() == np.asarray(want, dtype=float).tobytes()
            r = LIM.encoder_resolution_m
            encoder = np.round(np.asarray(expect[0], dtype=float) / r) * r
            assert np.asarray(smp.position_m).tobytes() == encoder.tobytes()


# --- sampled trajectories (Profile.TRAJECTORY) ------------------------------------------------
def _scurve():
    from cell_injection.motion.planning import SCurve
    return SCurve(3e-3, 40e-3, 0.75)                # a plan of the default cell, rounded


def _closed_form_scurve(p, t):
    """The S-curve ramp by hand: jerk +J, acceleration A, jerk -J, then cruise (from rest)."""
    J, A, vc = p.jerk_m_s3, p.acceleration_m_s2, p.cruise_velocity_m_s
    t1 = A / J
    t2 = vc / A - t1
    s, v = [], []
    for x in t:
        if x < t1:
            s.append(J * x ** 3 / 6), v.append(J * x * x / 2)
        elif x < t1 + t2:
            u = x - t1
            s1, v1 = J * t1 ** 3 / 6, J * t1 ** 2 / 2
            s.append(s1 + v1 * u + A * u * u / 2), v.append(v1 + A * u)
        else:
            u = min(x - t1 - t2, t1)
            s1, v1 = J * t1 ** 3 / 6, J * t1 ** 2 / 2
            s2, v2 = s1 + v1 * t2 + A * t2 ** 2 / 2, v1 + A * t2
            s3 = s2 + v2 * u + A * u * u / 2 - J * u ** 3 / 6
            v3 = v2 + A * u - J * u * u / 2
            s.append(s3 + v3 * (x - t1 - t2 - u)), v.append(v3)
    return np.array(s), np.array(v)


def test_sampled_trajectory_at_its_phase_boundaries_is_the_plan_itself():
    """
    The stage executes the cubic through the samples: a piecewise-cubic S-curve sampled at its
    phase boundaries is reproduced to rounding, against the closed form written out here; it
    ends at rest at the target and never leaves the straight path.
    """
    p, L = _scurve(), 900e-6
    t, s, v = p.sampled(L, 1e-3)
    st = stage()
    plan = st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))
    assert plan.duration_s == pytest.approx(t[-1])
    ramp = np.linspace(0.0, p.ramp_end_s * 1.3, 2001)
    s_ref, v_ref = _closed_form_scurve(p, ramp)
    got = [plan.state_tuples(st.time_s + x) for x in ramp]
    z = np.array([g[0][2] for g in got])
    vz = np.array([g[1][2] for g in got])
    assert np.max(np.abs((START[2] - z) - s_ref)) < 1e-15
    assert np.max(np.abs(-vz - v_ref)) < 1e-12
    samples = run_to_end(st, dt=1e-3)
    zs = np.array([x.true_position_m[2] for x in samples])
    assert zs[-1] == pytest.approx(START[2] - L, abs=1e-15)
    assert np.all(np.diff(zs) <= 1e-18) and zs.min() >= START[2] - L - 1e-15
    assert samples[-1].speed_m_s == 0.0 and not samples[-1].moving
    # the cell sees the acceleration while the ramp speeds up, none in the cruise
    motions = {x.motion for x in samples if x.moving}
    assert Motion.CONSTANT_ACCELERATION in motions and Motion.CONSTANT_VELOCITY in motions


def _exact_rest_to_rest(p, L, t):
    """The S-curve, its cruise and its mirror braking to rest at L, by the closed form."""
    ramp_t = p.ramp_end_s
    ramp_s = float(_closed_form_scurve(p, [ramp_t])[0][0])
    brake_t = ramp_t + (L - 2 * ramp_s) / p.cruise_velocity_m_s
    total = brake_t + ramp_t
    up_s, up_v = _closed_form_scurve(p, t)
    dn_s, dn_v = _closed_form_scurve(p, total - np.asarray(t))
    braking = np.asarray(t) > brake_t
    return np.where(braking, L - dn_s, up_s), np.where(braking, dn_v, up_v), total


def _hermite_jump_constants():
    """
    max |f - H f| / h^3 and max |f' - (H f)'| / h^2 over a piece [0, h] for f with one unit jump
    of its jerk anywhere in it (f = (t - sigma)_+^3 / 6; the cubic part is interpolated exactly),
    with the textbook Hermite basis (brute force over sigma and t).
    """
    sig = np.linspace(0.0, 1.0, 401)[:, None]
    u = np.linspace(0.0, 1.0, 401)[None, :]
    g = np.clip(u - sig, 0.0, None) ** 3 / 6
    gp = np.clip(u - sig, 0.0, None) ** 2 / 2
    p1, m1 = (1 - sig) ** 3 / 6, (1 - sig) ** 2 / 2        # at t = h (zero at t = 0)
    H = (-2 * u ** 3 + 3 * u ** 2) * p1 + (u ** 3 - u ** 2) * m1
    dH = (-6 * u ** 2 + 6 * u) * p1 + (3 * u ** 2 - 2 * u) * m1
    return np.abs(g - H).max(), np.abs(gp - dH).max()


@pytest.mark.parametrize("h", [4e-3, 2e-3, 1e-3])
def test_uniformly_sampled_trajectory_follows_the_plan_within_the_sampling_error(h):
    """
    Samples of the exact profile on a uniform grid only (the phase boundaries fall inside
    pieces): the executed position and velocity differ from the profile by at most the Hermite
    error of a piece holding one jump J of the jerk (about J h^3 / 192 and J h^2 / 62), and the
    interpolant's jerk never exceeds the profile's.
    """
    from cell_injection.motion.profiles import SampledPath

    p, L = _scurve(), 900e-6
    total = _exact_rest_to_rest(p, L, [0.0])[2]
    t = np.linspace(0.0, total, int(round(total / h)) + 1)
    s, v, _ = _exact_rest_to_rest(p, L, t)
    s[-1], v[-1] = L, 0.0
    path = SampledPath(t, s, v)
    st = stage()
    plan = st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=path)
    tt = np.linspace(0.0, total, 20001)
    got = np.array([plan.path_state(st.time_s + x)[:2] for x in tt])
    ref_s, ref_v, _ = _exact_rest_to_rest(p, L, tt)
    c_s, c_v = _hermite_jump_constants()
    J = p.jerk_m_s3
    err_s, err_v = np.max(np.abs(got[:, 0] - ref_s)), np.max(np.abs(got[:, 1] - ref_v))
    assert err_s <= c_s * J * h ** 3 * (1 + 1e-3) + 1e-15
    assert err_v <= c_v * J * h ** 2 * (1 + 1e-3) + 1e-13
    assert err_s > 0.05 * c_s * J * h ** 3          # the knots really are between samples
    # the jerk a weighted mean of the profile's (to the rounding of 12 ds / h^3)
    assert path.extremes()["jerk_m_s3"] <= J + 24 * np.finfo(float).eps * L / h ** 3


@pytest.mark.parametrize("limit, scale, name", [
    ("max_velocity_m_s", 1.5, "trajectory_velocity_m_s"),
    ("max_acceleration_m_s2", 1.5, "trajectory_acceleration_m_s2"),
    ("max_jerk_m_s3", 1.5, "trajectory_jerk_m_s3"),
])
def test_over_limit_trajectory_is_refused_naming_the_limit(limit, scale, name):
    """The plan within the limits but one: refused before the stage moves, the limit named."""
    p, L = _scurve(), 900e-6
    t, s, v = p.sampled(L, 1e-3)
    peak = {"max_velocity_m_s": p.cruise_velocity_m_s,
            "max_acceleration_m_s2": p.peak_acceleration_m_s2,
            "max_jerk_m_s3": p.jerk_m_s3}[limit]
    st = stage(**{limit: peak / scale})
    with pytest.raises(MoveRejected) as exc:
        st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))
    assert exc.value.name == name and limit in str(exc.value)
    assert not st.moving and st.sample().true_position_m == START
    # the same samples within the limits are accepted
    stage().start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))


def test_trajectory_that_leaves_its_path_or_does_not_reach_the_target_is_refused():
    p, L = _scurve(), 900e-6
    t, s, v = p.sampled(L, 1e-3)
    # a sample beyond the target (within limits made loose enough): off the path, refused
    loose = dict(max_acceleration_m_s2=1e3, max_jerk_m_s3=1e9)
    s2 = s.copy()
    s2[-2] = L + 1e-6
    with pytest.raises(MoveRejected, match="trajectory_path_m.*beyond the end of the path"):
        stage(**loose).start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s2, v))
    s2 = s.copy()
    s2[1] = -1e-7
    with pytest.raises(MoveRejected, match="trajectory_path_m.*behind the start"):
        stage(**loose).start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s2, v))
    with pytest.raises(MoveRejected, match="must end at target_m"):
        stage().start_move(z_target(-L - 1e-6), Profile.TRAJECTORY, trajectory=(t, s, v))
    with pytest.raises(MoveRejected, match="from rest to rest"):
        v2 = v.copy()
        v2[-1] = 1e-4
        stage().start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v2))
    with pytest.raises(MoveRejected, match="later than sample"):
        t2 = t.copy()
        t2[5] = t2[4]
        stage().start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t2, s, v))
    # the floor: a target below the dish is refused before any sample is looked at
    st = StageSimulator(StageLimits(dish_z_m=START[2] - L / 2), position_m=START)
    with pytest.raises(MoveRejected, match="dish"):
        st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))
    # a moving stage: a trajectory starts from rest
    st = stage()
    st.start_move(z_target(-L), Profile.CONSTANT_VELOCITY, 1e-3, 5e-2)
    st.step(0.05)
    with pytest.raises(MoveRejected, match="starts from rest"):
        st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))


def test_trajectory_keeps_the_stop_and_the_floor():
    """An emergency stop during a trajectory brakes at the maximum deceleration, to rest."""
    p, L = _scurve(), 900e-6
    t, s, v = p.sampled(L, 1e-3)
    st = stage()
    st.start_move(z_target(-L), Profile.TRAJECTORY, trajectory=(t, s, v))
    st.advance_to(st.time_s + p.ramp_end_s + 0.02)
    speed = st.sample().speed_m_s
    assert speed == pytest.approx(p.cruise_velocity_m_s)
    z_stop = st.sample().true_position_m[2]
    st.stop()
    samples = run_to_end(st)
    travel = z_stop - samples[-1].true_position_m[2]
    assert travel == pytest.approx(speed ** 2 / (2 * LIM.max_acceleration_m_s2), rel=1e-9)
