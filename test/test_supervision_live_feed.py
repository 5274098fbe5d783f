"""
The supervisor's live estimate (cell_injection.supervision.live_feed): samples taken one at a
time and estimated in blocks of the data's own time give the estimate of the samples fed one by
one, whenever the caller comes back; the rig's estimator predicts the simulated puncture.
"""

import math

import numpy as np
import pytest

from cell_injection.analysis.live import STATUS_NO_CONTACT, STATUS_OK, passed_probability
from cell_injection.errors import ParameterError
from cell_injection.mechanics import CellModel
from cell_injection.sensing import SensorParameters
from cell_injection.sensing.cell_contact import SimulatedCell
from cell_injection.supervision.live_feed import LiveFeed, rig_estimator
from cell_injection.supervision.parameters import SupervisorParameters
from cell_injection.supervision.simulate import EPOCH_NS, simulate_injection


@pytest.fixture(scope="module")
def run():
    model = CellModel.preset("zebrafish")
    cell = SimulatedCell(model, cell_top_z_m=0.0)
    sim = simulate_injection(cell=cell, seed=3, pierce_velocity_m_s=1e-3)
    assert sim.true_puncture_index is not None
    return model, cell, sim


def _estimator(run):
    model, cell, sim = run
    return rig_estimator(model, cell, SensorParameters(), SupervisorParameters())


def _stamps(sim):
    return EPOCH_NS + np.round(sim.time_s * 1e9).astype(np.int64)


def _push(feed, sim, i):
    feed.push(int(_stamps(sim)[i]), sim.tip_z_m[i], sim.velocity_m_s[i],
              sim.acceleration_m_s2[i], sim.force_N[i], int(sim.motion[i]))


def test_blocks_give_the_estimate_of_the_samples_fed_one_by_one(run):
    """
    A feed polled at irregular times (a timer that runs late) against an estimator given every
    sample singly and asked at each block's last sample: the same estimates, one per 20 ms of
    samples, stamped with the block's last sample.
    """
    model, cell, sim = run
    k = sim.true_puncture_index
    feed = LiveFeed(0.02, _estimator(run))
    single = _estimator(run)
    rng = np.random.default_rng(1)
    polls = set(np.cumsum(rng.integers(1, 60, size=k)).tolist())
    got = []
    stamps = _stamps(sim)
    for i in range(k):
        _push(feed, sim, i)
        if i in polls:
            got.extend(feed.update())
    got.extend(feed.update())
    # the reference: blocks end at the first sample stamped 20 ms after the block's start
    t0 = stamps[0]
    block_of = (stamps[:k] - t0) // 20_000_000
    ends = np.flatnonzero(np.diff(block_of))  # the last sample of each complete block
    assert [s for s, _ in got] == [int(stamps[i]) for i in ends]
    want, last = {}, set(ends.tolist())
    for i in range(ends[-1] + 1):
        single.add((stamps[i] - t0) * 1e-9, sim.tip_z_m[i], sim.velocity_m_s[i],
                   sim.acceleration_m_s2[i], sim.force_N[i], int(sim.motion[i]))
        if i in last:
            want[int(stamps[i])] = single.estimate()
    statuses = set()
    for stamp, e in got:
        w = want[stamp]
        statuses.add(e.status)
        assert e.status == w.status and e.samples == w.samples
        if e.ok:
            for key in ("c1_Pa", "contact_position_m", "puncture_deformation_m",
                        "puncture_force_N", "puncture_probability"):
                assert getattr(e, key) == pytest.approx(getattr(w, key), rel=1e-9, abs=1e-12)
    # the run says "no contact yet" first, then gives numbers
    assert got[0][1].status == STATUS_NO_CONTACT and STATUS_OK in statuses
    # 50 Hz of the data's time from the first sample to the puncture
    assert len(got) >= math.floor((stamps[k - 1] - t0) * 1e-9 * 50.0) - 1


