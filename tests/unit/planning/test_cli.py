"""``ntuhr plan``: JSON fields, exit codes 0/1/2, --plot, --scen."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ntuhr_bringup.cli import main

pytestmark = pytest.mark.unit

MAP = "\n".join(["type octile", "height 20", "width 30", "map"] + ["." * 30] * 8 + ["." * 10 + "@" * 10 + "." * 10] * 4 + ["." * 30] * 8) + "\n"


@pytest.fixture
def map_file(tmp_path: Path) -> Path:
    p = tmp_path / "small.map"
    p.write_text(MAP)
    return p


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["plan", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_plan(capsys, map_file: Path, tmp_path: Path) -> None:
    png = tmp_path / "plot.png"
    code, out, _ = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--start", "0.5,0.5,0",
                       "--goal", "2.5,1.5,1.57", "--json", "--seed", "3", "--plot", str(png))
    assert code == 0
    d = json.loads(out)
    assert set(d) == {"success", "planning_time_s", "metric", "tree_size", "path_length_m", "path", "footsteps", "error",
                      "map_preprocessing_s"}
    assert d["success"] is True and d["error"] is None and d["metric"] == "nf" and d["tree_size"] >= 2
    assert d["path"][0][:2] == pytest.approx([0.5, 0.5]) and d["path"][-1] == pytest.approx([2.5, 1.5, 1.57])
    a, b = d["footsteps"][-2:]
    assert {a["side"], b["side"]} == {"left", "right"}
    assert ((a["x"] + b["x"]) / 2, (a["y"] + b["y"]) / 2) == pytest.approx((2.5, 1.5), abs=1e-4)
    sides = [f["side"] for f in d["footsteps"]]
    assert all(x != y for x, y in zip(sides, sides[1:], strict=False))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same seed gives the same plan
    code, out2, _ = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--start", "0.5,0.5,0",
                        "--goal", "2.5,1.5,1.57", "--json", "--seed", "3")
    assert json.loads(out2)["path"] == d["path"]


def test_human_readable_output(capsys, map_file: Path) -> None:
    code, out, _ = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--start", "0.5,0.5,0", "--goal", "2.5,1.5,0",
                       "--metric", "l2")
    assert code == 0 and out.startswith("plan found in") and "(l2)" in out


def test_no_path_exits_1(capsys, tmp_path: Path) -> None:
    p = tmp_path / "split.map"
    p.write_text("\n".join(["type octile", "height 10", "width 20", "map"] + ["." * 9 + "@" + "." * 10] * 10) + "\n")
    code, out, _ = run(capsys, "--map", str(p), "--resolution", "0.1", "--start", "0.4,0.5,0", "--goal", "1.5,0.5,0", "--json")
    d = json.loads(out)
    assert code == 1 and d["success"] is False and "not reachable" in d["error"] and d["footsteps"] == []


def test_goal_outside_exits_2(capsys, map_file: Path) -> None:
    code, out, _ = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--start", "0.5,0.5,0", "--goal", "9,9,0", "--json")
    assert code == 2 and "lies outside the 30x20 map" in json.loads(out)["error"]
    code, _, err = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--start", "0.5,0.5,0", "--goal", "1.5,1.0,0")
    assert code == 2 and "lies in an obstacle" in err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--map", "{map}", "--start", "0.5,0.5,0"], "--start and --goal are required"),
        (["--map", "{tmp}/nope.map", "--start", "0,0,0", "--goal", "1,1,0"], "cannot read"),
        (["--map", "{map}", "--start", "0.5,0.5,0", "--goal", "1,1,0", "--time-limit", "0"], "--time-limit 0.0 must be a positive"),
        (["--map", "{map}", "--start", "0.5,0.5,0", "--goal", "1,1,0", "--footprint-radius", "0.05"], "smaller than the soles' reach"),
        (["--map", "{map}", "--resolution", "-1", "--start", "0,0,0", "--goal", "1,1,0"], "resolution -1.0 must be a positive"),
        (["--map", "{map}", "--start", "0,0,0", "--goal", "1,1,0", "--goal-bias", "2"], r"goal_bias 2.0 must lie in \[0, 1\]"),
    ],
)
def test_bad_input_exits_2(capsys, map_file: Path, tmp_path: Path, argv: list[str], match: str) -> None:
    import re

    argv = [a.format(map=map_file, tmp=tmp_path) for a in argv]
    code, _, err = run(capsys, *argv)
    assert code == 2 and re.search(match, err), err


def test_malformed_pose_is_an_argparse_error(capsys, map_file: Path) -> None:
    with pytest.raises(SystemExit) as info:
        main(["plan", "--map", str(map_file), "--start", "1,2", "--goal", "1,1,0"])
    assert info.value.code == 2
    assert "is not X,Y,YAW" in capsys.readouterr().err


def test_scenarios(capsys, map_file: Path, tmp_path: Path) -> None:
    scen = tmp_path / "small.map.scen"
    lines = ["version 1", "0\tsmall.map\t30\t20\t2\t2\t27\t17\t31.0", "1\tsmall.map\t30\t20\t27\t2\t2\t17\t31.0",
             "1\tsmall.map\t30\t20\t0\t0\t5\t5\t7.07"]
    scen.write_text("\n".join(lines) + "\n")
    code, out, _ = run(capsys, "--map", str(map_file), "--resolution", "0.1", "--scen", str(scen), "--json")
    d = json.loads(out)
    s = d["summary"]
    assert s["scenarios"] == 3 and s["infeasible_for_footprint"] == 1  # (0, 0) is a corner: closer than 0.12 m to the border
    assert code == 0 and s["success_rate"] == 1.0
    ok = [r for r in d["results"] if r["success"]]
    assert all(r["length_ratio"] >= 1.0 - 2 * math.sqrt(2) * 0.1 / r["optimal_length_m"] for r in ok)


def test_scenario_map_mismatch(capsys, map_file: Path, tmp_path: Path) -> None:
    scen = tmp_path / "other.scen"
    scen.write_text("version 1\n0\tx.map\t64\t64\t1\t1\t2\t2\t1.0\n")
    code, _, err = run(capsys, "--map", str(map_file), "--scen", str(scen))
    assert code == 2 and "is for a 64x64 map" in err
