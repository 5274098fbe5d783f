"""
The cold start of the tension-field collocation solver from stored states of other cells
(:mod:`tension_field_seeds`) reaches the same state as the element-seeded cold start.
"""

import numpy as np
import pytest

from cell_injection.mechanics import MooneyRivlin
from cell_injection.mechanics import tension_field_collocation as tc
from cell_injection.mechanics import tension_field_seeds as ts


@pytest.mark.parametrize("tip, alpha, d", [(0.08, 0.2, 0.7), (0.15, 0.35, 0.25),
                                           (0.35, 0.6, 0.5)])
def test_stored_seed_reaches_the_element_seeded_state(tip, alpha, d):
    """
    Off the stored grid in all three numbers.  The B-layer pieces follow from the state's own
    layer width, so both cold starts end on the same pieces and are the same discrete solution.
    """
    law = MooneyRivlin(alpha)
    new = tc.CollocationSolver(tip, law).solve(d, fields=False)
    old = tc.CollocationSolver(tip, law, stored_seeds=False).solve(d, fields=False)
    assert new.converged and old.converged, (new.message, old.message)
    assert new.diagnostics["seed"].startswith("stored state")
    assert old.diagnostics["seed"].startswith("element solution")
    assert new.diagnostics["topology"] == old.diagnostics["topology"]
    assert abs(new.force / old.force - 1) < 1e-9
    raw_new = new.diagnostics["warm_start"]["collocation"]
    raw_old = old.diagnostics["warm_start"]["collocation"]
    moved = tc.relayout(raw_new, raw_old.layout.b_cuts)
    assert moved.layout == raw_old.layout
    prob = tc.CollocationProblem(tip, law, raw_old.layout)
    z, why, *_ = prob.newton(moved.z, d)
    assert z is not None, why
    assert np.max(np.abs(z - raw_old.z)) < 1e-8
    same = tc.to_solution(prob, tc.RawState(raw_old.layout, z, d), fields=False)
    assert abs(same.force / old.force - 1) < 1e-9


def test_stored_states_are_states_of_their_own_cells():
    """
    Two table entries (one at small deformation, d/r0 0.034), solved at their own cell from
    the stored (coarse) values, against a solver without the table (element-seeded at d/r0
    0.3, continued to d).
    """
    entries, _ = ts.table()
    assert len(entries) > 100
    assert min(e[2] for e in entries) <= 0.012
    for i in (0, len(entries) // 2):
        alpha, tip, d, layout, z = entries[i]
        law = MooneyRivlin(alpha)
        solver = tc.CollocationSolver(tip, law, stored_seeds=False)
        raw, why = solver.newton(tc.RawState(layout, z.copy(), d), d)
        assert raw is not None, why
        assert solver.solve(0.3, fields=False).converged
        fresh = solver.solve(d, fields=False)
        assert fresh.converged, fresh.message
        stored = tc.to_solution(solver.problem(raw.layout), raw, fields=False)
        assert abs(stored.force / fresh.force - 1) < 1e-9


def test_without_a_stored_state_the_element_seed_takes_over(monkeypatch):
    monkeypatch.setattr(ts, "table", lambda: ((), np.zeros((0, 3))))
    sol = tc.CollocationSolver(0.08, MooneyRivlin(0.2)).solve(0.4, fields=False)
    assert sol.converged and sol.diagnostics["seed"].startswith("element solution")


def test_continued_curve_agrees_with_independent_cold_solves():
    """
    The master-curve path (monotone sweeps out of a seed, quadratic predictor, Jacobians kept
    from state to state, pieces re-cut on the way) against cold solves of fresh solvers: the
    pieces depend on the state alone, so they are the same discrete states (F a function of d
    alone, not of the path).
    """
    from cell_injection.mechanics.formulations import backend

    law = MooneyRivlin(0.2)
    table = np.unique(np.concatenate([np.geomspace(0.05, 0.15, 6), np.linspace(0.15, 0.8, 14)]))
    sols = backend("tension-field", 0.1, law).curve(table)
    assert all(s.converged and s.diagnostics["method"] == "collocation" for s in sols)
    for i in (0, 3, 8, 13, len(table) - 1):
        cold = tc.CollocationSolver(0.1, law).solve(float(table[i]), fields=False)
        assert cold.converged, cold.message
        assert abs(sols[i].force / cold.force - 1) < 1e-9, table[i]


@pytest.mark.parametrize("tip, d", [(0.08, 0.02), (0.3, 0.02)])
def test_small_deformations_start_from_a_stored_state_directly(tip, d):
    """
    Below d/r0 0.05 (a narrow tip wrapped by the membrane, a wide one touching a disc of its
    face) a cold solve converges from a stored state at the requested d (no continuation),
    to the state a solver without the table reaches by continuation from d/r0 0.3.
    """
    law = MooneyRivlin(0.2)
    cold = tc.CollocationSolver(tip, law).solve(d, fields=False)
    assert cold.converged, cold.message
    assert cold.diagnostics["seed"].startswith("stored state")
    assert "continued" not in cold.diagnostics["seed"]
    ref = tc.CollocationSolver(tip, law, stored_seeds=False)
    assert ref.solve(0.3, fields=False).converged
    cont = ref.solve(d, fields=False)
    assert cont.converged and cont.diagnostics["topology"] == cold.diagnostics["topology"]
    assert abs(cold.force / cont.force - 1.0) < 1e-9