def test_the_rig_estimator_predicts_the_puncture_it_then_sees(run):
    """At 90 % of the true deformation the interval holds the simulated puncture."""
    model, cell, sim = run
    k = sim.true_puncture_index
    d_true = float(sim.deformation_m[k - 1])
    feed = LiveFeed(0.02, _estimator(run))
    at90 = None
    for i in range(k):
        _push(feed, sim, i)
        for _, e in feed.update():
            if at90 is None and sim.deformation_m[i] >= 0.9 * d_true:
                at90 = e
    assert at90 is not None and at90.ok, at90
    lo, hi = at90.puncture_deformation_ci95_m
    assert lo <= d_true <= hi
    assert at90.puncture_deformation_m == pytest.approx(d_true, rel=0.05)
    # not yet passed: the probability is below one half, and the tip is above the estimate
    assert at90.puncture_probability < 0.5
    assert sim.tip_z_m[i] > at90.puncture_position_m


def test_a_late_estimator_takes_the_backlog_without_numbers_before():
    """Blocks before the estimator exists say why; the backlog then goes in unestimated."""

    class Counting:
        def __init__(self):
            self.samples = 0

        def add(self, t, z, v, a, f, motion):
            self.samples += len(t)

        def estimate(self):
            return self.samples

    feed = LiveFeed(0.01)
    for i in range(55):                    # 1 kHz: blocks of 10 samples, 5 complete
        feed.push(i * 1_000_000, 0.0, 0.0, 0.0, 0.0)
    early = feed.update()
    assert len(early) == 5 and all(e.c1_Pa is None and "not loaded" in e.message
                                   for _, e in early)
    feed.estimator = Counting()
    for i in range(55, 80):
        feed.push(i * 1_000_000, 0.0, 0.0, 0.0, 0.0)
    late = feed.update()
    # two new blocks, each estimated after the 50 backlog samples went in
    assert [e for _, e in late] == [60, 70]
    assert [s for s, _ in late] == [59_000_000, 69_000_000]


def test_passed_probability_is_a_split_normal():
    # the tip at the estimate: one half; 1.96 half-widths past it on the lower side: 97.5 %
    assert passed_probability(0.0, 0.0, -2.0, 1.0) == pytest.approx(0.5)
    assert passed_probability(-2.0, 0.0, -2.0, 1.0) == pytest.approx(0.975, abs=1e-6)
    assert passed_probability(1.0, 0.0, -2.0, 1.0) == pytest.approx(0.025, abs=1e-6)


def test_bad_feed_parameters_are_named():
    with pytest.raises(ParameterError, match="period_s"):
        LiveFeed(0.0)
    with pytest.raises(ParameterError, match="max_blocks"):
        LiveFeed(0.02, max_blocks=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_early_stop_reduces_the_overshoot_after_the_breakage(run, seed):
    """
    1 mm/s, the same seed with the early stop off and on: the stop comes after the membrane
    broke in both, sooner with it on (the reason says so), and the tip travels less beyond the
    breakage (about 30 um without, 20 um with it: benchmarks/early_stop.py).
    """
    model, _, _ = run
    out = {}
    for early in (False, True):
        cell = SimulatedCell(model, cell_top_z_m=0.0)
        sim = simulate_injection(cell=cell, seed=seed, pierce_velocity_m_s=1e-3,
                                 supervisor={"early_stop": early})
        k = sim.true_puncture_index
        assert k is not None and sim.final_phase.label == "done"
        assert bool(sim.estimates) == early        # the estimate runs for the early stop
        (detected,) = [tr for tr in sim.transitions if tr.to_phase.label == "punctured"]
        assert detected.time_s > sim.time_s[k]     # never before the membrane broke
        assert ("early stop" in detected.reason) == early
        out[early] = (detected.time_s, sim.true_tip_z_m[k] - sim.true_tip_z_m[k:].min())
    assert out[True][0] < out[False][0] - 5e-3
    assert out[True][1] < out[False][1] - 5e-6
