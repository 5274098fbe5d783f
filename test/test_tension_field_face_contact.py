"""
Partial contact on the needle face in the collocation solver: a wide tip at small deformation,
the membrane touching a central disc of the face whose edge E is a free boundary (the membrane
leaves it tangentially, like B on the substrate).  Checked against the element solver, by
its own convergence, F = dU/d(delta), the symmetry and tip independence of the two-plate
problem it then is, the small-deformation limit, and the continuity of the switch to the
edge-wrapping solution where the contact disc reaches the needle edge.
"""

import numpy as np
import pytest

from cell_injection.mechanics import MooneyRivlin, variational
from cell_injection.mechanics import tension_field_collocation as tc

LAW = MooneyRivlin(0.298)
TIP = 0.398
DELTA = 0.15


@pytest.fixture(scope="module")
def solver():
    return tc.CollocationSolver(TIP, LAW)


@pytest.fixture(scope="module")
def state(solver):
    sol = solver.solve(DELTA)
    assert sol.converged, sol.message
    assert sol.diagnostics["needle_contact"] == "partial"
    expected = "slack core | substrate | taut | needle face | slack core"
    assert sol.diagnostics["topology"] == expected
    return sol


def test_agrees_with_richardson_extrapolated_elements(state):
    """
    The element solver's partial face contact (its own free edge E on the face, O(h^2)),
    extrapolated from 100 and 200 elements, agrees within its own error estimate.
    """
    el = {n: variational.solve_energy(TIP, LAW, DELTA, tension_field=True, n_elements=n,
                                      fields=False) for n in (100, 200)}
    assert all(e.converged and e.diagnostics["needle_contact"] == "partial"
               for e in el.values())
    f = {n: e.force for n, e in el.items()}
    rich = f[200] + (f[200] - f[100]) / 3.0
    estimate = abs(f[200] - f[100]) / 3.0
    assert abs(rich - state.force) < estimate
    assert abs(f[200] - state.force) < 0.5 * abs(f[100] - state.force)
    r = {n: e.diagnostics["needle_contact_radius"] for n, e in el.items()}
    rho_e = state.diagnostics["needle_contact_radius"]
    assert abs(r[200] - rho_e) < 0.5 * abs(r[100] - rho_e) < 0.01


def test_is_the_mirror_symmetric_two_plate_state(state):
    """
    Touching only the face, the cell is squeezed between two parallel frictionless planes:
    the state must be symmetric about the mid-plane (nothing in the equations imposes it) and
    the forces on the two planes equal.
    """
    p = state.diagnostics["parameters"]
    assert state.diagnostics["needle_contact_radius"] == pytest.approx(state.contact_radius,
                                                                       rel=1e-6)
    assert p["psi_E"] == pytest.approx(np.pi - p["psi_B"], abs=1e-6)
    assert p["chi_s"] == pytest.approx(p["psi_s"], abs=1e-6)
    assert state.force_balance_error < 1e-6 and abs(state.volume_error) < 1e-12
    f = state.fields
    eta_n = 2.0 - DELTA
    assert np.max(f.eta) <= eta_n + 1e-12
    # eta(psi) + eta(pi - psi) = eta_N on the sampled meridian
    free = f.region == "BE"
    mirror = np.interp(np.pi - f.psi_rad[free], f.psi_rad[free], f.eta[free])
    assert np.max(np.abs(f.eta[free] + mirror - eta_n)) < 1e-4


def test_observed_order_is_spectral(solver, state):
    raw = state.diagnostics["warm_start"]["collocation"]
    forces = {}
    for res in (0.8, 1.0, 1.25, 2.0):
        g = tc.resample(raw, res)
        prob = solver.problem(g.layout)
        z, why, *_ = prob.newton(g.z, DELTA)
        assert z is not None, why
        forces[res] = tc.to_solution(prob, tc.RawState(g.layout, z, DELTA), fields=False).force
    err = {r: abs(forces[r] / forces[2.0] - 1.0) for r in (0.8, 1.0, 1.25)}
    assert err[1.0] < 1e-6
    assert err[1.25] < err[1.0] < err[0.8]
    assert np.log(err[1.0] / err[1.25]) / np.log(1.25) > 8.0, err


def test_force_is_the_energy_derivative(solver, state):
    """F = dU/d(delta), by Richardson-extrapolated central differences of warm solves."""
    def du(h):
        up = solver.solve(DELTA + h, initial=state, fields=False)
        dn = solver.solve(DELTA - h, initial=state, fields=False)
        assert up.diagnostics["needle_contact"] == dn.diagnostics["needle_contact"] == "partial"
        return (up.energy - dn.energy) / (2 * h)

    d1, d2 = du(2e-3), du(1e-3)
    assert abs((4 * d2 - d1) / 3 / state.force - 1) < 2e-6


