"""The cores stay pure: no rclpy and no message package imports outside the nodes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

PKG = Path(__file__).resolve().parents[3] / "ntuhr_vision"
NODES = {"stereo_node.py", "mapping_node.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(p for p in PKG.glob("*.py") if p.name not in NODES),
                         ids=lambda p: p.name)
def test_core_module_imports_no_ros(path: Path) -> None:
    bad = {n for n in _imports(path)
           if n.split(".")[0] == "rclpy" or n.split(".")[0].endswith("_msgs")
           or n in ("ntuhr_bringup.runtime", "ntuhr_bringup.conversions")}
    assert not bad, f"{path.name} imports {sorted(bad)}"


@pytest.mark.parametrize("name", ["stereo.yaml", "mapping.yaml"])
def test_shipped_parameter_files_name_only_declared_parameters(name: str) -> None:
    """The config files list exactly the parameters the nodes declare, with valid values."""
    import rclpy  # noqa: F401  (the node modules import it)
    import yaml

    from ntuhr_vision import mapping_node, stereo_node

    doc = yaml.safe_load((PKG / "config" / name).read_text())
    (node_name, body), = doc.items()
    params = body["ros__parameters"]
    declared = stereo_node.PARAMETERS if name == "stereo.yaml" else mapping_node.PARAMETERS
    assert set(params) == set(declared)
    for key, value in params.items():
        assert type(value) is type(declared[key][0]), key
    if name == "stereo.yaml":
        stereo_node.matcher_config_from(params)
