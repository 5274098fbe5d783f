"""
Reach of the default (tension-field) formulation for wide tips: relaxed equilibria found by an
independent energy minimisation (its own discretisation, KKT, contact and penetration checks,
two resolutions agreeing to 1e-3) are states of the package too.
"""

import numpy as np
import pytest

from cell_injection.mechanics.constitutive import MooneyRivlin
from cell_injection.mechanics.formulations import backend
from cell_injection.mechanics.state import SolveStatus
from cell_injection.mechanics.variational import solve_energy

# alpha, rho0/r0, d/r0, Phi = F / (C1 h r0) of the independent reference
REFERENCE = [(0.006, 0.395, 0.593, 0.6473), (0.412, 0.349, 0.731, 1.374),
             (0.389, 0.326, 0.745, 1.350)]


@pytest.mark.parametrize("alpha, tip, delta, phi", REFERENCE)
def test_wide_tip_states_agree_with_the_independent_minimisation(alpha, tip, delta, phi):
    s = solve_energy(tip, MooneyRivlin(alpha), delta, tension_field=True, fields=False)
    assert s.converged, s.message
    assert s.force == pytest.approx(phi, rel=1e-3)
    d = s.diagnostics
    assert d["second_order_minimum"] and s.force_balance_error < 1e-9
    # the membrane leaves the needle edge steeply but the crest stays clear of its side
    assert 0.8 < d["kink_angle_e_rad"] < 1.5 and d["crest_height"] > 0.0


@pytest.mark.parametrize("alpha, tip, delta, phi", REFERENCE)
def test_the_default_solver_has_the_wide_tip_states_too(alpha, tip, delta, phi):
    # the default formulation's own (collocation) solver, from its cold start, not the
    # element solver: the states it once called out of reach
    s = backend("tension-field", tip, MooneyRivlin(alpha)).solve(delta, fields=False)
    assert s.converged, s.message
    assert s.diagnostics["method"] == "collocation"
    assert s.force == pytest.approx(phi, rel=1e-3)
    assert s.force_balance_error < 1e-6


def test_the_reach_is_where_the_crest_meets_the_needle_side():
    # beyond it the free membrane would enter the needle: the continuation says so
    s = solve_energy(0.08, MooneyRivlin(0.2), 1.1, tension_field=True, n_elements=100,
                     fields=False)
    assert not s.converged and s.status is SolveStatus.OUT_OF_REACH
    assert "penetrates the needle" in s.message


def test_a_wide_tip_whose_usual_cold_starts_fail_starts_deeper():
    # alpha 0, rho0/r0 0.45: the cold starts at d/r0 0.1-0.5 fail or land on contact-violating
    # stationary points (the needle face pulling at E, the membrane dipping into the substrate);
    # a deeper one starts the continuation, and the state satisfies every contact condition
    s = solve_energy(0.45, MooneyRivlin(0.0), 0.5, tension_field=True, fields=False)
    assert s.converged, s.message
    assert s.diagnostics["second_order_minimum"] and s.force > 0.0


def test_partial_face_contact_joins_the_edge_solution_continuously():
    # a wide tip at small deformation: the membrane touches only a central disc of the needle
    # face (E a free boundary on the face); as d grows E reaches the edge, where the wrapping
    # solution takes over with the same force
    law, tip = MooneyRivlin(0.298), 0.398
    dp, de = (0.15, 0.16, 0.17), (0.18, 0.19, 0.2)
    part = [solve_energy(tip, law, d, tension_field=True, fields=False) for d in dp]
    edge = [solve_energy(tip, law, d, tension_field=True, fields=False) for d in de]
    assert all(s.converged for s in part + edge), [s.message for s in part + edge]
    assert all(s.diagnostics["needle_contact"] == "partial" for s in part)
    assert all(s.diagnostics["needle_contact"] == "edge" for s in edge)
    assert all(s.diagnostics["second_order_minimum"] for s in part + edge)
    r = [s.diagnostics["needle_contact_radius"] for s in part]
    assert r[0] < r[1] < r[2] < tip and r[2] > 0.99 * tip          # E moves out to the edge
    fr = [s.diagnostics["edge_reaction_e"][0] for s in edge]
    assert 0.0 < fr[0] < fr[1] < fr[2]             # the radial edge force grows from ~0
    # the junction seen from each side: where rho_E reaches rho0, where the edge force vanishes
    roots = np.roots(np.polyfit(dp, np.array(r) - tip, 2)).real
    d_part = float(min(roots, key=lambda x: abs(x - 0.17)))
    d_edge = float(min(np.roots(np.polyfit(de, fr, 2)).real, key=lambda x: abs(x - 0.175)))
    # the two branches end within a few thousandths of each other (at 200 elements)
    assert 0.165 < d_part < 0.18 and 0.165 < d_edge < 0.18 and abs(d_part - d_edge) < 0.008
    junction = 0.5 * (d_part + d_edge)
    # the force is continuous there: each branch's quadratic, extrapolated to the junction,
    # agrees to the discretisation error of the free edge at 200 elements (0.3 %)
    f_part = np.polyval(np.polyfit(dp, [s.force for s in part], 2), junction)
    f_edge = np.polyval(np.polyfit(de, [s.force for s in edge], 2), junction)
    assert f_part == pytest.approx(f_edge, rel=5e-3)
