"""The control set U and the leg limits derived from the URDF (ntuhr_planning.controls)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ntuhr_bringup.cli import main
from ntuhr_description.feet import FootstepLimits
from ntuhr_description.robot_model import load_model
from ntuhr_planning.controls import check_controls, control_set, controls_table, leg_limits
from ntuhr_planning.rrt import DEFAULT_CONTROLS, WITH_TURN_IN_PLACE

pytestmark = pytest.mark.unit


def test_control_sets() -> None:
    assert control_set("report") == DEFAULT_CONTROLS  # the report's three arcs
    assert control_set("robot") == WITH_TURN_IN_PLACE
    with pytest.raises(ValueError, match="control set 'wheels'"):
        control_set("wheels")


@pytest.mark.parametrize("robot", ["ntuhr2", "ntuhr1"])
def test_forward_reach_is_the_straight_leg_triangle(robot: str) -> None:
    # the pelvis midway between the soles at the walking crouch: each leg reaches dx / 2 forward
    # or back when hip-to-ankle is as long as the knee allows, so dx = 2 sqrt(C^2 - h^2) with h
    # the hip point's height above the ankle point. C = thigh + shank on NTUHR-II (straight at
    # q = 0); NTUHR-I's knee, 12 mm off the line and stopped at 0, never straightens: C is its
    # hip-ankle distance at q = 0 (no other joint limit binds first on these legs)
    legs = leg_limits(robot)
    model = load_model(robot)
    leg = model.leg("left")
    ankle = model.forward_kinematics()[model.chain(leg.sole_link)[-2].child][:3, 3]
    c = float(np.linalg.norm(leg.hip - ankle))
    assert (c == pytest.approx(leg.thigh + leg.shank, abs=1e-9)) is leg.closed_form
    h = float(model.dimensions.base_height_m) - legs.pelvis_drop_m + float(leg.hip[2]) - leg.ankle_height
    expected = 2 * math.sqrt(c**2 - h**2)
    assert legs.max_forward_m == pytest.approx(expected, abs=1e-6)
    assert legs.max_backward_m == pytest.approx(expected, abs=1e-6)


def test_every_footstep_bound_lies_within_the_leg_limits() -> None:
    legs = leg_limits("ntuhr2")
    for limits in (FootstepLimits(), FootstepLimits.report()):
        check_controls(limits, legs)
    assert legs.max_turn_rad >= math.pi / 6  # hip yaw allows U's turns (turning in place included)
    with pytest.raises(ValueError, match="forward reach"):
        check_controls(FootstepLimits(step_max1_m=0.1, step_max2_m=0.3), legs)
    with pytest.raises(ValueError, match="soles in place"):
        check_controls(FootstepLimits(turn_max1_rad=0.3, turn_max2_rad=0.6), legs)


def test_controls_table_counts_the_footsteps_of_each_control() -> None:
    rows = {(r["length_m"], r["turn_rad"]): r for r in controls_table()}
    stride = rows[(0.12, 0.0)]
    assert stride["in_report"] and stride["footsteps_adapted"] == 2 and stride["footsteps_report"] == 2
    turn = rows[(0.0, round(math.pi / 6, 4))]
    assert not turn["in_report"] and turn["footsteps_adapted"] == 3  # ceil(0.524 / 0.2)
    assert turn["footsteps_report"] == 2  # 0.35 (exactly theta_max1), then the remaining 0.17


# a robot facing a wall 5 cm ahead of its footprint (0.12 m radius): the report's U has no move
WALL_MAP = "\n".join(["type octile", "height 40", "width 40", "map"] + ["." * 20 + "@" * 2 + "." * 18] * 40) + "\n"


def _plan(capsys, map_file: Path, *extra: str) -> tuple[int, dict]:
    code = main(["plan", "--map", str(map_file), "--resolution", "0.05", "--start", "0.83,1.0,0",
                 "--goal", "0.3,1.0,3.14", "--time-limit", "5", "--json", *extra])
    return code, json.loads(capsys.readouterr().out)


def test_plan_and_node_share_the_control_set_that_turns_away_from_a_wall(capsys, tmp_path: Path) -> None:
    from ntuhr_planning.planner_node import PARAMETERS, config_from

    node = config_from({k: v[0] for k, v in PARAMETERS.items()})
    assert node.rrt.controls == control_set("robot")
    p = tmp_path / "wall.map"
    p.write_text(WALL_MAP)
    code, out = _plan(capsys, p)
    assert code == 0 and out["success"]
    assert _plan(capsys, p, "--turn-in-place")[0] == 0  # the old switch: the same set
    code, out = _plan(capsys, p, "--controls", "report")
    assert code == 1 and not out["success"]
    assert main(["plan", "--map", str(p), "--resolution", "0.05", "--start", "0.83,1.0,0", "--goal", "0.3,1.0,0",
                 "--controls", "report", "--turn-in-place"]) == 2
    assert "contradicts" in capsys.readouterr().err


def test_plan_with_the_report_footstep_generator(capsys, tmp_path: Path) -> None:
    p = tmp_path / "open.map"
    p.write_text("\n".join(["type octile", "height 20", "width 40", "map"] + ["." * 40] * 20) + "\n")
    steps = {}
    for mode in ("adapted", "report"):
        code = main(["plan", "--map", str(p), "--resolution", "0.05", "--start", "0.3,0.5,0", "--goal", "1.5,0.5,0",
                     "--footsteps", mode, "--json"])
        assert code == 0
        steps[mode] = len(json.loads(capsys.readouterr().out)["footsteps"])
    # ten 0.12 m strides: 0.08 + 0.04 each (report) or two equal 0.06 (adapted), then the
    # trailing foot: 21 footsteps both (before the adapted generator allowed for the float
    # error of 0.12 / 0.06, it cut some strides into three 4 cm steps: 26)
    assert steps == {"adapted": 21, "report": 21}
