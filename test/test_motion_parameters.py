"""
The stage node's parameter table: validation, limits built from it, config/stage.yaml in sync.
"""

from pathlib import Path

import pytest

from cell_injection.errors import ParameterError
from cell_injection.motion import StageSimulator
from cell_injection.motion import parameters as params

ROOT = Path(__file__).resolve().parents[1]


def test_config_file_holds_the_table_defaults():
    assert (ROOT / "config" / "stage.yaml").read_text() == params.defaults_yaml()


def test_defaults_build_a_stage_holding_its_initial_position():
    d = params.defaults()
    limits = params.build_limits(d)
    assert limits.upper_m[2] - limits.lower_m[2] == pytest.approx(0.03)      # 30 mm travel
    stage = StageSimulator(limits, position_m=d["initial_position_m"])
    assert stage.sample().position_m == pytest.approx(tuple(d["initial_position_m"]))


@pytest.mark.parametrize("name, value, unit", [
    ("publish_rate_Hz", 0.0, "Hz"),
    ("max_velocity_m_s", float("nan"), "m/s"),
    ("max_acceleration_m_s2", -1.0, "m/s^2"),
    ("travel_lower_m", [0.0, 0.0], "m"),
    ("travel_upper_m", [0.0, 0.0, 2.0], "m"),
    ("encoder_resolution_m", "fine", "m"),
    ("no_such_parameter", 1.0, ""),
])
def test_bad_values_are_refused_naming_parameter_and_unit(name, value, unit):
    with pytest.raises(ParameterError) as err:
        params.validate({name: value})
    assert err.value.name == name and err.value.unit == unit


def test_inconsistent_travel_limits_are_refused():
    with pytest.raises(ParameterError, match=r"upper_m\[x\]"):
        params.build_limits(
            {"travel_lower_m": [0.01, 0.0, 0.0], "travel_upper_m": [0.005, 0.01, 0.01]}
        )


def test_default_dish_is_the_plane_under_the_default_cell():
    from cell_injection.nodes import model_parameters as mp
    from cell_injection.nodes import sensor_parameters as sp
    from cell_injection.supervision.parameters import SUPERVISOR_PARAMETER_SPECS

    cell = {p.name: p.default for p in mp.PARAMETERS}
    top = {p.name: p.default for p in sp.PARAMETERS}["cell_top_z_m"]
    dish = top - 2 * cell["cell_radius_um"] * 1e-6
    assert params.STAGE_PARAMETER_SPECS["dish_z_m"].default == pytest.approx(dish, abs=1e-15)
    assert SUPERVISOR_PARAMETER_SPECS["dish_z_m"].default == pytest.approx(dish, abs=1e-15)