def test_the_state_does_not_depend_on_the_tip(state):
    """Another tip wider than the contact disc: the same state (cold start of its own)."""
    other = tc.CollocationSolver(0.3, LAW).solve(0.08)
    same = tc.CollocationSolver(TIP, LAW).solve(0.08, initial=state)
    assert other.converged and same.converged, (other.message, same.message)
    assert other.diagnostics["needle_contact"] == same.diagnostics["needle_contact"] == "partial"
    assert other.force == pytest.approx(same.force, rel=1e-6)
    assert other.contact_radius == pytest.approx(same.contact_radius, rel=1e-6)


def test_small_deformation_limit_is_neo_hookean_with_twice_the_modulus(state):
    """
    As delta -> 0 the strains vanish and Mooney-Rivlin acts as neo-Hookean with modulus
    2 C1 (1 + alpha): at equal delta the shape tends to alpha's = 0 one and the force ratio
    to 1 + alpha, the more closely the smaller delta.
    """
    plain = tc.CollocationSolver(TIP, MooneyRivlin(0.0))
    mr = tc.CollocationSolver(TIP, LAW)
    a, b = plain.solve(DELTA), state
    gaps = []
    for d in (0.08, 0.04):
        a, b = plain.solve(d, initial=a), mr.solve(d, initial=b)
        assert a.converged and b.converged, (a.message, b.message)
        assert a.diagnostics["needle_contact"] == b.diagnostics["needle_contact"] == "partial"
        gaps.append(abs(b.force / a.force / (1.0 + LAW.alpha) - 1.0))
        assert b.contact_radius == pytest.approx(a.contact_radius, rel=1e-4)
    assert gaps[1] < gaps[0] < 1e-3


def test_switch_to_the_edge_is_continuous():
    """
    Where the contact disc reaches the needle edge (rho_E = rho0, found by the secant method
    on the face-contact branch), the edge-wrapping state takes over: just above the switch its
    kink at E opens from zero, linearly in delta - delta*, and force and shape join those of
    the switch state; F is C1 there (the one-sided slopes agree).
    """
    tip = 0.2
    s = tc.CollocationSolver(tip, LAW)
    # a face-contact state of a wider tip is one of this tip too (delta below the switch)
    near = tc.CollocationSolver(TIP, LAW)
    x = near.solve(DELTA)
    for d in (0.08, 0.038):
        x = near.solve(d, initial=x, fields=False)
    assert x.converged and x.contact_radius < tip
    lim = s.face_contact_limit(x.diagnostics["warm_start"]["collocation"])
    assert lim is not None
    star = tc.to_solution(s.problem(lim.layout), lim)
    d_star = lim.deformation
    assert star.diagnostics["needle_contact_radius"] == pytest.approx(tip, abs=1e-10)
    assert 0.03 < d_star < 0.045 and star.force_balance_error < 1e-6
    edge, kinks = {}, {}
    for h in (5e-5, 1e-4):
        raw, why = s._contact_switch(lim, d_star + h, "passes the needle edge")
        assert raw is not None, why
        edge[h] = tc.to_solution(s.problem(raw.layout), raw)
        assert edge[h].diagnostics["needle_contact"] == "edge"
        kinks[h] = edge[h].diagnostics["kink_angle_e_rad"]
    assert 0.0 < kinks[5e-5] < kinks[1e-4] < 0.1
    assert kinks[1e-4] / kinks[5e-5] == pytest.approx(2.0, rel=0.1)
    below = s.solve(d_star - 5e-5, initial=star)
    assert below.diagnostics["needle_contact"] == "partial"
    slope_edge = (edge[5e-5].force - star.force) / 5e-5
    slope_face = (star.force - below.force) / 5e-5
    assert slope_edge == pytest.approx(slope_face, rel=0.01)
    # the shape: pressure, contact radius and the meridian move by O(h)
    w = edge[5e-5]
    assert abs(w.pressure / star.pressure - 1.0) < 0.01
    assert abs(w.contact_radius - star.contact_radius) < 1e-3
    grid = np.linspace(0.0, np.pi, 400)
    for q in ("rho", "eta"):
        a = np.interp(grid, star.fields.psi_rad, getattr(star.fields, q))
        b = np.interp(grid, w.fields.psi_rad, getattr(w.fields, q))
        assert np.max(np.abs(a - b)) < 2e-3, q
