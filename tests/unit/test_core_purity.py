"""The split the project keeps, read from the import statements (every one, lazy ones too):

* ``ntuhr_common`` imports nothing of the project, and of the rest only numpy, PyYAML and
  OpenCV (for map images that are not PGM);
* algorithm cores never import the middleware, the ROS conversions or the node runtime;
* no core imports a node module or a CLI module; no node imports a CLI module.

A node module is ``*_node.py`` (named by its role: ``stereo_node.py``, ``planner_node.py``, ...), a CLI module ``cli.py`` or ``*_cli.py``.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]
PROJECT = ("ntuhr_common", "ntuhr_planning", "ntuhr_vision", "ntuhr_faces", "ntuhr_description", "ntuhr_bringup")
CORE_PACKAGES = ("ntuhr_common", "ntuhr_planning", "ntuhr_vision", "ntuhr_faces", "ntuhr_description")
#: what only nodes may import: the client library, message packages (by suffix), and the
#: runtime package's ROS side (conversions, node runner, bag I/O over rclpy)
MIDDLEWARE = ("rclpy", "builtin_interfaces", "rosgraph_msgs", "ntuhr_bringup.bag_ros",
              "ntuhr_bringup.conversions", "ntuhr_bringup.runtime")
COMMON_THIRD_PARTY = {"numpy", "yaml", "cv2"}


def _is_node_module(path: Path) -> bool:
    return path.name.endswith("_node.py")


def _is_cli_module(path: Path) -> bool:
    return path.name == "cli.py" or path.name.endswith("_cli.py")


def _module_name(path: Path) -> str:
    return ".".join(path.relative_to(REPO).with_suffix("").parts)


def _imports(path: Path) -> list[str]:
    """Every module ``path`` imports, relative imports resolved; ``from a import b`` gives
    both ``a`` and ``a.b`` (b may be a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).rsplit(".", 1)[0]
    names = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names += [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - n.level + 1])
                module = f"{base}.{n.module}" if n.module else base
            else:
                module = n.module or ""
            names.append(module)
            names += [f"{module}.{a.name}" for a in n.names]
    return names


def _project_module_path(name: str) -> Path | None:
    """The file of a project module name, or None (not the project's, or not a module)."""
    if name.split(".")[0] not in PROJECT:
        return None
    p = REPO.joinpath(*name.split("."))
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


def _modules(packages, keep) -> list[Path]:
    return sorted(p for pkg in packages for p in (REPO / pkg).rglob("*.py") if keep(p))


def _id(p: Path) -> str:
    return str(p.relative_to(REPO))


CORES = _modules(CORE_PACKAGES, lambda p: not _is_node_module(p) and not _is_cli_module(p))
NODES = _modules(PROJECT, _is_node_module)


@pytest.mark.parametrize("path", _modules(("ntuhr_common",), lambda p: True), ids=_id)
def test_common_imports_nothing_of_the_project(path: Path):
    tops = {name.split(".")[0] for name in _imports(path)}
    bad = sorted(t for t in tops - {"ntuhr_common", "__future__"}
                 if t not in sys.stdlib_module_names and t not in COMMON_THIRD_PARTY)
    assert not bad, f"{_id(path)} imports {bad}: ntuhr_common stays a leaf every core may import"


@pytest.mark.parametrize("path", CORES, ids=_id)
def test_core_module_does_not_import_middleware(path: Path):
    bad = [
        name
        for name in _imports(path)
        if name.split(".")[0].endswith("_msgs")
        or name.split(".")[0].endswith("_srvs")
        or any(name == m or name.startswith(m + ".") for m in MIDDLEWARE)
    ]
    assert not bad, f"{_id(path)} imports {bad}: move that into the node"


@pytest.mark.parametrize("path", CORES, ids=_id)
def test_core_module_does_not_import_a_node_or_a_cli(path: Path):
    bad = sorted({name for name in _imports(path)
                  if (p := _project_module_path(name)) is not None and (_is_node_module(p) or _is_cli_module(p))})
    assert not bad, f"{_id(path)} imports {bad}: a core is called by nodes and CLIs, never the other way"


@pytest.mark.parametrize("path", NODES, ids=_id)
def test_node_module_does_not_import_a_cli(path: Path):
    bad = sorted({name for name in _imports(path)
                  if (p := _project_module_path(name)) is not None and _is_cli_module(p)})
    assert not bad, f"{_id(path)} imports {bad}: what a node and a CLI share belongs in a core module"


def test_the_rules_see_relative_and_lazy_imports():
    mod = REPO / "ntuhr_planning" / "footsteps.py"
    names = _imports(mod)
    assert "ntuhr_planning.grid" in names and "ntuhr_planning.grid.ConfigurationSpace" in names
    sim = REPO / "ntuhr_description" / "sim_node.py"
    assert any(_project_module_path(n) == REPO / "ntuhr_description" / "walker.py" for n in _imports(sim))


def test_shared_types_are_pure():
    for name in ("datapath.py", "env.py", "bags.py", "config_schema.py", "shm.py",
                 "bag_recover.py", "argtypes.py", "lifetime.py"):
        imports = _imports(REPO / "ntuhr_bringup" / name)
        assert not any(i.startswith("rclpy") or i.endswith("_msgs") for i in imports), name


def test_nodes_and_models_are_named_by_their_role():
    """``stereo_node.py``, ``planner_node.py``, ``robot_model.py``, ``face_model.py``: a module
    name says which node or model it is without its package."""
    vague = sorted(str(p.relative_to(REPO)) for pkg in PROJECT for name in ("node.py", "model.py")
                   for p in (REPO / pkg).glob(name))
    assert vague == []
