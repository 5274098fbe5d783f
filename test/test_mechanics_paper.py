"""The paper's formulation (collocation solver): conservation, balance, continuity, reach."""

import numpy as np
import pytest

from cell_injection.errors import ParameterError
from cell_injection.mechanics import MooneyRivlin
from cell_injection.mechanics.ode_solver import PaperSolver
from cell_injection.mechanics.state import SolveStatus

DELTAS = (0.4, 0.5, 0.6)


@pytest.fixture(scope="module")
def solver():
    return PaperSolver(0.08, MooneyRivlin(0.2))


@pytest.fixture(scope="module")
def states(solver):
    out = [solver.solve(d) for d in DELTAS]
    assert all(s.converged for s in out), [s.message for s in out]
    return out


def test_requested_deformation_and_volume(states):
    for d, s in zip(DELTAS, states):
        assert s.deformation == pytest.approx(d, abs=1e-9)
        # volume from the shape by independent quadrature, not the solver's own V state
        assert abs(s.volume_error) < 1e-5


def test_global_force_balance(states):
    # substrate reaction P pi rho_B^2 (Eq. 31) against the needle reaction computed at E from
    # the membrane tension there: P pi rho0^2 - 2 pi rho0 T_m sin(phi_E)
    for s in states:
        assert s.force_balance_error < 1e-6
        assert s.diagnostics["force_needle"] == pytest.approx(s.force, rel=1e-6)


def test_tension_continuity_at_B_and_E(states):
    for s in states:
        f = s.fields
        ab, be, ef = (np.flatnonzero(f.region == r) for r in ("AB", "BE", "EF"))
        # the disc's last sample and the free membrane's first are a sample apart: compare the
        # free membrane at B with the disc extrapolated to B
        psi_b = s.psi_b
        tm_disc = np.polyval(np.polyfit(f.psi_rad[ab[-4:]], f.tension_m[ab[-4:]], 3), psi_b)
        assert tm_disc == pytest.approx(f.tension_m[be[0]], abs=1e-4)
        tm_needle = np.polyval(np.polyfit(f.psi_rad[ef[:4]], f.tension_m[ef[:4]], 3), s.psi_e)
        assert tm_needle == pytest.approx(f.tension_m[be[-1]], abs=1e-4)


def test_force_and_pressure_increase_with_deformation(states):
    f = [s.force for s in states]
    p = [s.pressure for s in states]
    assert all(np.diff(f) > 0) and all(np.diff(p) > 0)


def test_shape_features_of_the_paper_formulation(states):
    for s in states:
        # the membrane rises into a crest above the needle face, then meets the edge with a kink
        assert s.diagnostics["crest_height"] > s.diagnostics["needle_height"]
        assert s.diagnostics["kink_angle_E_rad"] > 0.1
        # contact angles in the order of Fig. 4
        assert 0 < s.psi_b < s.psi_c < s.psi_d < s.psi_e < np.pi
        # tangential departure at B with positive meridional tension (the paper's Eq. 33)
        assert s.diagnostics["tension_m_at_B"] > 0
        # the contact disc is compressed at its centre (stretch below 1): a wrinkling region
        assert s.diagnostics["stretch_A"] < 1.0
        assert any(w.direction == "meridional" or w.direction == "hoop" for w in s.wrinkles)


def test_tension_at_B_vanishes_towards_the_reach(states):
    # T_m(B) decreases as d decreases: the formulation ends where it reaches zero
    tb = [s.diagnostics["tension_m_at_B"] for s in states]
    assert tb[0] < tb[1] < tb[2]


def test_below_the_reach_is_a_typed_failure(solver):
    s = solver.solve(0.2, fields=False)
    assert not s.converged
    assert s.status is SolveStatus.NO_SOLUTION
    assert "delta" in s.message
    assert s.force is None and s.pressure is None and s.fields is None


def test_bad_input(solver):
    with pytest.raises(ParameterError, match="deformation"):
        solver.solve(-0.1)
    with pytest.raises(ParameterError, match="deformation"):
        solver.solve(float("nan"))
    with pytest.raises(ParameterError, match="psi_b"):
        solver.solve(psi_b=2.0)
    with pytest.raises(ParameterError, match="tip_ratio"):
        PaperSolver(1.2, MooneyRivlin(0.2))


def test_outside_its_domain_the_answer_names_the_boundary_without_a_solve(solver, monkeypatch):
    dom = solver.domain()
    # the lower end is where T_m(B) vanishes: the states computed above it carry a positive
    # tension that falls towards it, and the extrapolated zero lies below the lowest state
    assert 0.25 < dom.delta_zero_tension < dom.delta_min < 0.4 < dom.delta_max
    assert 0.0 < dom.tension_m_at_b_min < 1e-3
    calls = []
    monkeypatch.setattr(solver, "_bvp", lambda *a, **k: calls.append(1) or (None, "called"))
    for kw in (dict(deformation=0.2), dict(psi_b=0.4), dict(deformation=1.5)):
        s = solver.solve(**kw)
        assert not s.converged and s.force is None
        assert f"[{dom.delta_min:.4g}, {dom.delta_max:.4g}]" in s.message
        assert f"[{dom.psi_b_min:.4g}, {dom.psi_b_max:.4g}]" in s.message
    assert not calls                                   # answered from the domain, no solve
    assert solver.solve(psi_b=0.4).status is SolveStatus.NO_SOLUTION
    assert solver.solve(deformation=1.5).status is SolveStatus.OUT_OF_REACH


