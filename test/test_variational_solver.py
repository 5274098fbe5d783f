"""
Energy (variational) solver: closed forms, conservation, the envelope theorem, KKT at the
contacts, convergence order, small-strain consistency and input checks.
"""

import math

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.mechanics.constitutive import MooneyRivlin, NeoHookean
from cell_injection.mechanics.state import Formulation, SolveStatus
from cell_injection.mechanics.variational import (energy_curve, envelope_check, solve_energy,
                                                  solve_energy_at_psi_b, solve_free_sphere)

TIP = 0.08            # the paper's simulation cell: 40 um needle on a 500 um cell
MR = MooneyRivlin(0.2)


@pytest.fixture(scope="module")
def state_04():
    return solve_energy(TIP, MR, 0.4, n_elements=100)


def observed_order(values, ratio=2.0):
    e = np.abs(np.diff(values))
    return np.log(e[:-1] / e[1:]) / np.log(ratio)


@pytest.mark.parametrize("volume_ratio", [1.1, 1.5])
def test_free_sphere_reproduces_the_inflation_law_at_second_order(volume_ratio):
    # P = 4 (1/L - 1/L^7)(1 + alpha L^2): written out here, not taken from the law object
    lam = volume_ratio ** (1.0 / 3.0)
    exact = 4.0 * (1.0 / lam - 1.0 / lam**7) * (1.0 + 0.2 * lam**2)
    errors = []
    for n in (40, 80, 160):
        p, mean_lm, vol_err, out = solve_free_sphere(MR, volume_ratio, n_elements=n)
        assert out.converged and abs(vol_err) < 1e-12
        assert mean_lm == pytest.approx(lam, rel=1e-3)
        errors.append(abs(p - exact) / exact)
    assert errors[-1] < 2e-4
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((order > 1.8) & (order < 2.2))


def test_solution_reports_its_formulation_and_conserves_volume(state_04):
    s = state_04
    assert s.converged and s.status is SolveStatus.CONVERGED
    assert s.formulation == Formulation.ENERGY.value
    assert abs(s.volume_error) < 1e-12
    assert s.residual < 1e-10
    assert s.diagnostics["second_order_minimum"]          # a minimum, not a saddle
    assert 0.0 < s.psi_b < s.psi_c < s.psi_d < s.psi_e < math.pi


def test_global_force_balance(state_04):
    d = state_04.diagnostics
    assert state_04.force > 0.0
    assert d["needle_force"] == pytest.approx(d["substrate_reaction"], rel=1e-9)
    assert state_04.force_balance_error < 1e-9
    # the continuum balance F = P pi rho_B^2 holds up to the line force at B (first order in h)
    assert d["pressure_times_contact_area"] == pytest.approx(state_04.force, rel=0.05)


def test_force_is_the_derivative_of_the_energy(state_04):
    du, rel = envelope_check(state_04, MR, step=1e-4)
    assert du > 0.0
    assert rel < 1e-5


def test_kkt_at_the_contacts(state_04):
    s = state_04
    d = s.diagnostics
    rho, eta, psi = d["nodes_rho"], d["nodes_eta"], d["nodes_psi"]
    free = (psi > s.psi_b + 1e-12) & (psi < s.psi_e - 1e-12)
    eta_n = 2.0 - s.deformation
    assert np.all(eta[free] > 0.0)                                 # off the substrate
    assert not np.any((rho[free] < TIP) & (eta[free] > eta_n))      # outside the needle
    assert d["min_needle_face_reaction"] >= 0.0                    # the needle only pushes
    assert d["edge_reaction_e"][0] >= 0.0 and d["edge_reaction_e"][1] <= 0.0
    assert d["disc_pressure_ratio_min"] > 0.0                      # the substrate only pushes
    assert np.all(s.fields.rho[s.fields.region == "EF"] <= TIP + 1e-12)


