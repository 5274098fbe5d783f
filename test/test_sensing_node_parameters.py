"""The sensor node's parameter table (pure: no ROS graph)."""

import sys
from pathlib import Path

import pytest

from cell_injection.errors import ParameterError
from cell_injection.nodes import sensor_parameters as sp

sys.path.insert(0, str(Path(__file__).parent))
from sensing_fakes import FakeCellModel  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def fake_factory(values):
    return FakeCellModel()


def test_config_file_holds_the_table_defaults():
    assert (REPO / "config" / "sensor.yaml").read_text() == sp.defaults_yaml()


def test_table_covers_every_constant_of_the_chain_and_the_cell():
    from dataclasses import fields

    from cell_injection.sensing.pvdf import SensorParameters

    names = set(sp.SPECS)
    assert {f.name for f in fields(SensorParameters)} <= names
    assert set(sp.CELL_KEYS) | set(sp.MODEL_KEYS) <= names
    # defaults are the paper's rig
    d = sp.defaults()
    assert d["sensitivity_N_per_V"] == 0.0102 and d["lowpass_cutoff_Hz"] == 20.0


def test_build_makes_the_chain_and_cell_the_values_describe():
    setup = sp.build({"cell_top_z_m": 1e-3, "critical_stress_Pa": 4e5, "noise_std_V": 0.0,
                      "seed": 5, "lowpass_order": 3}, fake_factory)
    assert setup.cell.cell_top_z_m == 1e-3 and setup.cell.critical_stress_Pa == 4e5
    assert setup.chain.params.lowpass_order == 3 and setup.chain.seed == 5
    assert setup.cell.step(2e-3, 1e-3, 0.0).true_force_N == 0.0
    info = sp.describe(setup)
    assert info["seed_used"] == 5 and info["lowpass_delay_s"] > 0


def test_unseeded_chain_reports_the_seed_it_drew():
    setup = sp.build({"critical_stress_Pa": 4e5}, fake_factory)
    assert setup.chain.params.seed is None and isinstance(sp.describe(setup)["seed_used"], int)


@pytest.mark.parametrize("change, name", [
    ({"noise_std_V": -1.0}, "noise_std_V"),
    ({"lowpass_cutoff_Hz": 600.0}, "lowpass_cutoff_Hz"),        # above Nyquist at 1 kHz
    ({"lowpass_order": 9}, "lowpass_order"),
    ({"post_puncture_force_fraction": 2.0}, "post_puncture_force_fraction"),
    ({"sensitivity_N_per_V": 0.0}, "sensitivity_N_per_V"),
    ({"frame_id": 3}, "frame_id"),
    ({"no_such_parameter": 1.0}, "no_such_parameter"),
])
def test_bad_values_are_refused_by_name(change, name):
    with pytest.raises(ParameterError) as e:
        sp.build({"critical_stress_Pa": 4e5, **change}, fake_factory)
    assert e.value.name == name
