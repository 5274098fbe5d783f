"""
A parameter table (:mod:`cell_injection.parameter_table`) on an rclpy node.

:func:`descriptor` is the ROS ParameterDescriptor of a row: its type, the description with the
unit, the constraints in words, ``read_only`` where the table says so, and the range of a number
with closed bounds (rclpy enforces it; an open bound is left to the table's own check, which the
node runs on every change); :func:`declare_table` declares every row of a table on a node.
"""

from __future__ import annotations

import math
from typing import Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from ..errors import ParameterError
from ..parameter_table import (BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, STRING, ParameterSpec,
                               ParameterTable)

_ROS_TYPES = {BOOL: ParameterType.PARAMETER_BOOL, INTEGER: ParameterType.PARAMETER_INTEGER,
              DOUBLE: ParameterType.PARAMETER_DOUBLE, STRING: ParameterType.PARAMETER_STRING,
              DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS descriptor of one row."""
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[spec.type],
                            description=spec.description + spec.unit_text,
                            additional_constraints=spec.constraints, read_only=spec.read_only)
    closed = math.isfinite(spec.lo) and math.isfinite(spec.hi) and not spec.lo_open
    if closed and spec.type == INTEGER:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    elif closed and spec.type == DOUBLE:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo),
                                                     to_value=float(spec.hi), step=0.0)]
    return d


def declare_table(node, table: ParameterTable) -> dict:
    """
    Declare every row on ``node``; the values it starts with (overrides and YAML applied).

    A start-up value that rclpy refuses (out of a row's range, of another type) raises
    ParameterError naming the row and its unit (``run_node`` reports it and exits with 2).
    """
    for spec in table:
        try:
            node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            given = getattr(node, "_parameter_overrides", {}).get(spec.name)
            raise ParameterError(spec.name, getattr(given, "value", None), spec.unit,
                                 f"refused at start-up ({exc.args[0]})") from None
    return table_values(node, table)


def table_values(node, table: ParameterTable) -> dict:
    """The node's current value of every row."""
    return {spec.name: node.get_parameter(spec.name).value for spec in table}


def table_changes(table: ParameterTable, parameters: Iterable) -> dict:
    """The new values of the table's rows among ``parameters`` (use_sim_time is rclpy's own)."""
    return {p.name: p.value for p in parameters if p.name in table}
