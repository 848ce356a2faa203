"""
Parameters defined once.

Specs from configuration dataclasses, values back into them, and the declaration on a real rclpy node (start values
checked, read-only vs run-time parameters).
"""
from dataclasses import dataclass

import pytest

from cadenet_common.parameters import check_fields, config_from_values, config_parameters, parameter, ParameterSpec


@dataclass(frozen=True)
class Inner:
    low: float = parameter(1.0, "low edge", (0.0, 10.0), dynamic=True)
    high: float = parameter(2.0, "high edge", (0.0, 10.0), dynamic=True)
    temperature: float = parameter(0.5, "renamed", (0.01, 5.0), name="inner_temperature")

    def __post_init__(self):
        check_fields(self)
        if self.low > self.high:
            raise ValueError(f"low {self.low} above high {self.high}")


@dataclass(frozen=True)
class Outer:
    inner: Inner = Inner()
    mode: str = parameter("a", "a mode", choices=("a", "b"))
    not_a_parameter: int = 3

    def __post_init__(self):
        check_fields(self)


def test_specs_flatten_nested_configurations_in_field_order_with_their_names():
    specs = config_parameters(Outer)
    assert [s.name for s in specs] == ["low", "high", "inner_temperature", "mode"]
    assert [s.dynamic for s in specs] == [True, True, False, False]
    assert specs[3].choices == ("a", "b") and specs[0].range == (0.0, 10.0)


def test_values_build_the_configuration_back_and_its_checks_apply():
    assert config_from_values(Outer, {s.name: s.default for s in config_parameters(Outer)}) == Outer()
    built = config_from_values(Outer, {"low": 3.0, "high": 4.0, "inner_temperature": 1.0, "mode": "b"})
    assert built.inner == Inner(3.0, 4.0, 1.0) and built.mode == "b" and built.not_a_parameter == 3
    with pytest.raises(ValueError, match="low 5.0 above high 4.0"):
        config_from_values(Outer, {"low": 5.0, "high": 4.0})
    with pytest.raises(ValueError, match="outside"):
        config_from_values(Outer, {"inner_temperature": 9.0})
    with pytest.raises(ValueError, match="not one of"):
        config_from_values(Outer, {"mode": "c"})


def test_declaration_on_a_node_checks_start_values_and_marks_read_only():
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from cadenet_common.ros.parameters import declare_parameters

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=231)
    try:
        node = Node("param_probe", context=context, parameter_overrides=[Parameter("confidence", value=1.7)])
        with pytest.raises(ValueError, match="parameter confidence rejected"):
            declare_parameters(node, [ParameterSpec("confidence", 0.25, "c", range=(0.0, 1.0))])
        node.destroy_node()
        node = Node("param_probe2", context=context, parameter_overrides=[Parameter("mode", value="x")])
        with pytest.raises(ValueError, match="mode='x' is not one of"):
            declare_parameters(node, [ParameterSpec("mode", "a", "m", choices=("a", "b"))])
        node.destroy_node()

        applied = []
        node = Node("param_probe3", context=context)
        specs = [ParameterSpec("model", "m", "fixed"), ParameterSpec("low", 1.0, "l", (0.0, 10.0), dynamic=True),
                 ParameterSpec("high", 2.0, "h", (0.0, 10.0), dynamic=True)]

        def validate(values):
            if values["low"] > values["high"]:
                raise ValueError("low above high")

        params = declare_parameters(node, specs, validate=validate, apply=applied.append)
        assert node.describe_parameter("model").read_only and not node.describe_parameter("low").read_only
        refused = node.set_parameters([Parameter("model", value="other")])[0]
        assert not refused.successful and "read-only" in refused.reason and params.model == "m"
        assert not node.set_parameters([Parameter("low", value=11.0)])[0].successful  # out of range
        result = node.set_parameters([Parameter("low", value=3.0)])[0]
        assert not result.successful and result.reason == "low above high" and params.low == 1.0
        assert node.set_parameters([Parameter("high", value=5.0)])[0].successful
        assert node.set_parameters([Parameter("low", value=3.0)])[0].successful
        assert (params.low, params.high) == (3.0, 5.0) and applied == [{"high": 5.0}, {"low": 3.0}]
        node.destroy_node()
    finally:
        context.try_shutdown()
