"""
The master curve's interpolation: quintic in (log d, log F) on a smooth piece, cubic where the
knots crowd towards a break; breaks split the curve; the table is reproduced exactly.
"""

import numpy as np
from scipy.interpolate import CubicSpline

from cell_injection.mechanics.master_curve import MasterCurve, _LogSpline, refinement_points

DELTA = np.unique(np.concatenate([np.geomspace(0.012, 0.1, 14), np.linspace(0.1, 0.8, 36)]))


def smooth_force(d):
    """A smooth force law with a varying power (d^2.4 at small d, stiffer at large)."""
    return d**2.4 * np.exp(1.5 * d + 0.8 * d**2)


def curve(force, breaks=()):
    return MasterCurve(DELTA, force(DELTA), force(DELTA), force(DELTA), formulation="test",
                       tip_ratio=0.1, law="test", breaks=breaks)


def test_smooth_piece_is_quintic_and_beats_the_cubic():
    """On a smooth curve the quintic is chosen and its error is far below the cubic's."""
    spline = _LogSpline.fit(DELTA, smooth_force(DELTA))
    assert spline.c.shape[0] == 6
    x = np.sort(np.random.default_rng(1).uniform(0.0125, 0.79, 400))
    exact = smooth_force(x)
    err5 = np.max(np.abs(spline.vector(x) / exact - 1.0))
    cubic = CubicSpline(np.log(DELTA), np.log(smooth_force(DELTA)), bc_type="not-a-knot")
    err3 = np.max(np.abs(np.exp(cubic(np.log(x))) / exact - 1.0))
    assert err5 < 0.1 * err3
    assert err5 < 1e-7
    # scalar and vectorised queries agree, and the knots are reproduced
    assert np.allclose([spline.scalar(v) for v in x[:20]], spline.vector(x[:20]), rtol=1e-13)
    assert np.allclose(spline.vector(DELTA), smooth_force(DELTA), rtol=1e-12)


def test_singular_piece_stays_cubic():
    """
    A piece with a d^1.5 singularity at its start (a band opening like sqrt) is kept cubic:
    the spline through every other knot says the quintic is no better there.
    """
    d0 = 0.05
    d = d0 + (0.06 - d0) * np.geomspace(1e-3, 1.0, 12)

    def force(x):
        return 1.0 + x + 30.0 * (x - d0) ** 1.5

    assert _LogSpline.fit(d, force(d)).c.shape[0] == 4


def test_breaks_split_the_curve_and_keep_its_error_local():
    """
    A kink (slope jump) at a break: split there, the curve is as accurate on both sides as a
    smooth one; unsplit, the kink spoils it.
    """
    d_star = 0.31

    def kinked(x):
        return smooth_force(x) * (1.0 + 0.05 * np.maximum(x - d_star, 0.0))

    table = np.unique(np.append(DELTA, d_star))

    def build(breaks):
        return MasterCurve(table, kinked(table), kinked(table), kinked(table),
                           formulation="test", tip_ratio=0.1, law="test", breaks=breaks)

    x = np.linspace(0.2, 0.4, 201)
    split = np.max(np.abs(build([d_star]).force(x) / kinked(x) - 1.0))
    joined = np.max(np.abs(build([]).force(x) / kinked(x) - 1.0))
    assert split < 1e-7 < joined


def test_refinement_adds_states_where_the_table_does_not_resolve_the_curve():
    """
    A force with a narrow feature (a relative step of 1e-3 over about 0.01 in d at d = 0.35)
    on the default table: the refinement asks for states mostly near it, and after a few
    passes it asks for none and the curve is within 1e-6 of the law everywhere (it was off
    by 1e-4).  A smooth law needs no state.
    """
    d_f = 0.35

    def featured(x):
        return smooth_force(x) * (1.0 + 5e-4 * np.tanh((x - d_f) / 0.005))

    assert refinement_points(DELTA, smooth_force(DELTA), tol=1e-6) == []
    table = DELTA.copy()
    x = np.linspace(0.02, 0.79, 4001)

    def error(t):
        c = MasterCurve(t, featured(t), featured(t), featured(t), formulation="test",
                        tip_ratio=0.1, law="test")
        return np.max(np.abs(c.force(x) / featured(x) - 1.0))

    before = error(table)
    added = []
    for _ in range(6):
        new = refinement_points(table, featured(table), tol=1e-6)
        if not new:
            break
        added += new
        table = np.unique(np.concatenate([table, new]))
    assert not new
    assert before > 1e-5 and error(table) < 1e-6, (before, error(table), table.size)
    near = sum(abs(p - d_f) < 0.05 for p in added)
    assert near > len(added) / 2, added
