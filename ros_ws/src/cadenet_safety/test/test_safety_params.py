"""Each node's declared PARAMETERS and its YAML file list the same keys with the same defaults."""
import pathlib

import pytest
import yaml

CONFIG = pathlib.Path(__file__).resolve().parents[1] / "config"


@pytest.mark.parametrize("module, node, file", [
    ("cadenet_safety.safety_node", "safety_node", "safety.yaml"),
    ("cadenet_safety.player_node", "bag_player", "player.yaml"),
])
def test_yaml_documents_every_declared_parameter(module, node, file):
    import importlib

    specs = importlib.import_module(module).PARAMETERS
    params = yaml.safe_load((CONFIG / file).read_text())[node]["ros__parameters"]
    assert sorted(params) == sorted(s.name for s in specs)
    for spec in specs:
        assert params[spec.name] == spec.default, f"{file}: {spec.name} differs from the declared default"
        assert spec.description


def test_bad_parameter_values_are_rejected_with_the_name():
    import rclpy
    from rclpy.node import Node

    from cadenet_safety.node_tools import ParameterSpec, declare_parameters

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=231)
    try:
        node = Node("param_probe", context=context,
                    parameter_overrides=[rclpy.parameter.Parameter("confidence", value=1.7)])
        with pytest.raises(ValueError, match="parameter confidence rejected"):
            declare_parameters(node, [ParameterSpec("confidence", 0.25, "c", range=(0.0, 1.0))])
        with pytest.raises(ValueError, match="mode='x' is not one of"):
            declare_parameters(node, [ParameterSpec("mode", "x", "m", choices=("a", "b"))])
        node.destroy_node()
    finally:
        context.try_shutdown()
