"""The cores never import the middleware: only faces_node.py may touch rclpy or *_msgs."""

import ast
from pathlib import Path

import pytest

import ntuhr_faces

pytestmark = pytest.mark.unit

PKG = Path(ntuhr_faces.__file__).parent


@pytest.mark.parametrize("path", sorted(p for p in PKG.glob("*.py") if p.name != "faces_node.py"), ids=lambda p: p.name)
def test_core_module_has_no_ros_import(path):
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    bad = [n for n in names if n.split(".")[0] == "rclpy" or n.split(".")[0].endswith("_msgs") or n in ("ntuhr_bringup.runtime", "ntuhr_bringup.conversions")]
    assert bad == [], f"{path.name} imports {bad}"
