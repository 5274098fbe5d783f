"""
Topology changes of the collocation solver's edge-wrapping branch (rho0/r0 0.2, alpha 0.2): the
wrinkled band outside the needle edge vanishes near d/r0 0.0466 as d falls.  Continuation
removes it (or puts it in) by itself, the state where it appears is found from the band-less
side, and the master curve is split there.
"""

import pytest

from cell_injection.mechanics import MooneyRivlin
from cell_injection.mechanics import tension_field_collocation as tc
from cell_injection.mechanics.formulations import TensionFieldBackend
from cell_injection.mechanics.master_curve import MasterCurve

LAW = MooneyRivlin(0.2)
TIP = 0.2
BAND = "slack core | substrate | taut | wrinkled | taut | needle | slack core"
NO_BAND = "slack core | substrate | taut | needle | slack core"


def raw_of(sol):
    return sol.diagnostics["warm_start"]["collocation"]


@pytest.fixture(scope="module")
def below_and_above():
    """States either side of the band's appearance, each from its own solver."""
    low = tc.CollocationSolver(TIP, LAW)
    high = tc.CollocationSolver(TIP, LAW)
    a = low.solve(0.0455)
    b = high.solve(0.052)
    assert a.converged and b.converged, (a.message, b.message)
    assert a.diagnostics["topology"] == NO_BAND and b.diagnostics["topology"] == BAND
    return low, a, high, b


def test_continuation_removes_and_inserts_the_band(below_and_above):
    """
    Down across the change the band is removed, up across it put in, without an element
    seed; either way the state is the one reached from the other side (the same discrete
    solution, forces within 1e-9).
    """
    low, a, high, b = below_and_above
    down = high.solve(0.044, initial=b)
    up = low.solve(0.048, initial=a)
    assert down.converged and up.converged, (down.message, up.message)
    assert down.diagnostics["topology"] == NO_BAND and up.diagnostics["topology"] == BAND
    for sol in (down, up):
        assert "element" not in sol.diagnostics["seed"]
    same_low = low.solve(0.044, initial=a)
    same_high = high.solve(0.048, initial=b)
    assert abs(down.force / same_low.force - 1.0) < 1e-9
    assert abs(up.force / same_high.force - 1.0) < 1e-9


def test_limit_agrees_with_the_band_width_law(below_and_above):
    """
    The state where the band appears, found from the band-less side (the least hoop tension
    inside the taut region reaches zero), against the band side: its width squared is about
    linear in d (the band opens like sqrt(d - d*)), and extrapolated to zero from d* + h and
    d* + 2h it lands on d* ever closer as h falls.
    """
    low, a, high, b = below_and_above
    lim = low.topology_limit(raw_of(a), raw_of(b).layout.topology, b.deformation)
    assert lim is not None
    d_star = lim.deformation
    assert a.deformation < d_star < b.deformation
    least, _ = low._interior_least_hoop_tension(lim.layout, lim.z, 1)
    assert abs(least) < 1e-10

    def width_squared(x):
        p = high.solve(x, initial=b).diagnostics["parameters"]
        return (p["psi_w1"] - p["psi_w0"]) ** 2

    gaps = []
    for h in (4e-4, 1e-4):
        w1, w2 = width_squared(d_star + h), width_squared(d_star + 2 * h)
        gaps.append(abs(d_star + h - w1 * h / (w2 - w1) - d_star))
    assert gaps[1] < 0.5 * gaps[0]
    assert gaps[1] < 2e-5


def test_master_curve_is_split_where_the_band_appears():
    """
    A master curve over the change has a break at the located d*, knots graded towards it on
    the band side, and its force matches direct solves near the change.
    """
    table = [0.044, 0.046, 0.048, 0.05, 0.052, 0.055, 0.058]
    sols = TensionFieldBackend(TIP, LAW).master_states(table)
    breaks = [s for s in sols if s.diagnostics.get("curve_break")]
    assert len(breaks) == 1
    d_star = breaks[0].deformation
    assert 0.0465 < d_star < 0.0467
    knots = sorted(s.deformation for s in sols if d_star < s.deformation < 0.048)
    assert len(knots) >= 2 and all(s.diagnostics["topology"] == BAND for s in sols
                                   if d_star < s.deformation)
    curve = MasterCurve.from_solutions(sols)
    assert curve.breaks == (d_star,)
    direct = tc.CollocationSolver(TIP, LAW)
    for x in (0.0535, 0.049, 0.0475, 0.0467):            # a sweep of its own, downwards
        sol = direct.solve(x)
        assert abs(curve.force(x) / sol.force - 1.0) < 2e-6, x


def test_cold_start_continues_from_a_stored_state(below_and_above):
    """
    A cold solve next to the change, where no stored state converges at the requested d
    (their region structure is another), starts from the nearest stored state at its own d
    and continues: the same state as the sweep's (forces within 1e-9).
    """
    low, a, high, b = below_and_above
    cold = tc.CollocationSolver(TIP, LAW).solve(0.0475)
    assert cold.converged, cold.message
    assert "continued" in cold.diagnostics["seed"]
    assert abs(cold.force / high.solve(0.0475, initial=b).force - 1.0) < 1e-9


def test_refinement_resolves_the_curve_between_the_contact_switch_and_the_band(monkeypatch):
    """
    A coarse table over the switch to face contact (0.0409) and the band's appearance
    (0.0466): without refinement the cached force is off by 1e-5 to 1e-4 between them; the
    refinement adds states there (continued, of the piece's own region structure) and brings
    it below 1e-6, and no probe gets worse.
    """
    import numpy as np

    from cell_injection.mechanics import formulations

    table = np.geomspace(0.03, 0.08, 12)
    probes = [0.0415, 0.043, 0.0455, 0.055, 0.062]
    direct = tc.CollocationSolver(TIP, LAW)
    ref = {x: direct.solve(x, fields=False).force for x in sorted(probes, reverse=True)}
    err = {}
    for passes in (0, formulations.REFINE_PASSES):
        monkeypatch.setattr(formulations, "REFINE_PASSES", passes)
        sols = TensionFieldBackend(TIP, LAW).master_states(table)
        curve = MasterCurve.from_solutions(sols)
        err[passes] = (np.array([abs(curve.force(x) / ref[x] - 1.0) for x in probes]),
                       curve.delta.size)
    (coarse, n0), (fine, n1) = err[0], err[formulations.REFINE_PASSES]
    assert n1 > n0
    assert np.max(coarse[1:3]) > 1e-5 and np.max(fine) < 1e-6, (coarse, fine)
    assert np.all(fine <= coarse * 1.01 + 1e-9)
