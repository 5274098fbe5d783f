"""
Parameter tables: one row type and one table type for every node of the package.

A row (:class:`ParameterSpec`) names one parameter with its SI unit (in the name at the edge,
``tip_radius_um``, and in ``unit``), its default (whose Python type is the parameter's type: bool,
int, float, str or a list of floats), its bounds or allowed values, whether it is settable at
start-up only, and a description.  A :class:`ParameterTable` checks one value or a whole dict
(:class:`~cell_injection.errors.ParameterError` naming the parameter and its unit), gives the
defaults and writes the documented ROS parameter file (``config/*.yaml``).

Pure Python (no ROS import): :mod:`cell_injection.nodes.parameters` builds the ROS descriptors
from the same rows and declares a table on a node.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from typing import Iterable, Mapping

from .errors import ParameterError

BOOL, INTEGER, DOUBLE, STRING, DOUBLE_ARRAY = "bool", "integer", "double", "string", "double_array"


def type_of(default) -> str:
    """The parameter type a default stands for (bool before int: a bool is an int in Python)."""
    if isinstance(default, bool):
        return BOOL
    if isinstance(default, int):
        return INTEGER
    if isinstance(default, float):
        return DOUBLE
    if isinstance(default, str):
        return STRING
    if isinstance(default, (list, tuple)) and default and all(
            isinstance(x, float) for x in default):
        return DOUBLE_ARRAY
    raise TypeError(f"no parameter type for the default {default!r}")


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _yaml_float(x: float) -> str:
    text = repr(float(x))
    # 1e-06 -> 1.0e-06: a float for every YAML 1.1 parser
    return text.replace("e", ".0e") if "e" in text and "." not in text else text


@dataclass(frozen=True)
class ParameterSpec:
    """One row of a parameter table; bounds are inclusive unless ``lo_open``."""

    name: str
    default: object
    unit: str
    description: str
    lo: float = -math.inf              # bounds of a number (of every element, for a list)
    hi: float = math.inf
    lo_open: bool = False
    choices: tuple = ()                # the allowed values of a string (empty: any string)
    read_only: bool = False            # only settable at start-up (overrides / YAML)

    def __post_init__(self):
        self.check(self.default)       # a table whose default breaks its own row is a bug

    @property
    def type(self) -> str:
        return type_of(self.default)

    @property
    def unit_text(self) -> str:
        """`` [unit]`` after a description; empty for a string or a pure number (unit 1)."""
        return f" [{self.unit}]" if self.unit and self.unit != "1" else ""

    @property
    def constraints(self) -> str:
        """What the row accepts, in words (ROS ParameterDescriptor.additional_constraints)."""
        if self.choices:
            return "one of: " + ", ".join(self.choices)
        if self.type in (BOOL, STRING) or (math.isinf(self.lo) and math.isinf(self.hi)):
            return ""

        def fmt(x):
            return str(int(x)) if self.type == INTEGER and math.isfinite(x) else f"{x:g}"

        each = "each in" if self.type == DOUBLE_ARRAY else "in"
        lb = "(" if self.lo_open else "["
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        return f"{each} {lb}{fmt(self.lo)}, {fmt(self.hi)}]{unit}"

    def check(self, value):
        """The value converted to the row's type, or ParameterError naming it and its unit."""
        kind = self.type
        if kind == STRING:
            if not isinstance(value, str):
                raise ParameterError(self.name, value, self.unit, "must be a string")
            if self.choices and value not in self.choices:
                raise ParameterError(self.name, value, self.unit,
                                     "must be one of " + ", ".join(map(repr, self.choices)))
            return value
        if kind == BOOL:
            if not isinstance(value, bool):
                raise ParameterError(self.name, value, self.unit, "must be true or false")
            return value
        if kind == DOUBLE_ARRAY:
            return self._array(value)
        if not _real(value):
            raise ParameterError(self.name, value, self.unit, f"must be a {kind}")
        if kind == INTEGER:
            if not float(value).is_integer():
                raise ParameterError(self.name, value, self.unit, "must be an integer")
            x = int(value)
        else:
            x = float(value)
        self._bounds(x, value)
        return x

    def _array(self, value) -> list:
        n = len(self.default)
        try:
            items = None if isinstance(value, (str, bytes)) else list(value)
        except TypeError:
            items = None
        if items is None or not all(_real(x) for x in items):
            raise ParameterError(self.name, value, self.unit, f"must be a list of {n} numbers")
        if len(items) != n:
            raise ParameterError(self.name, items, self.unit, f"must have {n} elements")
        items = [float(x) for x in items]
        for x in items:
            self._bounds(x, items)
        return items

    def _bounds(self, x, shown):
        if not math.isfinite(x):
            raise ParameterError(self.name, shown, self.unit, "must be finite (not NaN or inf)")
        if (x <= self.lo if self.lo_open else x < self.lo) or x > self.hi:
            raise ParameterError(self.name, shown, self.unit, "must lie " + self.constraints)

    def yaml_value(self) -> str:
        """The default as a ROS parameter file writes it."""
        kind = self.type
        if kind == BOOL:
            return "true" if self.default else "false"
        if kind == STRING:
            return json.dumps(self.default)
        if kind == INTEGER:
            return str(self.default)
        if kind == DOUBLE_ARRAY:
            return "[" + ", ".join(_yaml_float(x) for x in self.default) + "]"
        return _yaml_float(self.default)


class ParameterTable:
    """The rows of one node (``owner`` names it in errors), unique by name, in order."""

    def __init__(self, owner: str, rows: Iterable[ParameterSpec]):
        self.owner = owner
        self.rows = tuple(rows)
        self.specs = {p.name: p for p in self.rows}
        if len(self.specs) != len(self.rows):
            raise ValueError(f"the {owner}'s table names a parameter twice")

    def __iter__(self):
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def __contains__(self, name) -> bool:
        return name in self.specs

    def defaults(self) -> dict:
        """Every default (a fresh copy of each list)."""
        return {p.name: list(p.default) if isinstance(p.default, (list, tuple)) else p.default
                for p in self.rows}

    def validate(self, values: Mapping) -> dict:
        """Check each value against its row (an unknown name is refused); a typed copy."""
        out = {}
        for name, value in values.items():
            spec = self.specs.get(name)
            if spec is None:
                raise ParameterError(name, value, "",
                                     f"is not a parameter of the {self.owner} (unknown name)")
            out[name] = spec.check(value)
        return out

    def complete(self, values: Mapping) -> dict:
        """The defaults with the (partial) ``values`` checked and put over them."""
        return {**self.defaults(), **self.validate(values)}

    def yaml(self, node_name: str, source: str) -> str:
        """A ROS parameter file with every default, each documented (``config/*.yaml``)."""
        lines = [f"# Parameters of the {node_name} (generated from {source}",
                 "# by defaults_yaml(); a test checks that this file matches the tables).",
                 "# keyed /**/<node>: applies under any namespace (-r __ns:=/rig1, the launch "
                 "file)", f"/**/{node_name}:", "  ros__parameters:"]
        for p in self.rows:
            extra = f"; {p.constraints}" if p.constraints else ""
            ro = "; start-up only" if p.read_only else ""
            lines.append(f"    # {p.description}{p.unit_text}{extra}{ro}")
            lines.append(f"    {p.name}: {p.yaml_value()}")
        return "\n".join(lines) + "\n"
