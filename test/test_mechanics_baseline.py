"""Two solution methods of the paper's formulation: collocation against Algorithm 1 (RK4)."""

import numpy as np
import pytest

from cell_injection.mechanics import MooneyRivlin
from cell_injection.mechanics.baseline import guess_from, shoot, solve_baseline
from cell_injection.mechanics.ode_solver import PaperSolver

LAW = MooneyRivlin(0.2)
TIP = 0.08
DELTA = 0.7


@pytest.fixture(scope="module")
def reference():
    solver = PaperSolver(TIP, LAW, tol=1e-9, max_nodes=200000)
    raw, why = solver.continue_to(DELTA)
    assert raw is not None, why
    return raw, solver.to_solution(raw, fields=False)


def test_rk4_shooting_converges_at_fourth_order_to_the_collocation_state(reference):
    raw, ref = reference
    guess = guess_from(raw)
    errors = []
    for n in (1000, 2000, 4000):
        sol = solve_baseline(LAW, TIP, ref.psi_b, guess, n_steps=n)
        assert sol.converged, sol.message
        assert sol.deformation == pytest.approx(DELTA, abs=1e-6)
        errors.append(abs(sol.force / ref.force - 1))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # classical RK4: fourth order (within the noise of a shooting problem this sensitive)
    assert np.all((orders > 3.3) & (orders < 4.8)), orders
    assert errors[-1] < 1e-9


def test_single_shooting_is_ill_conditioned_in_the_pressure(reference):
    # the physics notes' knife edge: a relative change of 1e-6 in P moves the matching residual
    # by orders of magnitude more than the same change in the pole stretch does
    raw, ref = reference
    g = np.array(guess_from(raw))
    r0, _, _ = shoot(LAW, TIP, ref.psi_b, g, 2000)
    dp = g.copy()
    dp[1] *= 1 + 1e-6
    da = g.copy()
    da[0] *= 1 + 1e-6
    rp, _, _ = shoot(LAW, TIP, ref.psi_b, dp, 2000)
    ra, _, _ = shoot(LAW, TIP, ref.psi_b, da, 2000)
    assert np.max(np.abs(rp - r0)) > 1e3 * 1e-6
    assert np.max(np.abs(rp - r0)) > 10 * np.max(np.abs(ra - r0))
