"""``ntuhr bringup --config report``: the shipped report preset, validated like any user file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ntuhr_bringup.config_schema import (
    DEFAULT_CONFIG,
    config_path,
    load_config,
    shipped_configs,
)
from ntuhr_common.errors import ConfigError

pytestmark = pytest.mark.unit

REPORT = DEFAULT_CONFIG.parent / "report.yaml"


def test_report_is_a_shipped_name_and_overrides_the_default() -> None:
    assert "report" in shipped_configs()
    assert config_path("report") == REPORT
    config = load_config("report")
    planner = config.nodes["planner"].parameters
    assert planner["controls"] == "report" and planner["footstep_mode"] == "report"
    assert load_config().nodes["planner"].parameters["controls"] == "robot"
    # only overrides: every node and every other parameter as in the default
    default = load_config()
    assert config.nodes.keys() == default.nodes.keys()
    overridden = yaml.safe_load(REPORT.read_text())["nodes"]["planner"]["parameters"]
    for key, value in default.nodes["planner"].parameters.items():
        assert planner[key] == overridden.get(key, value)


def test_the_report_preset_builds_the_planner_core() -> None:
    from ntuhr_planning.controls import control_set
    from ntuhr_planning.planner_node import PARAMETERS, config_from

    params = load_config("report").nodes["planner"].parameters
    config = config_from({k: params.get(k, v[0]) for k, v in PARAMETERS.items()})
    assert config.rrt.controls == control_set("report")
    assert config.footsteps.mode == "report" and config.footsteps.step_bound_m == 0.08


def test_a_path_still_works_and_an_unknown_name_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "mine.yaml"
    p.write_text("nodes:\n  planner:\n    parameters:\n      controls: report\n")
    assert load_config(p).nodes["planner"].parameters["controls"] == "report"
    assert load_config(str(p)).nodes["planner"].parameters["controls"] == "report"
    with pytest.raises(ConfigError, match=r"config nosuch: no such file and no shipped config .*shipped: report"):
        load_config("nosuch")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
