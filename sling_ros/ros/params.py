"""ROS parameters generated from the core's schemas: typed, with descriptors and
ranges; read back and validated by the core, so a bad value stops the node at
start-up with the key, the value and the allowed range."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.config import SCHEMA, Mission, mission_from_dict
from ..core.errors import ConfigError
from ..core.schema import REQUIRED, Param


def descriptor(p: Param) -> ParameterDescriptor:
    d = ParameterDescriptor(description=f"{p.description} [{p.unit or '-'}; {p.range_text()}]",
                            read_only=not p.runtime)
    if p.kind is float and not p.nullable:
        d.floating_point_range = [FloatingPointRange(from_value=p.low, to_value=p.high, step=0.0)]
    return d


def declare(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare each parameter; return {name: value or None (not set)}."""
    values = {}
    for p in params:
        ptype = Parameter.Type.STRING if p.kind is str else Parameter.Type.DOUBLE
        default = None if p.default is REQUIRED or p.default is None else p.default
        try:
            if default is None:
                node.declare_parameter(p.name, ptype, descriptor(p))
            else:  # numbers as doubles, whole ones too (a params file may write 50 or 50.0)
                node.declare_parameter(p.name, default if p.kind is str else float(default),
                                       descriptor(p))
            values[p.name] = node.get_parameter(p.name).value
        except ParameterUninitializedException:
            values[p.name] = None
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ConfigError(f"parameter {p.name}: {exc}; must be {p.range_text()} {p.unit} "
                              f"({'text' if p.kind is str else 'a double, e.g. 1000.0'})") from None
    return values


def declare_mission(node: Node) -> Mission:
    """The mission, from parameters named as in the mission schema."""
    values = {k: v for k, v in declare(node, SCHEMA).items() if v is not None}
    return mission_from_dict(values)


def declare_checked(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Node-specific parameters, range-checked by their Param."""
    params = tuple(params)
    values = declare(node, params)
    return {p.name: p.check(values[p.name]) for p in params}


def mission_parameters(ms: Mission) -> dict[str, Any]:
    """A resolved mission as ROS parameter values (every key set, floats as floats)."""
    return {k: (float(v) if isinstance(v, (int, float)) else v) for k, v in ms.to_dict().items()}


@dataclass
class GraphParams:
    """The parameters of a graph: the mission, shared by every node (one `/**` block),
    and each node's own (a block under its name)."""

    mission: dict[str, Any]
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)

    def text(self) -> str:
        """A ROS 2 params file, as `--params-file` and launch files read it."""
        return params_file({"/**": self.mission, **self.nodes})


def params_file(blocks: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 params file ({node or /**: {ros__parameters: {...}}}) as YAML text."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            if math.isinf(v):
                return ".inf" if v > 0 else "-.inf"
            return repr(v)
        if isinstance(v, str):
            return f'"{v}"'
        return str(v)
    lines = []
    for node, params in blocks.items():
        if not params:
            continue
        lines += [f"{node}:", "  ros__parameters:"]
        lines += [f"    {k}: {value(v)}" for k, v in params.items()]
    return "\n".join(lines) + "\n"
