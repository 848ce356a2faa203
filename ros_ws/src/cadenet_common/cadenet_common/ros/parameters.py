"""
Declaring a node's ParameterSpecs and honouring ``ros2 param set``.

Every spec is declared with a descriptor (description, range, choices, read-only). Read-only
parameters (everything not ``dynamic``) can be set at start (``--params-file``, ``-p``) and a set on
the running node is refused by rclpy with the reason. Dynamic parameters go through a
set-parameters callback that checks ranges and choices, then the node's own ``validate`` (which
may reject a combination, e.g. Canny low above high), and once accepted the node's ``apply``.
"""
from __future__ import annotations

import threading
from typing import Callable, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from cadenet_common.parameters import ParameterSpec


class NodeParameters:
    """The current values of a node's parameters, as attributes; updated when a set is accepted."""

    def __init__(self, specs: Sequence[ParameterSpec], values: dict):
        object.__setattr__(self, "_specs", {s.name: s for s in specs})
        object.__setattr__(self, "_values", dict(values))
        object.__setattr__(self, "_lock", threading.Lock())

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError("node parameters change through ros2 param set (set_parameters), not assignment")

    def as_dict(self) -> dict:
        with self._lock:
            return dict(self._values)

    def with_changes(self, changes: dict) -> dict:
        """All values with ``changes`` applied (a candidate, not stored)."""
        with self._lock:
            return {**self._values, **changes}

    def _store(self, changes: dict) -> None:
        with self._lock:
            self._values.update(changes)


def _descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.range is not None and not isinstance(spec.default, bool):
        low, high = spec.range
        if isinstance(spec.default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        elif isinstance(spec.default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                                  step=0.0)]
    if spec.choices:
        descriptor.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.dynamic:
        descriptor.additional_constraints = (descriptor.additional_constraints + "; " if spec.choices else "") + \
            "may be set at run time"
    return descriptor


def declare_parameters(node, specs: Sequence[ParameterSpec], validate: Callable[[dict], None] | None = None,
                       apply: Callable[[dict], None] | None = None) -> NodeParameters:
    """
    Declare every spec; return the validated values.

    A bad start value (out of range, not a choice, rejected by ``validate``) raises ValueError
    naming the parameter, so the node fails at start with a clear message. ``validate(values)``
    gets every value (a candidate dict) and raises ValueError to reject; ``apply(changes)`` gets
    the accepted changes of a run-time set.
    """
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            raise ValueError(f"parameter {spec.name} rejected: {error}") from None
        if isinstance(spec.default, list) and isinstance(value, tuple):
            value = list(value)
        spec.check(value)
        values[spec.name] = value
    if validate is not None:
        validate(dict(values))
    parameters = NodeParameters(specs, values)
    by_name = {s.name: s for s in specs}

    def on_set(params) -> SetParametersResult:
        changes = {}
        for param in params:
            spec = by_name.get(param.name)
            if spec is None:  # use_sim_time and other parameters rclpy declares itself
                continue
            value = list(param.value) if isinstance(param.value, tuple) else param.value
            try:
                spec.check(value)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
            changes[param.name] = value
        if changes and validate is not None:
            try:
                validate(parameters.with_changes(changes))
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def after_set(params) -> None:
        changes = {p.name: (list(p.value) if isinstance(p.value, tuple) else p.value)
                   for p in params if p.name in by_name}
        if not changes:
            return
        parameters._store(changes)
        node.get_logger().info("parameters set: " + ", ".join(f"{k}={v!r}" for k, v in changes.items()))
        if apply is not None:
            apply(changes)

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)
    return parameters
