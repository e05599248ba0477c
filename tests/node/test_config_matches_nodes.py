"""The bringup default config is the schema of user configs: it must list exactly the
parameters each node declares, with values of the declared types."""

from __future__ import annotations

import importlib

import pytest

from ntuhr_bringup.config_schema import load_config

pytestmark = pytest.mark.node

CONFIG = load_config()
IGNORED = {"use_sim_time", "start_type_description_service"}


@pytest.mark.parametrize("name", sorted(CONFIG.nodes))
def test_default_config_lists_the_nodes_parameters(name, ros_context):
    import rclpy.node

    spec = CONFIG.nodes[name]
    module = importlib.import_module(spec.module)
    classes = [
        v
        for v in vars(module).values()
        if isinstance(v, type) and issubclass(v, rclpy.node.Node) and v.__module__ == spec.module
    ]
    assert len(classes) == 1, f"{spec.module} should define one node class, found {classes}"
    from rclpy.parameter import Parameter

    # the faces node would otherwise train its default model in the background
    overrides = [Parameter("model_path", value="none")] if name == "faces" else []
    node = classes[0](context=ros_context, parameter_overrides=overrides)
    try:
        assert node.get_name() == spec.node_name
        declared = {k: p.value for k, p in node._parameters.items() if k not in IGNORED}
        listed = {k: v for k, v in spec.parameters.items() if k not in IGNORED}
        assert sorted(listed) == sorted(declared), "default.yaml and the node disagree on parameter names"
        for key, value in listed.items():
            default = declared[key]
            if isinstance(default, float):
                assert isinstance(value, (int, float)) and not isinstance(value, bool), key
            elif isinstance(default, (list, tuple)):
                assert isinstance(value, list), key
            else:
                assert type(value) is type(default), (key, value, default)
    finally:
        shutdown = getattr(node, "shutdown", None)
        if callable(shutdown):
            shutdown()
        node.destroy_node()
