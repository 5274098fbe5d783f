"""
The high-order tension-field solver (Chebyshev collocation, region boundaries as unknowns)
against the element solver, its own convergence, force balance and F = dU/d(delta).
"""

import numpy as np
import pytest

from cell_injection.mechanics import CellModel, MooneyRivlin, chebyshev  # noqa: F401
from cell_injection.mechanics import tension_field_collocation as tc
from cell_injection.mechanics import variational
from cell_injection.mechanics.formulations import backend
from cell_injection.mechanics.geometry import CellGeometry

LAW = MooneyRivlin(0.2)
TIP = 0.08


@pytest.fixture(scope="module")
def solver():
    return tc.CollocationSolver(TIP, LAW)


@pytest.fixture(scope="module")
def state(solver):
    sol = solver.solve(0.3)
    assert sol.converged, sol.message
    return sol


def test_chebyshev_tools_are_spectral():
    for n in (12, 20):
        t = chebyshev.nodes(n)
        f = np.exp(2 * t) * np.sin(3 * t)
        df = np.exp(2 * t) * (2 * np.sin(3 * t) + 3 * np.cos(3 * t))

        def anti(x):
            return np.exp(2 * x) * (2 * np.sin(3 * x) - 3 * np.cos(3 * x)) / 13

        tol = 1e-5 if n == 12 else 1e-11
        assert np.max(np.abs(chebyshev.differentiation_matrix(n) @ f - df)) < 100 * tol
        assert abs(chebyshev.quadrature_weights(n) @ f - (anti(1) - anti(0))) < tol
        assert np.max(np.abs(chebyshev.integration_matrix(n) @ f - (anti(t) - anti(0)))) < tol
        # interpolation between the nodes, and exactly the nodal values at a node
        x = np.concatenate([np.linspace(0.013, 0.987, 17), t[3:5]])
        exact = np.exp(2 * x) * np.sin(3 * x)
        for _ in range(2):                         # the second call uses the kept matrix
            got = chebyshev.interpolate(np.vstack([f, 2 * f]), x)
            assert np.max(np.abs(got[0] - exact)) < tol and np.allclose(got[1], 2 * got[0])
            assert np.array_equal(got[0, -2:], f[3:5])


def test_region_structure_is_the_element_solution_s(state):
    """
    The relaxed membrane of the element solver has the same regions: a slack core and a
    taut annulus on the substrate, taut - hoop-wrinkled - taut on the free membrane.
    """
    assert state.diagnostics["method"] == "collocation"
    expected = "slack core | substrate | taut | wrinkled | taut | needle"
    assert state.diagnostics["topology"] == expected
    el = variational.solve_energy(TIP, LAW, 0.3, tension_field=True, n_elements=100)
    topo, bounds, psi_s, _ = tc.topology_from_elements(LAW, el)
    assert topo.describe() == state.diagnostics["topology"]
    p = state.diagnostics["parameters"]
    # the element boundaries are resolved to about an element (pi / 100 rad)
    assert abs(p["psi_w0"] - bounds[0]) < 0.05 and abs(p["psi_w1"] - bounds[1]) < 0.05
    assert abs(p["psi_s"] - psi_s) < 0.05


def test_observed_order_is_spectral(solver, state):
    """
    Errors against a fine collocation fall faster than any fixed power of the node count:
    the observed order between resolutions 1 and 1.25 is far above the elements' 2.
    """
    raw = state.diagnostics["warm_start"]["collocation"]
    forces = {}
    for res in (0.8, 1.0, 1.25, 2.0):
        g = tc.resample(raw, res)
        prob = solver.problem(g.layout)
        z, why, *_ = prob.newton(g.z, 0.3)
        assert z is not None, why
        forces[res] = tc.to_solution(prob, tc.RawState(g.layout, z, 0.3), fields=False).force
    err = {r: abs(forces[r] / forces[2.0] - 1.0) for r in (0.8, 1.0, 1.25)}
    assert err[1.0] < 1e-6
    assert err[1.25] < err[1.0] < err[0.8]
    order = np.log(err[1.0] / err[1.25]) / np.log(1.25)
    assert order > 8.0, err


