"""The live estimate of the puncture (cell_injection.analysis.live) on small simulated runs."""

import math
from dataclasses import replace

import numpy as np
import pytest

from cell_injection.analysis.chain import ChainSpec, ForwardChain
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.live import (STATUS_NO_CONTACT, STATUS_OK, LiveEstimator,
                                          PunctureCriterion, rate_law_shape)
from cell_injection.analysis.specs import cell_spec, chain_spec
from cell_injection.errors import ParameterError
from cell_injection.mechanics import CellModel
from cell_injection.sensing import SensorParameters
from cell_injection.sensing.cell_contact import SimulatedCell
from cell_injection.supervision.simulate import simulate_injection

CURVES = CurveCache()


@pytest.fixture(scope="module")
def model():
    return CellModel.preset("zebrafish")


def simulate(model, noise_scale=1.0, seed=4, **kw):
    cell = SimulatedCell(model, cell_top_z_m=0.0)
    sensor = SensorParameters()
    sensor = replace(sensor, noise_std_V=noise_scale * sensor.noise_std_V)
    sim = simulate_injection(cell=cell, sensor=sensor, seed=seed, **kw)
    assert sim.true_puncture_index is not None
    return cell, sim


def estimator(model, cell, sim, prior=None):
    return LiveEstimator(CURVES(cell_spec(sim.metadata, "run")),
                         ForwardChain(chain_spec(sim.metadata, 1000.0)),
                         PunctureCriterion.of_cell(cell), z_top_m=100e-6, z_bottom_m=-300e-6,
                         c1_shape=rate_law_shape(model.rate_law), contact_prior=prior,
                         max_velocity_m_s=float(sim.metadata["supervisor"]
                                                ["pierce_max_velocity_m_s"]))


def feed(est, sim, stop, block=20, start=0):
    out = []
    for i0 in range(start, stop, block):
        sl = slice(i0, min(i0 + block, stop))
        est.add(sim.time_s[sl], sim.tip_z_m[sl], sim.velocity_m_s[sl], sim.acceleration_m_s2[sl],
                sim.force_N[sl], sim.motion[sl])
        out.append((sl.stop - 1, est.estimate()))
    return out


@pytest.fixture(scope="module")
def quiet_run(model):
    """1 mm/s with a tenth of the default noise."""
    return simulate(model, noise_scale=0.1, pierce_velocity_m_s=1e-3)


def test_before_contact_it_says_so_without_numbers(model, quiet_run):
    cell, sim = quiet_run
    est = estimator(model, cell, sim)
    first = int(np.flatnonzero(sim.in_contact)[0])
    trace = feed(est, sim, first)
    assert trace and all(e.status == STATUS_NO_CONTACT for _, e in trace)
    e = trace[-1][1]
    assert e.c1_Pa is None and e.puncture_deformation_m is None and e.contact_position_m is None


def test_quiet_record_predicts_the_puncture_the_cell_then_makes(model, quiet_run):
    """
    With little noise the prediction at 90 % of the way is the simulated cell's puncture: the
    same criterion, model and sensor chain, recovered from the force alone (no prior).
    """
    cell, sim = quiet_run
    k = sim.true_puncture_index
    d_true = float(sim.deformation_m[k - 1])
    trace = feed(estimator(model, cell, sim), sim, k)
    j, e = next((j, e) for j, e in trace if sim.deformation_m[j] >= 0.9 * d_true)
    assert e.status == STATUS_OK, e.message
    # the membrane broke between the last intact sample and the next one
    d_lo, d_hi = sim.deformation_m[k - 1], sim.deformation_m[k]
    assert 0.98 * d_lo <= e.puncture_deformation_m <= 1.02 * d_hi
    f_lo, f_hi = (float(model.force_N(d, 1e-3)) for d in (d_lo, d_hi))
    assert 0.97 * f_lo <= e.puncture_force_N <= 1.03 * f_hi
    assert e.c1_Pa == pytest.approx(float(sim.c1_Pa[j]), rel=0.04)
    assert e.contact_position_m == pytest.approx(0.0, abs=1.5e-6)
    lo, hi = e.puncture_deformation_ci95_m
    assert lo <= d_lo and d_hi <= hi and hi - lo < 0.1 * d_true
    lo, hi = e.c1_ci95_Pa
    assert lo <= sim.c1_Pa[j] <= hi
    lo, hi = e.contact_ci95_m
    assert lo <= e.contact_position_m <= hi
    # the tip position at the puncture follows from the contact and the deformation
    assert e.puncture_position_m == pytest.approx(e.contact_position_m - e.puncture_deformation_m)


