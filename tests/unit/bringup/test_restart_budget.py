"""The supervisor's restart budget bounds a crash loop, not the outside kills of a long run."""

from __future__ import annotations

import time

import pytest

from ntuhr_bringup.bringup import Supervisor
from ntuhr_bringup.config_schema import BringupConfig, NodeSpec, load_config
from ntuhr_common.errors import ConfigError

pytestmark = pytest.mark.unit


def _supervisor(reset_s: float, lines: list[str]) -> Supervisor:
    spec = NodeSpec(name="sim", module="ntuhr_description.sim_node", node_name="ntuhr_sim", required=True,
                    max_restarts=2, restart_backoff_s=0.0)
    config = BringupConfig(nodes={"sim": spec}, restart_budget_reset_s=reset_s)
    return Supervisor(config, [spec], printer=lines.append, env={})


def _killed_after(sup: Supervisor, up_for_s: float) -> None:
    child = sup.children["sim"]
    child.up_since = time.monotonic() - up_for_s
    sup._on_exit(child, -9)  # noqa: SLF001 - the policy under test, without processes


def test_a_node_killed_after_running_well_keeps_being_restarted():
    lines: list[str] = []
    sup = _supervisor(30.0, lines)
    for _ in range(6):  # six kills, each after 45 s up (a chaos soak's one kill a minute)
        _killed_after(sup, 45.0)
        assert sup.children["sim"].state == "restarting", lines
    assert sup.failed_required is None and sup.children["sim"].restarts == 1


def test_a_crash_loop_still_gives_up_after_max_restarts():
    lines: list[str] = []
    sup = _supervisor(30.0, lines)
    for _ in range(2):
        _killed_after(sup, 5.0)
        assert sup.children["sim"].state == "restarting"
    _killed_after(sup, 5.0)
    assert sup.children["sim"].state == "failed" and sup.failed_required == "sim"
    assert "restarted 2 times: giving up on this required node" in lines[-1]


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf")])
def test_the_reset_time_must_be_a_positive_number(tmp_path, value):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"restart_budget_reset_s: {value if value == value else '.nan'}\n".replace("inf", ".inf"))
    with pytest.raises(ConfigError, match="restart_budget_reset_s"):
        load_config(cfg)
