"""A parameter table declared on an rclpy node (cell_injection.nodes.parameters)."""

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from cell_injection.errors import ParameterError  # noqa: E402
from cell_injection.nodes.parameters import declare_table, table_changes  # noqa: E402
from cell_injection.parameter_table import ParameterSpec as P  # noqa: E402
from cell_injection.parameter_table import ParameterTable  # noqa: E402

TABLE = ParameterTable("test node", [
    P("rate_Hz", 100.0, "Hz", "a rate", 1.0, 1000.0),
    P("radius_um", 5.0, "um", "a radius", 0.0, 10.0, lo_open=True),
    P("count", 3, "1", "a count", 1, 9),
    P("mode", "a", "", "a mode", choices=("a", "b"), read_only=True),
    P("on", False, "", "a switch"),
    P("where_m", [0.0, 0.0, 0.0], "m", "a point", -1.0, 1.0),
])


def _node(ctx, *overrides):
    return Node("table_test_node", context=ctx, parameter_overrides=list(overrides))


def test_descriptors_carry_type_unit_range_and_read_only(ros_context):
    node = _node(ros_context, Parameter("count", value=7))
    try:
        values = declare_table(node, TABLE)
        assert values == {**TABLE.defaults(), "count": 7}
        d = {p.name: node.describe_parameter(p.name) for p in TABLE}
        assert d["rate_Hz"].type == ParameterType.PARAMETER_DOUBLE
        assert d["rate_Hz"].description == "a rate [Hz]"
        r = d["rate_Hz"].floating_point_range[0]
        assert (r.from_value, r.to_value) == (1.0, 1000.0)
        assert not d["radius_um"].floating_point_range      # open bound: the table checks it
        assert d["radius_um"].additional_constraints == "in (0, 10] um"
        assert (d["count"].integer_range[0].from_value, d["count"].integer_range[0].to_value) \
            == (1, 9)
        assert d["mode"].read_only and d["mode"].additional_constraints == "one of: a, b"
        assert d["on"].type == ParameterType.PARAMETER_BOOL
        assert d["where_m"].type == ParameterType.PARAMETER_DOUBLE_ARRAY
        # rclpy enforces the declared range and read_only on a change
        assert not node.set_parameters([Parameter("rate_Hz", value=5000.0)])[0].successful
        assert not node.set_parameters([Parameter("mode", value="b")])[0].successful
        assert node.set_parameters([Parameter("rate_Hz", value=500.0)])[0].successful
        changes = table_changes(TABLE, [Parameter("rate_Hz", value=2.0),
                                        Parameter("use_sim_time", value=True)])
        assert changes == {"rate_Hz": 2.0}
    finally:
        node.destroy_node()


@pytest.mark.parametrize("override", [Parameter("rate_Hz", value=0.5),
                                      Parameter("count", value="many")])
def test_a_refused_start_up_value_is_a_parameter_error_naming_it(ros_context, override):
    node = _node(ros_context, override)
    try:
        with pytest.raises(ParameterError) as exc:
            declare_table(node, TABLE)
        assert exc.value.name == override.name and exc.value.value == override.value
        assert exc.value.unit == TABLE.specs[override.name].unit
    finally:
        node.destroy_node()
