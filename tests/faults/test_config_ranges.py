"""Issue 15: out-of-range config values are refused before anything starts (exit 2, one line
naming the key), from the ranges the nodes declare; a node that exits 2 is not restarted."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from ntuhr_bringup.config_schema import check_parameter_ranges, load_config
from ntuhr_common.errors import ConfigError

pytestmark = pytest.mark.faults


def _config(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "user.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "match"), [
    ("nodes: {planner: {parameters: {time_limit_s: 500}}}",
     r"nodes\.planner\.parameters\.time_limit_s: 500 is outside its range \[0\.01, 120\]"),
    ("nodes: {planner: {parameters: {time_limit_s: .nan}}}", r"nodes\.planner\.parameters\.time_limit_s: nan"),
    ("nodes: {stereo: {parameters: {num_disparities: 1}}}", r"nodes\.stereo\.parameters\.num_disparities: 1 is"),
    ("nodes: {faces: {parameters: {max_faces: 0}}}", r"nodes\.faces\.parameters\.max_faces: 0 is"),
    ("nodes: {mapping: {parameters: {resolution_m: 0.0001}}}", r"nodes\.mapping\.parameters\.resolution_m"),
    ("nodes: {sim: {parameters: {step_period_s: 0.1}}}", r"nodes\.sim\.parameters\.step_period_s: 0\.1 is"),
    ("nodes: {sim: {restart_backoff_s: .nan}}", r"nodes\.sim\.restart_backoff_s: nan must be a finite number"),
    ("nodes: {sim: {restart_backoff_s: -1}}", r"nodes\.sim\.restart_backoff_s: -1"),
    ("nodes: {sim: {restart_backoff_s: .inf}}", r"nodes\.sim\.restart_backoff_s: inf"),
    ("nodes: {sim: {max_restarts: -1}}", r"nodes\.sim\.max_restarts: -1 must be >= 0"),
    ("startup_timeout_s: .nan", r"^startup_timeout_s: nan must be a positive"),
    ("stop_timeout_s: 0", r"^stop_timeout_s: 0 must be a positive"),
])
def test_out_of_range_values_are_refused_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config(_config(tmp_path, text))


def test_in_range_values_pass(tmp_path: Path) -> None:
    config = load_config(_config(tmp_path, "nodes: {planner: {parameters: {time_limit_s: 120}}}"))
    assert config.nodes["planner"].parameters["time_limit_s"] == 120


@pytest.mark.parametrize("name", sorted(load_config().nodes))
def test_the_shipped_values_lie_in_the_declared_ranges(name: str) -> None:
    spec = load_config().nodes[name]
    check_parameter_ranges(name, spec.module, spec.parameters)


def test_the_cli_exits_2_with_one_line(tmp_path: Path, python: str) -> None:
    path = _config(tmp_path, "nodes: {planner: {parameters: {time_limit_s: 500}}}")
    proc = subprocess.run([python, "-m", "ntuhr_bringup.cli", "bringup", "--config", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "time_limit_s" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.integration
def test_a_node_started_with_an_out_of_range_value_exits_2_with_one_line(process_env, python: str) -> None:
    proc = subprocess.run([python, "-m", "ntuhr_planning.planner_node", "--ros-args", "-p", "time_limit_s:=500.0"],
                          env=process_env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "time_limit_s" in lines[0], proc.stderr


@pytest.mark.integration
def test_the_supervisor_does_not_restart_a_node_that_exited_2(process_env) -> None:
    """A node refusing its parameters fails the same way on every start: restarting it
    three times only hides the reason (and a NaN back-off must never get this far)."""
    from ntuhr_bringup.bringup import Supervisor
    from ntuhr_bringup.config_schema import BringupConfig, NodeSpec

    spec = NodeSpec(name="faces", module="ntuhr_faces.faces_node", node_name="ntuhr_faces", required=True,
                    max_restarts=3, restart_backoff_s=0.1,
                    parameters={"model_path": "none", "background_frames": 2})
    lines: list[str] = []
    sup = Supervisor(BringupConfig(nodes={"faces": spec}, startup_timeout_s=60.0, stop_timeout_s=5.0), [spec],
                     printer=lines.append, env=process_env)
    code = sup.run(duration_s=90.0)
    text = "\n".join(lines)
    assert code == 1, text
    assert "exited with code 2 (bad parameters: background_frames 2" in text and "not restarting" in text, text
    assert "restarting in" not in text and sup.children["faces"].restarts == 0, text