def test_inside_its_domain_the_answer_is_a_direct_solve(solver, states):
    dom = solver.domain()
    # a fresh solver (the domain known, but its own first state and continuation from it)
    # gives the state the mapping solver gives
    fresh = PaperSolver(0.08, MooneyRivlin(0.2))
    s = fresh.solve(0.5, fields=False)
    assert s.converged and len(fresh._states) < len(solver._states)
    assert s.force == pytest.approx(states[1].force, rel=1e-5)
    # the domain's own ends are states
    for d in (dom.delta_min, dom.delta_max):
        end = solver.solve(d, fields=False)
        assert end.converged and end.deformation == pytest.approx(d, abs=1e-9)


def test_a_cell_without_any_state_is_mapped_once(monkeypatch):
    monkeypatch.setenv("CELL_INJECTION_CACHE", "")
    s = PaperSolver(0.08, MooneyRivlin(0.31))              # a law no other test maps
    tries = []
    monkeypatch.setattr(s, "_nearest", lambda d: tries.append(d) or (None, "start failed"))
    for d in (0.3, 0.5):
        out = s.solve(d)
        assert out.status is SolveStatus.NO_SOLUTION and "start failed" in out.message
    assert len(tries) == 1                                  # the empty domain is kept


def test_the_domain_is_kept_on_disk_and_read_only_for_its_own_cell(solver, tmp_path, monkeypatch):
    """
    Mapped once per cell: a later process reads the file; another spec or a damaged file is
    mapped anew.
    """
    import json

    from cell_injection.mechanics import ode_solver

    mapped = solver.domain()
    monkeypatch.setenv("CELL_INJECTION_CACHE", str(tmp_path))
    calls = []

    def fresh(alpha=0.2):
        """A solver as in a new process: nothing in memory; its mapping is counted."""
        monkeypatch.setattr(ode_solver, "_DOMAINS", {})
        s = PaperSolver(0.08, MooneyRivlin(alpha))
        monkeypatch.setattr(s, "_map_domain", lambda: calls.append(alpha) or mapped)
        monkeypatch.setattr(s, "_bvp", lambda *a, **k: pytest.fail("solved outside the domain"))
        return s

    assert fresh().domain() == mapped and calls == [0.2]
    files = list(tmp_path.iterdir())
    assert [f.name for f in files] == [f"paper-domain-{fresh()._domain_key()}.json"]
    second = fresh()
    assert second.domain() == mapped and calls == [0.2]      # read, not mapped again
    out = second.solve(0.2, fields=False)                     # answered from the file
    assert out.status is SolveStatus.NO_SOLUTION and out.force is None
    assert f"[{mapped.delta_min:.4g}, {mapped.delta_max:.4g}]" in out.message
    # a file of another version under this cell's name is not read
    stored = json.loads(files[0].read_text())
    stored["spec"]["version"] -= 1
    files[0].write_text(json.dumps(stored))
    assert fresh().domain() == mapped and calls == [0.2, 0.2]
    assert json.loads(files[0].read_text())["spec"]["version"] == ode_solver.DOMAIN_VERSION
    # nor one computed for another law, nor a damaged one
    other = json.loads(files[0].read_text())
    other["spec"]["law"] = repr(MooneyRivlin(0.3))
    files[0].write_text(json.dumps(other))
    fresh().domain()
    files[0].write_text('{"spec": ')
    fresh().domain()
    assert calls == [0.2] * 4
    # another law has a file of its own
    fresh(0.3).domain()
    assert calls[-1] == 0.3 and len(list(tmp_path.iterdir())) == 2
    assert not list(tmp_path.glob("*.tmp"))                  # written by atomic replace


def test_a_wide_tip_starts_from_the_plain_energy_minimum(monkeypatch):
    """
    rho0/r0 = 0.4, where the inflated start fails: the first state comes from the plain
    membrane's energy minimum, and the paper's states away from that start agree with the
    plain energy's (an independent discretisation of the same membrane) and balance.
    """
    from cell_injection.mechanics.variational import solve_energy

    monkeypatch.setenv("CELL_INJECTION_CACHE", "")
    s = PaperSolver(0.4, MooneyRivlin(0.2))
    tried = []
    monkeypatch.setattr(s, "_first_state", lambda a: tried.append(a) or (None, "no inflated"))
    out = s.solve(0.55, fields=False)
    assert tried == [0.45, 0.6, 0.8] and s.first_state == "plain-energy minimum"
    assert out.converged, out.message
    assert out.deformation == pytest.approx(0.55, abs=1e-9)
    assert out.diagnostics["tension_m_at_B"] > 0 and abs(out.volume_error) < 1e-5
    assert out.force_balance_error < 1e-6
    # the element solution converges to the collocation state at its own order (h^2)
    err = []
    for n in (200, 400):
        e = solve_energy(0.4, MooneyRivlin(0.2), 0.55, n_elements=n, tension_field=False)
        assert e.converged and e.diagnostics["substrate_contact"] == "moving edge B"
        err.append(abs(e.force / out.force - 1))
        assert out.psi_b == pytest.approx(e.psi_b, abs=5e-3), n
    assert err[1] < 1e-4 and 3.0 < err[0] / err[1] < 5.0, err


def test_without_any_first_state_both_starts_are_named(monkeypatch):
    monkeypatch.setenv("CELL_INJECTION_CACHE", "")
    s = PaperSolver(0.4, MooneyRivlin(0.2))
    monkeypatch.setattr(s, "_first_state", lambda a: (None, "no inflated"))
    monkeypatch.setattr(s, "_energy_start", lambda a: (None, f"no plain energy at {a}"))
    out = s.solve(0.5)
    assert out.status is SolveStatus.NO_SOLUTION and out.force is None
    assert "no inflated" in out.message and "no plain energy at 0.8" in out.message