def test_jacobian_is_the_derivative_of_the_residual(solver, state):
    """
    The assembled Jacobian (parameter columns by the chain rule through the region
    intervals, integrals differentiated by hand) against complex-step derivatives of the
    residual itself, column by column.
    """
    raw = state.diagnostics["warm_start"]["collocation"]
    prob = solver.problem(raw.layout)
    jac = prob.jacobian(raw.z, 0.3)
    ref = np.empty_like(jac)
    for c in range(raw.z.size):
        dz = np.zeros(raw.z.size, complex)
        dz[c] = 1e-30j
        ref[:, c] = prob.residual(raw.z + dz, 0.3).imag / 1e-30
    assert np.max(np.abs(jac - ref)) < 1e-10 * np.max(np.abs(ref))
    # the parameter columns are not empty (each parameter enters the equations)
    assert np.all(np.max(np.abs(jac[:, raw.layout.n_states:]), axis=0) > 0)


def test_a_kept_factorisation_serves_with_its_own_row_scale():
    """
    A neighbour's factorisation (a fresh state at d/r0 0.68) used for the state at 0.7: with
    the row scale T_m of the state it was made at, the chord iteration is that of the
    unscaled equations and contracts faster than with the scale of each iterate (T_m moves
    with the state); both reach the same solution, and the scaled rows vanish wherever the
    multiplied ones do.
    """
    solver = tc.CollocationSolver(TIP, LAW)
    near = solver.solve(0.68, fields=False)
    raw = near.diagnostics["warm_start"]["collocation"]
    prob = solver.problem(raw.layout)
    lu = raw.extra["lu"]
    assert np.max(np.abs(prob.residual(raw.z, 0.68, lu.scales))) < 1e-8
    runs = {}
    for name, scales in (("fixed", lu.scales), ("moving", None)):
        z = raw.z.copy()
        dz = -lu.solve(prob.residual(z, 0.7, scales))
        steps = [np.max(np.abs(dz))]
        for it in range(40):
            z = z + dz
            dz = -lu.solve(prob.residual(z, 0.7, scales))
            steps.append(np.max(np.abs(dz)))
            if steps[-1] < 1e-11:
                break
        runs[name] = (z, it + 1, max(b / a for a, b in zip(steps, steps[1:])))
    (z_f, n_f, theta_f), (z_m, n_m, theta_m) = runs["fixed"], runs["moving"]
    assert np.max(np.abs(z_f - z_m)) < 1e-9
    assert np.max(np.abs(prob.residual(z_f, 0.7))) < 1e-8
    assert n_f < n_m and theta_f < theta_m, runs
    # Newton from the neighbour with its factorisation: no refresh needed
    sol = solver.solve(0.7, initial=near, fields=False)
    assert sol.converged and sol.iterations <= n_f


def test_agrees_with_richardson_extrapolated_elements(state):
    """
    The element solver (O(h^2)), extrapolated from 200 and 400 elements, agrees within its
    own error estimate, and its error falls towards the collocation force.
    """
    f = {}
    for n in (200, 400):
        f[n] = variational.energy_curve(TIP, LAW, [0.25, 0.3], n_elements=n,
                                        tension_field=True)[-1].force
    rich = f[400] + (f[400] - f[200]) / 3.0
    estimate = abs(f[400] - f[200]) / 3.0
    assert abs(rich - state.force) < estimate
    assert abs(f[400] - state.force) < 0.5 * abs(f[200] - state.force)


def test_force_balance_and_volume(solver, state):
    """
    Substrate reaction P pi rho_B^2 against the needle's (pressure on the face minus the pull
    of the membrane at the edge), at small, middle and large deformation.
    """
    for d in (0.08, 0.3, 0.7):
        sol = state if d == 0.3 else solver.solve(d, initial=state)
        assert sol.converged, sol.message
        assert sol.force_balance_error < 1e-6, d
        assert abs(sol.volume_error) < 1e-12
        f = sol.fields
        # volume of the sampled shape by the trapezoid rule (independent of the quadrature)
        free = f.region == "BE"
        vol = np.trapezoid(np.pi * f.rho[free] ** 2, f.eta[free])
        assert abs(vol / (4 * np.pi / 3) - 1) < 2e-3