def test_force_converges_at_second_order_where_the_membrane_leaves_b_tangentially():
    forces = [solve_energy(TIP, MR, 0.5, n_elements=n).force for n in (50, 100, 200, 400)]
    order = observed_order(forces)
    assert np.all((order > 1.8) & (order < 2.2)), order


def test_small_strain_consistency_neo_hookean_and_mooney_rivlin():
    # at small strain MR is neo-Hookean with modulus 2 C1 (1 + alpha): same shape, force x 1.2
    for tf, delta in ((False, 0.3), (True, 0.1)):
        a = solve_energy(TIP, MR, delta, n_elements=80, tension_field=tf)
        b = solve_energy(TIP, NeoHookean(), delta, n_elements=80, tension_field=tf)
        assert a.converged and b.converged
        assert a.force / b.force == pytest.approx(1.2, rel=2e-3)
        assert np.max(np.abs(a.diagnostics["nodes_rho"] - b.diagnostics["nodes_rho"])) < 1e-3
        assert np.max(np.abs(a.diagnostics["nodes_eta"] - b.diagnostics["nodes_eta"])) < 1e-3


def test_curve_is_monotone_and_matches_single_solves():
    deltas = [0.35, 0.3, 0.45, 0.4]
    sols = energy_curve(TIP, MR, deltas, n_elements=60)
    assert [s.deformation for s in sols] == deltas
    assert all(s.converged for s in sols)
    order = np.argsort(deltas)
    f = np.array([sols[i].force for i in order])
    u = np.array([sols[i].energy for i in order])
    assert np.all(np.diff(f) > 0) and np.all(np.diff(u) > 0)
    single = solve_energy(TIP, MR, 0.4, n_elements=60)
    assert single.force == pytest.approx(sols[3].force, rel=1e-8)
    # F = dU/d(delta) along the curve (3-point differences on a 0.05 grid: a few per cent)
    assert sols[0].diagnostics["envelope_error"] < 0.05


def test_warm_start_reaches_the_same_state(state_04):
    s = solve_energy(TIP, MR, 0.42, n_elements=100, initial=state_04)
    cold = solve_energy(TIP, MR, 0.42, n_elements=100)
    assert s.converged and s.force == pytest.approx(cold.force, rel=1e-8)


def test_prescribed_psi_b():
    s = solve_energy_at_psi_b(TIP, MR, 0.45, n_elements=60)
    assert s.converged
    assert s.psi_b == pytest.approx(0.45, abs=1e-8)
    again = solve_energy(TIP, MR, s.deformation, n_elements=60)
    assert again.psi_b == pytest.approx(0.45, abs=1e-6)


@pytest.mark.parametrize("kwargs, name", [
    (dict(tip_ratio=0.0), "tip_ratio"), (dict(tip_ratio=1.0), "tip_ratio"),
    (dict(tip_ratio=float("nan")), "tip_ratio"), (dict(deformation=0.0), "deformation"),
    (dict(deformation=2.0), "deformation"), (dict(deformation=float("inf")), "deformation"),
    (dict(n_elements=10), "n_elements"), (dict(n_elements=2.5), "n_elements"),
    (dict(law="mooney"), "law"), (dict(tol=-1.0), "tol"),
])
def test_bad_input_names_the_parameter(kwargs, name):
    args = dict(tip_ratio=TIP, law=MR, deformation=0.3)
    extra = {k: kwargs.pop(k) for k in list(kwargs) if k not in args}
    args.update(kwargs)
    with pytest.raises(ParameterError) as exc:
        solve_energy(args["tip_ratio"], args["law"], args["deformation"], **extra)
    assert exc.value.name == name


def test_states_the_model_cannot_reach_are_typed_failures():
    # far beyond the reach: the crest folds onto the needle's side
    high = solve_energy(TIP, MR, 1.4, n_elements=60)
    assert not high.converged
    assert high.status in (SolveStatus.CONTACT_VIOLATED, SolveStatus.OUT_OF_REACH)
    assert high.message
