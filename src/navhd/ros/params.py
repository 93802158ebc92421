"""Node parameters declared in one place, with their types, defaults, bounds and meaning.

Every NavHD node lists its parameters as `Param`s and calls `declare(node, PARAMS)`, which
returns a plain dict of checked values. Why not `declare_parameter(name, default)` alone:

- ROS infers a parameter's type from its value, and a YAML `bags: []` has none, so the node dies
  with ParameterUninitializedException (the shipped learner scenario did). Here a YAML `[]` is
  an empty list of the declared element type, and an unset list parameter is its default.
- YAML writes `rate: 2` for a float; ROS then refuses it as an integer. Here an integer is
  accepted where a float is declared.
- A wrong value (a string for a number, a mode that does not exist, a negative timeout, a
  required path left empty) is a `ParameterError` naming the node, the parameter, what was given
  and what is expected, raised before the node builds anything.

Parameters are declared with dynamic typing so that those checks, not rclpy's, decide; the
descriptor still says the type (`additional_constraints`) for `ros2 param describe`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor

Scalar = bool | int | float | str


class ParameterError(ValueError):
    """A parameter's value is missing, of the wrong type or out of range."""


@dataclass(frozen=True)
class Param:
    """One node parameter.

    Attributes:
        name: the ROS parameter name.
        default: its value when the YAML and the command line leave it out; its type is the
            parameter's type (a tuple is a list of the element type of `item`).
        doc: what it means, with units.
        choices: the only values allowed, if any.
        low, high: bounds of a number, inclusive (but see `low_exclusive`).
        required: an empty string (or list) is an error, not "none".
        item: element type of a list parameter (str, float, int); only used with a tuple default.
        low_exclusive: the value must be strictly above `low` (a period, a rate: `> 0`).

    Choices and bounds apply to each element of a list parameter.
    """

    name: str
    default: Scalar | tuple
    doc: str
    choices: tuple | None = None
    low: float | None = None
    high: float | None = None
    required: bool = False
    item: type = str
    low_exclusive: bool = False

    @property
    def kind(self) -> type:
        return tuple if isinstance(self.default, tuple) else type(self.default)

    def describe(self) -> str:
        kind = f"list of {self.item.__name__}" if self.kind is tuple else self.kind.__name__
        parts = [kind]
        if self.choices:
            parts.append("one of " + ", ".join(map(str, self.choices)))
        if self.low is not None or self.high is not None:
            parts.append(self._range())
        if self.required:
            parts.append("required")
        return "; ".join(parts)

    def _range(self) -> str:
        low = ("> " if self.low_exclusive else ">= ") + str(self.low)
        high = f"<= {self.high}"
        if self.low is None:
            return high
        return low if self.high is None else f"{low} and {high}"

    def check(self, value: Any, node_name: str = "node") -> Any:
        """`value` as this parameter's type, or ParameterError."""
        where = f"{node_name}: parameter '{self.name}'"
        if value is None:  # unset, or a YAML empty list (no type)
            value = self.default
        if self.kind is tuple:
            kind = f"a list of {self.item.__name__}"
            if not isinstance(value, list | tuple):
                raise ParameterError(f"{where} must be {kind}, got {value!r}")
            try:
                out: Any = [self._scalar(self.item, v, where) for v in value]
            except ParameterError:
                raise ParameterError(f"{where} must be {kind}, got {value!r}") from None
            if self.required and not out:
                raise ParameterError(f"{where} is required: {self.doc}")
            for v in out:
                self._in_range(v, f"{where} (element {v!r})")
        else:
            out = self._scalar(self.kind, value, where)
            if self.required and out == "":
                raise ParameterError(f"{where} is required: {self.doc}")
            self._in_range(out, where)
        return out

    def _in_range(self, value: Any, where: str) -> None:
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f"{where} must be one of {list(self.choices)}, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            return
        too_low = self.low is not None and (
            value <= self.low if self.low_exclusive else value < self.low
        )
        too_high = self.high is not None and value > self.high
        if too_low or too_high:
            raise ParameterError(f"{where} must be {self._range()}, got {value!r}")

    @staticmethod
    def _scalar(kind: type, value: Any, where: str) -> Any:
        if kind is bool:
            if isinstance(value, bool):
                return value
        elif kind is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
        elif kind is float:
            if isinstance(value, int | float) and not isinstance(value, bool):
                if not math.isfinite(value):
                    raise ParameterError(f"{where} must be finite, got {value!r}")
                return float(value)
        elif kind is str:
            if isinstance(value, str):
                return value
        article = "an" if kind is int else "a"
        raise ParameterError(f"{where} must be {article} {kind.__name__}, got {value!r}")


def declare(node: Any, params: Sequence[Param]) -> dict[str, Any]:
    """Declare `params` on an rclpy node and return {name: checked value}.

    Raises:
        ParameterError: a value of the wrong type, out of bounds, or a required one missing.
    """
    values: dict[str, Any] = {}
    for p in params:
        descriptor = ParameterDescriptor(
            description=p.doc, additional_constraints=p.describe(), dynamic_typing=True
        )
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        node.declare_parameter(p.name, default, descriptor)
        value = node.get_parameter(p.name).value
        # A YAML `[]` reaches rclpy untyped (NOT_SET, value None), as if it were not given; it
        # was given, as an empty list (rclpy keeps the file's values in _parameter_overrides).
        if value is None and p.name in getattr(node, "_parameter_overrides", {}):
            value = []
        values[p.name] = p.check(value, node.get_name())
    return values