def test_force_is_the_energy_derivative(solver, state):
    """F = dU/d(delta), by Richardson-extrapolated central differences of warm solves."""
    def du(h):
        up = solver.solve(0.3 + h, initial=state, fields=False)
        dn = solver.solve(0.3 - h, initial=state, fields=False)
        return (up.energy - dn.energy) / (2 * h)

    d1, d2 = du(2e-3), du(1e-3)
    assert abs((4 * d2 - d1) / 3 / state.force - 1) < 1e-6


def test_tensions_respect_tension_field_theory(state):
    f = state.fields
    assert np.min(f.tension_m[f.region == "BE"]) > 0
    # no compression (to round-off: T_c = 0 at a wrinkle boundary is a solved condition)
    assert np.min(f.tension_c) > -1e-10 and np.min(f.tension_m) > -1e-10
    # the hoop-wrinkled band outside the needle edge, and the slack core of the substrate disc
    hoop = [w for w in state.wrinkles if w.direction == "hoop" and w.psi_start_rad > 2.0]
    assert len(hoop) == 1 and hoop[0].psi_end_rad > np.pi - 0.1
    core = [w for w in state.wrinkles if w.psi_start_rad == 0.0]
    assert core and all(w.psi_end_rad < state.psi_b for w in core)


def test_default_backend_uses_collocation_and_says_when_not():
    be = backend("tension-field", 0.1, LAW)
    sol = be.solve(0.3, fields=False)
    assert sol.converged and sol.diagnostics["method"] == "collocation"
    low = be.solve(0.04, fields=False)
    assert low.converged and low.diagnostics["method"] == "collocation"
    by_psi_b = be.solve(psi_b=sol.psi_b, fields=False)
    assert by_psi_b.converged and by_psi_b.diagnostics["method"] == "elements"
    assert "element solver (collocation: psi_B prescribed)" in by_psi_b.message
    forced = backend("tension-field", 0.1, LAW, method="elements").solve(0.3, fields=False)
    assert forced.diagnostics["method"] == "elements"
    assert abs(forced.force / sol.force - 1) < 1e-3


def test_cell_model_default_is_the_collocation_solver():
    model = CellModel(CellGeometry(500e-6, 3e-6, 50e-6), LAW, table=np.linspace(0.1, 0.5, 9))
    state = model.solve(deformation_m=150e-6)
    assert state.converged and state.formulation == "tension-field"
    assert state.force_balance_error < 1e-6


def test_newton_converges_from_far_at_small_deformation():
    """
    At small d the free membrane is barely tensed (T_m 1e-5 to 1e-3 C1 h at d/r0 0.03): with
    the normal balance collocated as T_m phi' = lm (P - ...) Newton converges from the state
    at d/r0 0.0376 straight to 0.027 and 0.02 (the parameters change by up to 0.02 rad), to
    the states a continuation in short steps reaches (forces within 1e-9).
    """
    from dataclasses import replace

    solver = tc.CollocationSolver(TIP, LAW)
    for d in (0.1, 0.07, 0.05, 0.044):
        assert solver.solve(d, fields=False).converged
    start = solver.solve(0.0376, fields=False).diagnostics["warm_start"]["collocation"]
    stepped = tc.CollocationSolver(TIP, LAW)
    stepped.solve(0.0376, fields=False, initial=None)
    for d in (0.027, 0.02):
        raw, why = solver.newton(replace(start, deformation=d, extra={}), d)
        assert raw is not None, why
        far = tc.to_solution(solver.problem(raw.layout), raw, fields=False)
        near = stepped.solve(d, fields=False)
        assert abs(far.force / near.force - 1.0) < 1e-9
