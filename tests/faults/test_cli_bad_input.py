"""Bad input to ``ntuhr``: exit 2 and one line, exit 1 when the job fails midway, never a
traceback, never a hang or a busy loop."""

from __future__ import annotations

import argparse
import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_bringup import argtypes
from ntuhr_bringup.cli import main

pytestmark = [pytest.mark.faults, pytest.mark.unit]


def _run(capsys, argv: list[str]) -> tuple[int, list[str]]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return code, [ln for ln in err.splitlines() if ln.strip()]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["plan", "--map", "m.map", "--start", "0,0,0", "--goal", "1,1,0", "--seed", "-1"], "--seed: seed -1 must be"),
        (["plan", "--map", "m.map", "--start", "0,0,0", "--goal", "1,1,0", "--time-limit", "nan"], "--time-limit nan must be a positive"),
        (["faces", "eval", "--identities", "x", "--seed", "-1"], "--seed: seed -1 must be"),
        (["faces", "train", "--seed", "1.5"], "--seed: '1.5' is not an integer"),
        (["faces", "eval", "--identities", "x", "--margin", "nan"], "--margin: nan must be a number >= 0"),
        (["goal", "1", "1", "--timeout", "nan"], "--timeout: nan must be a positive number"),
        (["goal", "inf", "1"], "inf must be a finite number"),
        (["bag", "record", "-o", "b", "/odom", "--duration", "0"], "--duration: 0 must be a positive number"),
        (["bag", "record", "-o", "b", "/odom", "--duration", "nan"], "--duration: nan must be"),
        (["bag", "record", "-o", "b", "/odom", "--duration", "-3"], "--duration: -3 must be"),
        (["bag", "record", "-o", "b", "/odom", "--max-messages", "0"], "--max-messages: 0 must be a positive integer"),
        (["bag", "play", "b", "--rate", "inf"], "--rate: inf must be a positive number"),
        (["bringup", "--duration", "nan"], "--duration: nan must be"),
        (["bringup", "--foxglove-port", "70000"], "port 70000 must lie in 1..65535"),
        (["sim", "walk", "--period", "0"], "--period: 0 must be a positive number"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(capsys, argv, match):
    code, err = _run(capsys, argv)
    assert code == 2 and len(err) == 1 and match in err[0], err


def _small_bag(path, n=200):
    from ntuhr_bringup.bags import BagWriter

    with BagWriter(path, flush_period_s=3600) as w:
        for i in range(n):
            w.write("/a", "std_msgs/msg/String", 1000 + i * 1000,
                    b"\x00\x01\x00\x00" + (4).to_bytes(4, "little") + b"abc\x00" + b"x" * 100)
            if i == n // 2:
                w.flush()


def test_bag_commands_on_bad_bags_exit_with_one_line(capsys, tmp_path, domain_id, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    bag = tmp_path / "bag"
    _small_bag(bag)
    # absent topics: refused at once, even with --loop (it used to spin forever)
    t0 = time.monotonic()
    code, err = _run(capsys, ["bag", "play", str(bag), "--topics", "/absent", "--loop"])
    assert code == 2 and len(err) == 1 and "/absent not in" in err[0] and time.monotonic() - t0 < 10, err
    # an unwritable output folder
    (tmp_path / "file").write_text("")
    code, err = _run(capsys, ["bag", "record", "-o", str(tmp_path / "file" / "bag"), "/odom"])
    assert code == 2 and err[-1].startswith("ntuhr bag: error: cannot create the bag"), err
    # a bag without metadata.yaml points at `ntuhr bag recover`
    (bag / "metadata.yaml").rename(tmp_path / "meta")
    code, err = _run(capsys, ["bag", "info", str(bag)])
    assert code == 2 and len(err) == 1 and f"ntuhr bag recover {bag}" in err[0], err
    (tmp_path / "meta").rename(bag / "metadata.yaml")
    # a corrupt chunk met while playing: the job fails (exit 1) with one line
    raw = bytearray((bag / "bag.mcap").read_bytes())
    raw[60:80] = b"\xff" * 20
    (bag / "bag.mcap").write_bytes(bytes(raw))
    code, err = _run(capsys, ["bag", "play", str(bag), "--rate", "100"])
    assert code == 1 and err[-1].startswith("ntuhr bag: error:") and "cannot be read further" in err[-1], err


@settings(max_examples=200, deadline=None, derandomize=True)
@given(text=st.one_of(st.text(max_size=12), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                      st.integers(min_value=-(2**70), max_value=2**70).map(str)))
def test_argument_types_accept_what_they_promise_or_say_why(text):
    for kind, ok in [
        (argtypes.finite_float, math.isfinite),
        (argtypes.positive_float, lambda v: math.isfinite(v) and v > 0),
        (argtypes.non_negative_float, lambda v: math.isfinite(v) and v >= 0),
        (argtypes.positive_int, lambda v: v > 0),
        (argtypes.non_negative_int, lambda v: v >= 0),
        (argtypes.seed, lambda v: 0 <= v < 2**64),
        (argtypes.port, lambda v: 1 <= v <= 65535),
    ]:
        try:
            v = kind(text)
        except argparse.ArgumentTypeError as exc:
            assert str(exc)
        else:
            assert ok(v), (kind.__name__, text, v)
