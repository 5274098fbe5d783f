"""
The model node's request handling (cell_injection.mechanics.prediction), without ROS.

The service is checked against a stand-in model (test/fake_cell_model.py) whose solves are
counted, so "no new solve" is observable; what is asserted is the service's own contract:
which path answers, what is cached, that a speed change is a pure rescaling by C1, and that a
bad request is refused with the field and unit named.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell_injection.mechanics.prediction import (
    ALL_ARRAYS, BY_DEFORMATION, BY_PSI_B, PredictionService, StateRequest)
from fake_cell_model import DELTA_MAX, FakeCellModel

R0 = 500e-6


@pytest.fixture
def service():
    return PredictionService(FakeCellModel(), default_samples=64, max_samples=500, cache_size=8)


def shape_request(d=100e-6, v=0.0, a=0.0, **kw):
    return StateRequest(mode=BY_DEFORMATION, deformation_m=d, velocity_m_s=v,
                        acceleration_m_s2=a, want_shape=True, want_stretches=True,
                        want_tensions=True, want_stresses=True, **kw)


def test_force_only_is_answered_from_the_master_curve_without_a_solve(service):
    ans = service.predict(StateRequest(deformation_m=100e-6, velocity_m_s=1e-3))
    assert ans["success"], ans["message"]
    assert ans["from_cache"] is True
    assert ans["error_bound"] == service.model.master_curve.error_bound > 0
    assert service.model.backend.calls == 0 and service.solves == 0
    assert ans["force_n"] > 0 and ans["pressure_pa"] > 0 and ans["max_stress_pa"] > 0
    assert ans["deformation_m"] == pytest.approx(100e-6)
    assert all(len(ans[k]) == 0 for k in ALL_ARRAYS)      # nothing that was not asked for


def test_force_scales_with_c1_of_the_rate_law(service):
    slow = service.predict(StateRequest(deformation_m=100e-6, velocity_m_s=0.2e-3))
    fast = service.predict(StateRequest(deformation_m=100e-6, velocity_m_s=2e-3))
    assert fast["c1_pa"] > slow["c1_pa"]                  # Eq. (27): C1 grows with v
    assert fast["force_n"] / slow["force_n"] == pytest.approx(
        fast["c1_pa"] / slow["c1_pa"], rel=1e-12
    )
    # the rate law itself, Eq. (27), in the paper's units (mm/s, MPa)
    k0, k1, k2, g0, g1 = 0.0624, 0.0359, 0.0917, 0.6068, 2.5358
    assert fast["c1_pa"] == pytest.approx(1e6 * (k2 * 4 + k1 * 2 + k0) * (g0 + 1 / g1), rel=1e-12)


def test_zero_deformation_gives_zero_force(service):
    ans = service.predict(StateRequest(deformation_m=0.0))
    assert ans["success"] and ans["force_n"] == 0.0


def test_shape_request_solves_once_and_another_speed_is_a_rescaling(service):
    first = service.predict(shape_request(v=0.5e-3))
    assert first["success"], first["message"]
    assert first["from_cache"] is False and first["error_bound"] == 0.0
    assert service.solves == 1
    again = service.predict(shape_request(v=3e-3, a=1e-3))
    assert again["success"] and again["from_cache"] is True
    assert service.solves == 1 and service.model.backend.calls == 1   # no new solve
    ratio = again["c1_pa"] / first["c1_pa"]
    assert ratio != pytest.approx(1.0)
    # geometry and stretches do not depend on C1; force, pressure, tensions and stresses scale with
    # it
    for k in ("rho_m", "eta_m", "stretch_m", "stretch_c", "psi_rad"):
        np.testing.assert_array_equal(again[k], first[k])
    assert again["deformation_m"] == first["deformation_m"]
    for k in ("force_n", "pressure_pa", "max_stress_pa"):
        assert again[k] == pytest.approx(ratio * first[k], rel=1e-12)
    for k in ("tension_m_n_per_m", "tension_c_n_per_m", "stress_m_pa", "stress_c_pa"):
        np.testing.assert_allclose(again[k], ratio * np.asarray(first[k]), rtol=1e-12)


def test_shape_is_in_si_units(service):
    ans = service.predict(shape_request())
    # the fake's unit-circle meridian times r0
    assert np.max(ans["rho_m"]) == pytest.approx(R0, rel=1e-3)
    assert max(np.max(ans["stress_m_pa"]), np.max(ans["stress_c_pa"])) == ans["max_stress_pa"]


def test_only_requested_arrays_are_filled_with_the_requested_samples(service):
    ans = service.predict(StateRequest(deformation_m=50e-6, want_tensions=True, samples=33))
    assert ans["success"]
    assert len(ans["tension_m_n_per_m"]) == len(ans["psi_rad"]) == 33
    for k in ("rho_m", "eta_m", "stretch_m", "stretch_c", "stress_m_pa", "stress_c_pa"):
        assert len(ans[k]) == 0
    default = service.predict(StateRequest(deformation_m=50e-6, want_shape=True))
    assert len(default["rho_m"]) == 64 and service.solves == 2      # another sample count: a solve


def test_psi_b_request_is_solved_and_cached(service):
    ans = service.predict(StateRequest(mode=BY_PSI_B, psi_b_rad=0.1))
    assert ans["success"] and ans["from_cache"] is False and ans["psi_b_rad"] == pytest.approx(0.1)
    again = service.predict(StateRequest(mode=BY_PSI_B, psi_b_rad=0.1, velocity_m_s=1e-3))
    assert again["from_cache"] is True and service.solves == 1


def test_lru_evicts_the_least_recently_used_state():
    service = PredictionService(FakeCellModel(), default_samples=32, cache_size=2)
    for d in (10e-6, 20e-6, 30e-6):
        assert service.predict(shape_request(d))["success"]
    assert service.solves == 3
    assert service.predict(shape_request(30e-6))["from_cache"] is True
    assert service.predict(shape_request(10e-6))["from_cache"] is False     # evicted
    assert service.solves == 4


BAD = [
    (dict(deformation_m=math.nan), "deformation_m", "[m]"),
    (dict(deformation_m=-1e-6), "deformation_m", "[m]"),
    (dict(deformation_m=DELTA_MAX * R0 * 1.01), "deformation_m", "reach"),
    (dict(deformation_m=math.inf, want_shape=True), "deformation_m", "[m]"),
    (dict(deformation_m=0.0, want_shape=True), "deformation_m", "[m]"),
    (dict(mode=7, deformation_m=1e-5), "mode", "unknown mode"),
    (dict(deformation_m=1e-5, velocity_m_s=-1e-3), "velocity_m_s", "[m/s]"),
    (dict(deformation_m=1e-5, acceleration_m_s2=math.nan), "acceleration_m_s2", "[m/s^2]"),
    (dict(deformation_m=1e-5, want_shape=True, samples=2), "samples", "[1]"),
    (dict(deformation_m=1e-5, want_shape=True, samples=100000), "samples", "[1]"),
    (dict(mode=BY_PSI_B, psi_b_rad=-0.1), "psi_b_rad", "[rad]"),
    (dict(mode=BY_PSI_B, psi_b_rad=2.0), "psi_b_rad", "[rad]"),
]


@pytest.mark.parametrize("fields,name,detail", BAD)
def test_bad_request_is_refused_naming_the_field_and_the_service_keeps_serving(
    service, fields, name, detail
):
    ans = service.predict(StateRequest(**fields))
    assert ans["success"] is False
    assert name in ans["message"] and detail in ans["message"]
    assert math.isnan(ans["force_n"])                      # no half-filled answer
    good = service.predict(StateRequest(deformation_m=100e-6))
    assert good["success"] and good["force_n"] > 0


def test_a_failed_solve_is_reported_and_not_cached(service):
    req = shape_request(d=0.55 * R0)          # within reach, but the fake solver gives up there
    ans = service.predict(req)
    assert ans["success"] is False and "no_solution" in ans["message"]
    service.predict(req)
    assert service.solves == 2


def test_request_from_a_message_like_object():
    class Msg:  # what rclpy hands over: an object with the .srv fields as attributes
        mode, deformation_m, psi_b_rad, velocity_m_s, acceleration_m_s2 = 0, 1e-5, 0.0, 1e-3, 0.0
        want_shape = want_stretches = want_tensions = want_stresses = False
        samples = 0

    req = StateRequest.from_msg(Msg())
    assert req.deformation_m == 1e-5 and not req.wants_fields
