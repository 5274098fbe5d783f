"""
The campaign figures as a reader sees them: whole titles and notes, no overlapping phase
names, the force-deformation axis starting at the contact.
"""

import itertools

import pytest

from cell_injection.analysis import figures
from cell_injection.analysis.campaign import AnalysisOptions, analyze
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.loaders import load_mcap
from cell_injection.mechanics.rate_law import ZEBRAFISH
from cell_injection.supervision.simulate import simulate_injection


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    from supervision_fakes import fake_cell
    from test_analysis_supervisor_log import stand_in_curve

    tmp = tmp_path_factory.mktemp("figs")
    name = "injection_20261215T101010_123456Z_constant_velocity_run_of_the_long_campaign_at_1mm_s"
    paths = [tmp / f"{name}_{k}" for k in range(2)]
    for k, p in enumerate(paths):
        simulate_injection(cell=fake_cell(), pierce_velocity_m_s=1e-3 * (1.0 + k), seed=3 + k,
                           log_path=p)
    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=1)
    c = analyze([(str(p), (lambda p=p: load_mcap(p))) for p in paths], opts,
                curves=CurveCache(stand_in_curve), progress=None)
    kept = []
    real = figures._plt()

    class KeepOpen:                       # the figures as written, before they are closed
        def __getattr__(self, name):
            return getattr(real, name)

        def close(self, fig):
            kept.append(fig)

    mp = pytest.MonkeyPatch()
    mp.setattr(figures, "_plt", lambda: KeepOpen())
    written = figures.write_figures(c, tmp / "out")
    mp.undo()
    yield c, written, kept
    for fig in kept:
        real.close(fig)


def _inside(fig, artist, renderer):
    bb, fb = artist.get_window_extent(renderer), fig.bbox
    return bb.x0 >= fb.x0 - 1 and bb.x1 <= fb.x1 + 1 and bb.y0 >= fb.y0 - 1 and bb.y1 <= fb.y1 + 1


def test_titles_and_notes_are_whole(drawn):
    c, written, kept = drawn
    assert len(written) == len(kept) == 6       # 2 per run, Fig. 10a, Fig. 11 (no accelerated run)
    for fig in kept:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        for ax in fig.axes:
            for t in [ax.title, *ax.texts]:
                if t.get_text():
                    assert _inside(fig, t, r), t.get_text()
    titles = [ax.get_title() for fig in kept for ax in fig.axes]
    # the full file name is in the title of each run's figures
    assert sum(c.runs[0].source.split("/")[-1] in t.replace("\n", "") for t in titles) == 2


def test_phase_names_do_not_overlap(drawn):
    _, written, kept = drawn
    for fig in kept:
        ax = fig.axes[0]
        if ax.get_xlabel() != "time [s]":
            continue
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        boxes = [t.get_window_extent(r) for t in ax.texts]
        assert len(boxes) >= 5
        for a, b in itertools.combinations(boxes, 2):
            assert not a.overlaps(b)


def test_force_deformation_starts_at_the_contact(drawn):
    c, _, kept = drawn
    axes = [fig.axes[0] for fig in kept if fig.axes[0].get_xlabel().startswith("deformation")
            and "Fig. 11" not in fig.axes[0].get_title()]
    assert len(axes) == 2
    for ax, e in zip(axes, c.ok_runs):
        lo, hi = ax.get_xlim()
        d_c = 1e6 * e.fit.puncture_deformation_m
        assert -0.05 * d_c <= lo <= 0.0 and d_c <= hi <= 1.1 * d_c