def test_incremental_equals_batch(model, quiet_run):
    """
    Blocks of 7 samples give the estimate of the whole record at once (the filter state and
    the undone amplifier decay carry over between updates).
    """
    cell, sim = quiet_run
    k = sim.true_puncture_index
    a = feed(estimator(model, cell, sim), sim, k, block=7)[-1][1]
    b = feed(estimator(model, cell, sim), sim, k, block=k)[-1][1]
    assert a.status == b.status == STATUS_OK
    for key in ("c1_Pa", "contact_position_m", "puncture_deformation_m", "puncture_force_N"):
        assert getattr(a, key) == pytest.approx(getattr(b, key), rel=1e-9, abs=1e-15)


def test_constant_velocity_forecast_is_the_master_curve_root(model, quiet_run):
    """
    At constant velocity the predicted deformation is where the peak stress C1 s(d / r0)
    reaches the strength: checked against the master curve's own bisection.
    """
    cell, sim = quiet_run
    k = sim.true_puncture_index
    e = feed(estimator(model, cell, sim), sim, k)[-1][1]
    c1 = e.c1_Pa
    strength = cell.strength_Pa(c1) if hasattr(cell, "strength_Pa") else cell.critical_stress_Pa
    delta = model.master_curve.deformation_at_stress(strength / c1)
    assert e.puncture_deformation_m == pytest.approx(delta * model.geometry.cell_radius_m,
                                                     rel=2e-3)


def test_default_noise_interval_covers_and_prior_narrows(model):
    """
    At the default noise, 90 % of the way: the 95 % intervals cover the truth, and a prior on
    the cell top (the microscope, 5 um, centre off the truth by 3 um) narrows the contact's.
    """
    cell, sim = simulate(model, pierce_velocity_m_s=0.5e-3, seed=11)
    k = sim.true_puncture_index
    d_true = float(sim.deformation_m[k - 1])
    j = int(np.argmax(sim.deformation_m >= 0.9 * d_true))
    plain = feed(estimator(model, cell, sim), sim, j + 1)[-1][1]
    prior = feed(estimator(model, cell, sim, prior=(3e-6, 5e-6)), sim, j + 1)[-1][1]
    for e in (plain, prior):
        assert e.status == STATUS_OK, e.message
        lo, hi = e.puncture_deformation_ci95_m
        assert lo <= d_true <= hi
        lo, hi = e.contact_ci95_m
        assert lo - 1e-6 <= 0.0 <= hi + 1e-6
    width = [e.contact_ci95_m[1] - e.contact_ci95_m[0] for e in (plain, prior)]
    assert width[1] < width[0]


def test_bad_input_is_named(model, quiet_run):
    cell, sim = quiet_run
    curve = CURVES(cell_spec(sim.metadata, "run"))
    crit = PunctureCriterion.of_cell(cell)
    with pytest.raises(ParameterError, match="lowpass_cutoff_Hz"):
        LiveEstimator(curve, ForwardChain(ChainSpec(1000.0)), crit, z_top_m=1e-4, z_bottom_m=0.0)
    chain = ForwardChain(chain_spec(sim.metadata, 1000.0))
    with pytest.raises(ParameterError, match="z_bottom_m"):
        LiveEstimator(curve, chain, crit, z_top_m=0.0, z_bottom_m=1e-4)
    with pytest.raises(ParameterError, match="contact_prior"):
        LiveEstimator(curve, chain, crit, z_top_m=1e-4, z_bottom_m=0.0,
                      contact_prior=(0.0, 0.0))
    est = LiveEstimator(curve, chain, crit, z_top_m=1e-4, z_bottom_m=0.0)
    with pytest.raises(ParameterError, match="force_N"):
        est.add([0.0, 0.001], [1e-4, 1e-4], [0.0, 0.0], [0.0, 0.0], [0.0])
    assert est.estimate().status == STATUS_NO_CONTACT
    assert math.isnan(est.estimate().time_s)


def test_forecast_along_a_planned_motion_agrees_with_the_closed_form(model, quiet_run):
    """
    A planned motion that is the constant velocity itself: the forecast along the travel grid
    gives the closed-form constant-velocity prediction.
    """
    cell, sim = quiet_run
    k = sim.true_puncture_index
    plain = feed(estimator(model, cell, sim), sim, k)[-1][1]
    est = estimator(model, cell, sim)
    est.planned_rate = lambda z: (np.full(np.shape(z), 1e-3), np.zeros(np.shape(z)))
    planned = feed(est, sim, k)[-1][1]
    assert planned.status == plain.status == STATUS_OK
    assert planned.puncture_deformation_m == pytest.approx(plain.puncture_deformation_m,
                                                           rel=2e-3)
    assert planned.puncture_force_N == pytest.approx(plain.puncture_force_N, rel=5e-3)
