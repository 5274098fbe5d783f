"""The one parameter-table type (cell_injection.parameter_table), pure: no ROS graph."""

import math

import numpy as np
import pytest
import yaml

from cell_injection.errors import ParameterError
from cell_injection.motion import parameters as stage
from cell_injection.nodes import model_parameters as model
from cell_injection.nodes import sensor_parameters as sensor
from cell_injection.parameter_table import (BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, STRING,
                                            ParameterSpec, ParameterTable)
from cell_injection.supervision import parameters as supervisor

P = ParameterSpec
TABLES = {"model_node": (model.TABLE, model.defaults_yaml),
          "sensor_node": (sensor.TABLE, sensor.defaults_yaml),
          "stage_node": (stage.TABLE, stage.defaults_yaml),
          "supervisor_node": (supervisor.NODE_TABLE, supervisor.defaults_yaml)}


def test_the_type_is_the_defaults_and_a_bool_is_no_integer():
    assert P("a", True, "", "x").type == BOOL
    assert P("b", 3, "1", "x").type == INTEGER
    assert P("c", 3.0, "m", "x").type == DOUBLE
    assert P("d", "s", "", "x").type == STRING
    assert P("e", [0.0, 1.0], "m", "x").type == DOUBLE_ARRAY
    with pytest.raises(TypeError):
        P("f", None, "", "x")


@pytest.mark.parametrize("spec, value, why", [
    (P("r_um", 1.0, "um", "x", 0.0, 10.0, lo_open=True), 0.0, "must lie in (0, 10] um"),
    (P("r_um", 1.0, "um", "x", 0.0, 10.0), 10.5, "must lie in [0, 10] um"),
    (P("r_um", 1.0, "um", "x", 0.0, 10.0), math.inf, "finite"),
    (P("r_um", 1.0, "um", "x", 0.0, 10.0), True, "must be a double"),
    (P("r_um", 1.0, "um", "x", 0.0, 10.0), "1.0", "must be a double"),
    (P("n", 5, "1", "x", 1, 2000000), 2.5, "must be an integer"),
    (P("n", 5, "1", "x", 1, 2000000), 0, "must lie in [1, 2000000]"),
    (P("flag", False, "", "x"), 1, "true or false"),
    (P("mode", "a", "", "x", choices=("a", "b")), "c", "must be one of 'a', 'b'"),
    (P("mode", "a", "", "x", choices=("a", "b")), 1, "must be a string"),
    (P("p_m", [0.0, 0.0, 0.0], "m", "x", -1.0, 1.0), [0.0, 0.0], "must have 3 elements"),
    (P("p_m", [0.0, 0.0, 0.0], "m", "x", -1.0, 1.0), "abc", "must be a list of 3 numbers"),
    (P("p_m", [0.0, 0.0, 0.0], "m", "x", -1.0, 1.0), [0.0, 2.0, 0.0], "each in [-1, 1] m"),
])
def test_a_bad_value_names_the_parameter_its_unit_and_the_rule(spec, value, why):
    with pytest.raises(ParameterError) as exc:
        spec.check(value)
    assert exc.value.name == spec.name and exc.value.unit == spec.unit
    assert why in str(exc.value)
    if spec.unit_text:
        assert f"[{spec.unit}]" in str(exc.value)


def test_accepted_values_come_back_in_the_rows_type():
    assert P("r_um", 1.0, "um", "x", 0.0, 10.0, lo_open=True).check(10) == 10.0
    assert P("r_um", 1.0, "um", "x", 0.0, 10.0).check(0) == 0.0          # closed: the bound is in
    n = P("n", 5, "1", "x", 1, 10).check(np.float64(7.0))
    assert n == 7 and type(n) is int
    assert P("p_m", [0.0, 0.0], "m", "x").check(np.array([1, 2])) == [1.0, 2.0]


def test_a_default_that_breaks_its_own_row_is_refused_where_the_table_is_written():
    with pytest.raises(ParameterError):
        P("n", 0, "1", "x", 1, 10)


def test_table_validates_names_completes_and_copies_its_defaults():
    t = ParameterTable("test node", [P("a_m", 1.0, "m", "x", 0.0, 2.0),
                                     P("p_m", [0.0, 0.0], "m", "x")])
    with pytest.raises(ParameterError, match="not a parameter of the test node"):
        t.validate({"b_m": 1.0})
    assert t.complete({"a_m": 2}) == {"a_m": 2.0, "p_m": [0.0, 0.0]}
    t.defaults()["p_m"].append(5.0)                # a caller's list is its own
    assert t.defaults()["p_m"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="twice"):
        ParameterTable("test node", [P("a", 1.0, "", "x"), P("a", 2.0, "", "y")])


@pytest.mark.parametrize("node", sorted(TABLES))
def test_every_node_yaml_loads_back_to_the_defaults_with_their_types(node):
    table, write = TABLES[node]
    values = yaml.safe_load(write())[f"/**/{node}"]["ros__parameters"]   # YAML 1.1, as ROS
    assert list(values) == [p.name for p in table]
    for p in table:
        assert values[p.name] == p.default and type(values[p.name]) is type(p.default), p.name


def test_yaml_writes_a_small_float_as_a_float_for_yaml_1_1():
    t = ParameterTable("n", [P("tiny_m", 1e-6, "m", "tiny", 0.0, 1.0, read_only=True)])
    text = t.yaml("n", "here")
    assert "tiny_m: 1.0e-06" in text and "[m]; in [0, 1] m; start-up only" in text
    assert yaml.safe_load(text)["/**/n"]["ros__parameters"]["tiny_m"] == 1e-6
