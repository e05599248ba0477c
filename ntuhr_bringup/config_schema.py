"""Bringup configuration: the shipped ``config/default.yaml`` is both the default and the schema.

A user's YAML overrides it: it may disable nodes, change ``required``/restart settings, and
set parameters. A node name that the default does not list, a parameter it does not list,
a value of another type, or a value outside the range the node declares for that parameter
(its ``ParameterDescriptor``, read from the node's module without starting it) is an error
naming the key, before anything is started.

Format::

    startup_timeout_s: 30          # how long a node may take to appear on the graph
    stop_timeout_s: 8              # SIGINT -> SIGKILL grace period
    restart_budget_reset_s: 30     # a node up this long has its restart count cleared
    nodes:
      planner:
        module: ntuhr_planning.planner_node      # run as `python -m <module> --ros-args --params-file ...`
        node_name: ntuhr_planner         # the ROS node name bringup waits for
        enabled: true
        required: true                   # bringup fails if it cannot be kept up
        max_restarts: 3
        restart_backoff_s: 1.0           # doubled after each restart
        parameters: {...}                # ROS parameters
"""

from __future__ import annotations

import copy
import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ntuhr_common.errors import ConfigError

DEFAULT_CONFIG = Path(__file__).resolve().parent / "config" / "default.yaml"

_NODE_KEYS = {
    "module": str,
    "node_name": str,
    "enabled": bool,
    "required": bool,
    "max_restarts": int,
    "restart_backoff_s": float,
    "parameters": dict,
    "description": str,
}
_TOP_KEYS = {"startup_timeout_s": float, "stop_timeout_s": float, "restart_budget_reset_s": float, "nodes": dict}


@dataclass(frozen=True)
class NodeSpec:
    name: str
    module: str
    node_name: str
    enabled: bool = True
    required: bool = True
    max_restarts: int = 3
    restart_backoff_s: float = 1.0
    parameters: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def installed(self) -> bool:
        try:
            return importlib.util.find_spec(self.module) is not None
        except ModuleNotFoundError:
            return False


@dataclass(frozen=True)
class BringupConfig:
    nodes: dict[str, NodeSpec]
    startup_timeout_s: float = 30.0
    stop_timeout_s: float = 8.0
    #: a node that stayed up this long since its last start has its restart count cleared:
    #: ``max_restarts`` bounds a crash loop (dying again within this time), not the number
    #: of outside kills over a long run
    restart_budget_reset_s: float = 30.0


def _type_ok(value: Any, expected: type) -> bool:
    if expected is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if expected is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, expected)


def _param_type_ok(value: Any, default: Any) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, list):
        if not isinstance(value, list):
            return False
        if not default or not value:
            return True
        return all(_param_type_ok(v, default[0]) for v in value)
    return True


def _type_name(v: Any) -> str:
    return {bool: "bool", int: "int", float: "float", str: "string", list: "list", dict: "mapping"}.get(
        type(v), type(v).__name__
    )


def _load_yaml(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"config file {path} is not valid YAML{where}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping at the top")
    return data


def _check_keys(section: dict, allowed: dict[str, type], where: str) -> None:
    for key, value in section.items():
        if key not in allowed:
            raise ConfigError(f"{where}{key}: unknown key (known: {', '.join(sorted(allowed))})")
        if not _type_ok(value, allowed[key]):
            raise ConfigError(
                f"{where}{key}: expected {allowed[key].__name__}, got {_type_name(value)} {value!r}"
            )


def _check_numbers(section: dict, where: str) -> None:
    """Timeouts and restart settings: finite, and not negative (a NaN back-off would make
    every restart wait forever, a negative one start at once)."""
    for key in ("startup_timeout_s", "stop_timeout_s", "restart_budget_reset_s"):
        if key in section and not (math.isfinite(section[key]) and section[key] > 0):
            raise ConfigError(f"{where}{key}: {section[key]!r} must be a positive number of seconds")
    if "restart_backoff_s" in section and not (
        math.isfinite(section["restart_backoff_s"]) and section["restart_backoff_s"] >= 0
    ):
        raise ConfigError(f"{where}restart_backoff_s: {section['restart_backoff_s']!r} must be a finite number >= 0")
    if "max_restarts" in section and section["max_restarts"] < 0:
        raise ConfigError(f"{where}max_restarts: {section['max_restarts']!r} must be >= 0")


def check_parameter_ranges(name: str, module: str, values: dict[str, Any]) -> None:
    """Raise ConfigError naming the first of ``values`` outside the range the node in
    ``module`` declares for it (the same check rclpy makes when the node starts)."""
    from ntuhr_bringup.validate import declared_parameters, descriptor_range

    declared = declared_parameters(module)
    for key, value in values.items():
        if key not in declared or isinstance(value, (bool, list, str)):
            continue
        bounds = descriptor_range(declared[key][1])
        if bounds is None:
            continue
        lo, hi = bounds
        if not lo <= value <= hi:
            raise ConfigError(f"nodes.{name}.parameters.{key}: {value!r} is outside its range [{lo:g}, {hi:g}]")


def shipped_configs() -> list[str]:
    """Names of the shipped override files (``config/<name>.yaml`` besides the default)."""
    return sorted(p.stem for p in DEFAULT_CONFIG.parent.glob("*.yaml") if p != DEFAULT_CONFIG)


def config_path(value: str | Path) -> Path:
    """A config file: ``value`` itself when it names a file, else the shipped ``config/<value>.yaml``
    (``report``: the report's methods, docs/report.md)."""
    path = Path(value)
    if path.is_file() or path.suffix or len(path.parts) > 1:
        return path
    shipped = DEFAULT_CONFIG.parent / f"{value}.yaml"
    if shipped.is_file() and shipped != DEFAULT_CONFIG:
        return shipped
    raise ConfigError(f"config {value}: no such file and no shipped config of that name "
                      f"(shipped: {', '.join(shipped_configs()) or 'none'})")


