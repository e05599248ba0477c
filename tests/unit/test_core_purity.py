"""The split the project keeps: algorithm cores never import the middleware."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]
CORE_PACKAGES = ("ntuhr_planning", "ntuhr_vision", "ntuhr_faces", "ntuhr_description")
MIDDLEWARE = ("rclpy", "builtin_interfaces", "rosgraph_msgs", "ntuhr_bringup.ros", "ntuhr_bringup.bag_ros")


def _is_node_module(path: Path) -> bool:
    return path.name == "node.py" or path.name.endswith("_node.py")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names += [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            names.append(n.module)
    return names


def _core_modules() -> list[Path]:
    return sorted(
        p for pkg in CORE_PACKAGES for p in (REPO / pkg).rglob("*.py") if not _is_node_module(p)
    )


@pytest.mark.parametrize("path", _core_modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_core_module_does_not_import_middleware(path: Path):
    bad = [
        name
        for name in _imports(path)
        if name.split(".")[0].endswith("_msgs")
        or name.split(".")[0].endswith("_srvs")
        or any(name == m or name.startswith(m + ".") for m in MIDDLEWARE)
    ]
    assert not bad, f"{path.relative_to(REPO)} imports {bad}: move that into the node"


def test_shared_types_are_pure():
    for name in ("datapath.py", "env.py", "bags.py", "config_schema.py", "shm.py",
                 "bag_recover.py", "argtypes.py", "lifetime.py"):
        imports = _imports(REPO / "ntuhr_bringup" / name)
        assert not any(i.startswith("rclpy") or i.endswith("_msgs") for i in imports), name
