"""The log's metadata records: one cell per graph (the simulated sensor and the model agree)."""

from cell_injection.mechanics import CellModel
from cell_injection.nodes import model_parameters as mp
from cell_injection.nodes import sensor_parameters as sp
from cell_injection.supervision.log_records import CELL_GEOMETRY_KEYS, cell_disagreement


def test_the_geometry_keys_are_rows_of_both_node_tables():
    for k in CELL_GEOMETRY_KEYS:
        assert k in mp.SPECS and k in sp.SPECS, k


def test_the_default_nodes_describe_one_cell():
    assert cell_disagreement(mp.defaults(), sp.defaults()) is None


def test_a_different_cell_is_named_with_both_values():
    model, sensor = mp.defaults(), sp.defaults()
    sensor["tip_radius_um"] = model["tip_radius_um"] * 1.1
    why = cell_disagreement(model, sensor)
    assert why is not None and "tip_radius_um" in why
    assert repr(sensor["tip_radius_um"]) in why and repr(model["tip_radius_um"]) in why


def test_the_rate_law_may_differ_and_alpha_counts_only_for_mooney_rivlin():
    model, sensor = mp.defaults(), sp.defaults()
    sensor["k0"], sensor["rate_law"] = 2 * model["k0"], "custom"   # the embryo is not the prior
    assert cell_disagreement(model, sensor) is None
    sensor["alpha"] = model["alpha"] + 0.1
    assert "alpha" in cell_disagreement(model, sensor)
    model["law"] = sensor["law"] = "neo-hookean"
    assert cell_disagreement(model, sensor) is None


def test_a_real_sensor_without_cell_rows_is_not_checked():
    assert cell_disagreement(mp.defaults(), {"lowpass_cutoff_Hz": 20.0}) is None


def test_a_models_records_round_trip_to_agreement():
    from cell_injection.supervision.log_records import model_values
    values = model_values(CellModel.preset("zebrafish"))
    assert cell_disagreement(values, dict(values)) is None