def load_config(path: str | Path | None = None) -> BringupConfig:
    """The default configuration, overridden by ``path`` (a file, or a shipped name) if given."""
    base = _load_yaml(DEFAULT_CONFIG)
    merged = copy.deepcopy(base)
    if path is not None:
        user = _load_yaml(config_path(path))
        _check_keys(user, _TOP_KEYS, "")
        _check_numbers(user, "")
        for key, value in user.items():
            if key != "nodes":
                merged[key] = value
        for name, override in (user.get("nodes") or {}).items():
            if name not in base["nodes"]:
                raise ConfigError(
                    f"nodes.{name}: unknown node (known: {', '.join(sorted(base['nodes']))})"
                )
            if override is None:
                continue
            if not isinstance(override, dict):
                raise ConfigError(f"nodes.{name}: expected a mapping, got {_type_name(override)}")
            _check_keys(override, _NODE_KEYS, f"nodes.{name}.")
            _check_numbers(override, f"nodes.{name}.")
            if "module" in override and override["module"] != base["nodes"][name]["module"]:
                raise ConfigError(f"nodes.{name}.module: cannot be changed (it is {base['nodes'][name]['module']})")
            defaults = base["nodes"][name].get("parameters") or {}
            for pkey, pval in (override.get("parameters") or {}).items():
                if pkey == "use_sim_time":
                    if not isinstance(pval, bool):
                        raise ConfigError(f"nodes.{name}.parameters.use_sim_time: expected bool")
                    continue
                if pkey not in defaults:
                    raise ConfigError(
                        f"nodes.{name}.parameters.{pkey}: unknown parameter"
                        f" (known: {', '.join(sorted(defaults)) or 'none'})"
                    )
                if not _param_type_ok(pval, defaults[pkey]):
                    raise ConfigError(
                        f"nodes.{name}.parameters.{pkey}: expected {_type_name(defaults[pkey])},"
                        f" got {_type_name(pval)} {pval!r}"
                    )
            checked = {k: v for k, v in (override.get("parameters") or {}).items() if k != "use_sim_time"}
            module = base["nodes"][name]["module"]
            if checked and NodeSpec(name, module, "").installed():
                # the shipped values are in range (a test checks that): only a user's are read
                check_parameter_ranges(name, module, checked)
            node = merged["nodes"][name]
            for key, value in override.items():
                if key == "parameters":
                    node.setdefault("parameters", {}).update(value)
                else:
                    node[key] = value
    nodes = {}
    for name, spec in merged["nodes"].items():
        _check_keys(spec, _NODE_KEYS, f"nodes.{name}.")
        nodes[name] = NodeSpec(
            name=name,
            module=spec["module"],
            node_name=spec.get("node_name", name),
            enabled=spec.get("enabled", True),
            required=spec.get("required", True),
            max_restarts=spec.get("max_restarts", 3),
            restart_backoff_s=float(spec.get("restart_backoff_s", 1.0)),
            parameters=dict(spec.get("parameters") or {}),
            description=spec.get("description", ""),
        )
    return BringupConfig(
        nodes=nodes,
        startup_timeout_s=float(merged.get("startup_timeout_s", 30.0)),
        stop_timeout_s=float(merged.get("stop_timeout_s", 8.0)),
        restart_budget_reset_s=float(merged.get("restart_budget_reset_s", 30.0)),
    )


def select_nodes(config: BringupConfig, only: list[str] | None) -> list[NodeSpec]:
    """The nodes to start: ``only`` (each must exist), else every enabled one.

    Their ``package://`` parameters are resolved here, so a missing file is a config error
    before anything starts."""
    for spec in config.nodes.values():
        if spec.enabled or (only and spec.name in only):
            resolved_parameters(spec)
    if only:
        for name in only:
            if name not in config.nodes:
                raise ConfigError(f"--only {name}: unknown node (known: {', '.join(sorted(config.nodes))})")
        chosen = [config.nodes[n] for n in only]
        missing = [s for s in chosen if not s.installed()]
        if missing:
            raise ConfigError(f"--only {missing[0].name}: module {missing[0].module} is not installed")
        return chosen
    return [s for s in config.nodes.values() if s.enabled]


def resolve_package_uri(value: str) -> str:
    """``package://<python package>/<path>`` -> the file inside that installed package.

    The default config names shipped files this way (``package://ntuhr_description/worlds/
    default.yaml``), as ROS names meshes; any other string is returned unchanged.
    """
    if not value.startswith("package://"):
        return value
    pkg, _, rel = value.removeprefix("package://").partition("/")
    spec = importlib.util.find_spec(pkg) if pkg else None
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(f"{value}: no installed package {pkg!r}")
    path = Path(list(spec.submodule_search_locations)[0]) / rel
    if not path.exists():
        raise ConfigError(f"{value}: {path} does not exist")
    return str(path)


def resolved_parameters(spec: NodeSpec) -> dict[str, Any]:
    out = {}
    for key, value in spec.parameters.items():
        try:
            if isinstance(value, str):
                value = resolve_package_uri(value)
            elif isinstance(value, list):
                value = [resolve_package_uri(v) if isinstance(v, str) else v for v in value]
        except ConfigError as exc:
            raise ConfigError(f"nodes.{spec.name}.parameters.{key}: {exc}") from None
        out[key] = value
    return out


def params_file_text(spec: NodeSpec) -> str:
    """A ROS 2 parameters file for the node (the ``/**`` wildcard matches any node name)."""
    return yaml.safe_dump({"/**": {"ros__parameters": resolved_parameters(spec)}}, sort_keys=True)
