"""The model node's parameter table (cell_injection.nodes.model_parameters), without ROS."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cell_injection.errors import ParameterError
from cell_injection.mechanics import CellModel, ConstantRateLaw, NeoHookean
from cell_injection.nodes import model_parameters as mp
from cell_injection.parameter_table import DOUBLE, INTEGER, STRING

ROOT = Path(__file__).resolve().parents[1]


def test_every_default_passes_its_own_row_and_has_a_description():
    for spec in mp.PARAMETERS:
        assert spec.check(spec.default) == spec.default
        assert spec.description
        assert spec.type in (DOUBLE, INTEGER, STRING)


def test_config_yaml_holds_the_table_defaults():
    assert (ROOT / "config" / "model.yaml").read_text() == mp.defaults_yaml()


def test_yaml_parses_to_the_defaults():
    yaml = pytest.importorskip("yaml")
    data = yaml.safe_load((ROOT / "config" / "model.yaml").read_text())
    assert data["/**/model_node"]["ros__parameters"] == mp.defaults()


@pytest.mark.parametrize("name,value,why", [
    ("cell_radius_um", -1.0, "must lie"),
    ("cell_radius_um", 0.0, "must lie"),
    ("membrane_thickness_um", math.nan, "finite"),
    ("alpha", -0.1, "must lie"),
    ("rate_law", "quick", "must be one of"),
    ("formulation", "magic", "must be one of"),
    ("default_samples", 2, "must lie"),
    ("default_samples", 20.5, "integer"),
    ("c1_Pa", "1e5", "must be a double"),
    ("law", 3.0, "string"),
])
def test_bad_values_are_rejected_naming_parameter_and_unit(name, value, why):
    with pytest.raises(ParameterError) as exc:
        mp.validate({name: value})
    assert exc.value.name == name and why in str(exc.value)
    unit = mp.SPECS[name].unit
    if unit:
        assert f"[{unit}]" in str(exc.value)


def test_unknown_parameter_is_refused():
    with pytest.raises(ParameterError, match="not a parameter"):
        mp.validate({"radius": 1.0})


def test_build_model_defaults_are_the_zebrafish_cell():
    model = mp.build_model({})
    assert isinstance(model, CellModel)
    assert model.geometry.cell_radius_m == pytest.approx(500e-6)
    assert model.geometry.tip_radius_m == pytest.approx(50e-6)
    assert model.geometry.membrane_thickness_m == pytest.approx(3e-6)
    assert model.rate_law.name == "zebrafish" and model.law.alpha == 0.2


def test_build_model_from_values():
    model = mp.build_model({"law": "neo-hookean", "rate_law": "constant", "c1_Pa": 2e4,
                            "formulation": "paper", "tip_radius_um": 40.0})
    assert isinstance(model.law, NeoHookean) and isinstance(model.rate_law, ConstantRateLaw)
    assert model.c1_Pa(5e-3, 1e-3) == 2e4          # constant C1 ignores the speed
    assert model.formulation == "paper" and model.geometry.tip_ratio == pytest.approx(0.08)


@pytest.mark.parametrize("values,name", [
    ({"tip_radius_um": 500.0}, "tip_radius_m"),
    ({"membrane_thickness_um": 600.0}, "membrane_thickness_m"),
])
def test_inconsistent_values_are_refused_by_the_geometry(values, name):
    with pytest.raises(ParameterError) as exc:
        mp.build_model(values)
    assert exc.value.name == name
