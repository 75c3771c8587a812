"""A configuration key's type, unit, default and range, and its validation.

Pure Python (setup.py reads the node list, whose parameters are Params).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError

INF = math.inf
REQUIRED = object()  # marker: the key has no default


@dataclass(frozen=True)
class Param:
    """One configuration key: its type, unit, default and allowed range."""

    name: str
    unit: str
    description: str
    default: Any = REQUIRED
    kind: type = float  # float, int (a whole number) or str
    low: float = -INF  # bounds of the allowed range
    high: float = INF
    low_open: bool = True  # True: the bound itself is excluded
    high_open: bool = False
    choices: tuple = ()
    nullable: bool = False  # None means "derived from the other keys"
    runtime: bool = False  # may be set while its node runs (ros2 param set, sling param)

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(map(str, self.choices))
        if self.kind is str:
            return "any text"
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        text = f"{lo}{fmt(self.low)}, {fmt(self.high)}{hi}"
        return text + (" or null (derived)" if self.nullable else "")

    def check(self, value: Any) -> Any:
        """Return the value coerced to the key's type, or raise ConfigError."""
        if value is None and self.nullable:
            return None
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ConfigError(f"{self.name} = {value!r}: must be {self.range_text()}")
            return value
        # YAML gives ints for whole numbers; bools are ints in Python and are refused.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(
                f"{self.name} = {value!r}: must be a number in {self.range_text()} {self.unit}, "
                f"not {type(value).__name__}")
        if self.kind is int and not (isinstance(value, int) or float(value).is_integer()):
            raise ConfigError(f"{self.name} = {value!r}: must be a whole number in "
                              f"{self.range_text()} {self.unit}".rstrip())
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f"{self.name} = nan: must be a number in {self.range_text()} {self.unit}")
        below = value <= self.low if self.low_open else value < self.low
        above = value >= self.high if self.high_open else value > self.high
        if below or above:
            raise ConfigError(f"{self.name} = {fmt(value)}: outside the allowed range "
                              f"{self.range_text()} {self.unit}".rstrip())
        return int(value) if self.kind is int else value


def fmt(x: float) -> str:
    if x == INF:
        return ".inf"
    if x == -INF:
        return "-.inf"
    return f"{x:g}"
