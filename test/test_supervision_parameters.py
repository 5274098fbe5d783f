"""config/supervisor.yaml is the parameter tables' own output, and loads back to their defaults."""

from pathlib import Path

import pytest

from cell_injection.supervision.parameters import (NODE_PARAMETERS, SUPERVISOR_PARAMETERS,
                                                   SupervisorParameters, defaults_yaml)

CONFIG = Path(__file__).resolve().parents[1] / "config" / "supervisor.yaml"


def test_config_file_is_generated_from_the_tables():
    assert CONFIG.read_text() == defaults_yaml(), \
        "config/supervisor.yaml is stale: regenerate it with parameters.defaults_yaml()"


def test_config_values_are_the_defaults_with_their_types():
    yaml = pytest.importorskip("yaml")
    values = yaml.safe_load(CONFIG.read_text())["/**/supervisor_node"]["ros__parameters"]
    specs = SUPERVISOR_PARAMETERS + NODE_PARAMETERS
    assert set(values) == {p.name for p in specs}
    for p in specs:
        assert values[p.name] == p.default and type(values[p.name]) is type(p.default), p.name
    SupervisorParameters(**{p.name: values[p.name] for p in SUPERVISOR_PARAMETERS})


def test_node_parameter_defaults_validate():
    for p in NODE_PARAMETERS:
        assert p.check(p.default) == p.default
