"""
The plain membrane below the moving edge's reach: node-wise (active-set) substrate contact.

The states are checked by the discrete KKT conditions node by node, by second-order
optimality, by F = dU/dd and force balance, against the moving-edge solver where both run,
against the relaxed (tension-field) collocation solver with the same contact treatment, and by
the bound U_plain >= U_relaxed (the relaxed density is below the plain one pointwise).
"""

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.mechanics import MooneyRivlin
from cell_injection.mechanics.formulations import backend
from cell_injection.mechanics.variational import energy_curve, envelope_check, solve_energy

MR = MooneyRivlin(0.2)
TIP = 0.08
# from the table's start to just below where the moving edge stops (about 0.285)
DELTAS = (0.012, 0.03, 0.1, 0.2, 0.27)


@pytest.fixture(scope="module")
def plain():
    sols = energy_curve(TIP, MR, DELTAS, fields=True)
    assert all(s.converged for s in sols), [s.message for s in sols]
    return sols


@pytest.fixture(scope="module")
def relaxed():
    return backend("tension-field", TIP, MR)


def test_plain_minima_exist_down_to_the_table_start(plain):
    for s in plain:
        d = s.diagnostics
        assert d["substrate_contact"] == "node-wise (active set)"
        # discrete KKT node by node: the substrate pushes on every disc node, no free node
        # lies below it, and the state is a strict local minimum (Hessian > 0, KKT inertia)
        assert d["kkt"]["min_reaction_ratio"] >= 0.0 and d["kkt"]["min_free_eta"] > 0.0
        assert d["second_order_minimum"]
        assert s.force_balance_error < 1e-8 and abs(s.volume_error) < 1e-10
    # the contact disc grows and the force rises with the deformation
    assert np.all(np.diff([s.contact_radius for s in plain]) > 0)
    assert np.all(np.diff([s.force for s in plain]) > 0)


def test_the_plain_membrane_is_compressed_where_it_touches(plain):
    # what stops the moving edge: the contact disc is in meridional compression up to B
    for s in plain:
        ab = s.fields.region == "AB"
        assert np.min(s.fields.tension_m[ab]) < 0.0
        assert any(w.direction == "meridional" and w.min_stress < 0 for w in s.wrinkles)


def test_force_is_the_derivative_of_the_energy(plain):
    for s in plain[2:4]:
        du, rel = envelope_check(s, MR, step=1e-4)
        assert rel < 1e-5, (s.deformation, du, s.force)


def test_the_relaxed_minimum_is_below_the_plain_one(plain, relaxed):
    # w_relaxed <= w pointwise over the same admissible shapes: its minimum is lower, its
    # cell softer
    for s in plain[1:4]:
        tf = relaxed.solve(s.deformation, fields=False)
        assert tf.converged and tf.energy < s.energy and tf.force < s.force


def test_node_wise_contact_reproduces_the_collocation_solution_of_the_relaxed_membrane():
    # the same contact treatment with the relaxed energy against the default's independent
    # collocation solver (region boundaries as unknowns): 400 elements resolve B to 2e-3
    a = solve_energy(TIP, MR, 0.1, n_elements=400, tension_field=True, substrate_contact="nodes",
                     fields=False)
    assert a.converged and a.diagnostics["substrate_contact"] == "node-wise (active set)"
    ref = backend("tension-field", TIP, MR).solve(0.1, fields=False)
    assert ref.diagnostics["method"] == "collocation"
    assert a.force == pytest.approx(ref.force, rel=2e-3)
    assert a.energy == pytest.approx(ref.energy, rel=1e-3)


def test_node_wise_and_moving_edge_agree_where_both_run():
    nodes = solve_energy(TIP, MR, 0.35, n_elements=400, substrate_contact="nodes", fields=False)
    edge = solve_energy(TIP, MR, 0.35, n_elements=400, fields=False)
    assert nodes.converged and edge.converged
    assert edge.diagnostics["substrate_contact"] == "moving edge B"
    assert nodes.force == pytest.approx(edge.force, rel=3e-3)
    assert nodes.contact_radius == pytest.approx(edge.contact_radius, abs=0.01)


def test_a_warm_start_from_a_node_wise_state_stays_node_wise(plain):
    s = solve_energy(TIP, MR, 0.105, initial=plain[2], fields=False)
    assert s.converged and s.diagnostics["substrate_contact"] == "node-wise (active set)"
    assert plain[2].force < s.force < plain[3].force


def test_bad_contact_option():
    with pytest.raises(ParameterError, match="substrate_contact"):
        solve_energy(TIP, MR, 0.1, substrate_contact="faces")
