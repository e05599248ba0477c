"""The state node's checkpoint: the estimator's state round-trips exactly through an
atomically written file, and only a checkpoint of the same run, recent in sim time, is used."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from ntuhr_description import checkpoint
from ntuhr_description.estimation import StateEstimator
from ntuhr_description.robot_model import load_model
from ntuhr_description.walking import WalkingController, scripted_footsteps
from tests.unit.description.test_estimation import _start, _synthetic_walk

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def walk():
    model = load_model("ntuhr2")
    ctrl = WalkingController(model)
    plan = ctrl.plan(scripted_footsteps(ctrl.feet, 6, length_m=0.06, turn_rad=0.1))
    return model, ctrl, _synthetic_walk(model, ctrl, plan, np.random.default_rng(3), gyro_bias=(0.002, -0.001, 0.003),
                                        gyro_noise=0.002)


def test_a_restored_estimator_continues_exactly_where_the_checkpoint_stood(walk, tmp_path):
    model, ctrl, samples = walk
    one = StateEstimator(model, start=_start(ctrl))
    half = len(samples) // 2
    for t, gyro, accel, q, forces, _ in samples[:half]:
        one.update(t, gyro, accel, q, forces)
    path = tmp_path / checkpoint.FILE_NAME
    checkpoint.write(path, int(samples[half - 1][0] * 1e9 + 1e9), one.state())
    ns, state = checkpoint.read(path)
    assert ns == int(samples[half - 1][0] * 1e9 + 1e9)
    two = StateEstimator(model, start=(5.0, 5.0, 1.0))  # started elsewhere: the checkpoint decides
    two.restore(state)
    assert two.stance_switches == one.stance_switches > 0
    for t, gyro, accel, q, forces, _ in samples[half:]:
        a, b = one.update(t, gyro, accel, q, forces), two.update(t, gyro, accel, q, forces)
        np.testing.assert_array_equal(a.base_pose, b.base_pose)
        np.testing.assert_array_equal(a.gyro_bias, b.gyro_bias)
    assert [p.name for p in tmp_path.iterdir()] == [checkpoint.FILE_NAME]  # no temporary file left


def test_a_malformed_state_is_refused_and_leaves_the_estimator_as_it_was(walk):
    model, ctrl, samples = walk
    est = StateEstimator(model, start=_start(ctrl))
    for t, gyro, accel, q, forces, _ in samples[:300]:
        est.update(t, gyro, accel, q, forces)
    before = est.state()
    for change, match in ((("model", "ntuhr1"), "model"), (("base", [[1.0]]), "base"),
                          (("bias", [0.0, float("nan"), 0.0]), "bias"), (("stance", "middle"), "stance"),
                          (("held", {}), "held sole"), (("t", "soon"), "time")):
        bad = dict(before, **{change[0]: change[1]})
        with pytest.raises(ValueError, match=match):
            est.restore(bad)
        assert est.state() == before


def test_only_a_checkpoint_of_the_same_run_and_recent_is_usable():
    assert checkpoint.usable(20_000_000_000, 23_000_000_000, 30.0) is None
    assert "another simulation run" in checkpoint.usable(20_000_000_000, 1_000_000_000, 30.0)
    assert "old" in checkpoint.usable(20_000_000_000, 60_000_000_000, 30.0)
    with pytest.raises(ValueError):
        checkpoint.usable(0, 0, float("nan"))


def test_unreadable_checkpoints_say_why(tmp_path):
    path = tmp_path / checkpoint.FILE_NAME
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.read(path)
    for text in ("{", json.dumps({"version": 99}), json.dumps({"version": checkpoint.VERSION, "sim_time_ns": -1,
                                                                "estimator": {}})):
        path.write_text(text)
        with pytest.raises(checkpoint.CheckpointError):
            checkpoint.read(path)
    with pytest.raises(ValueError, match="sim time"):
        checkpoint.write(path, -5, {})


def test_a_writer_that_fails_leaves_the_old_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / checkpoint.FILE_NAME
    checkpoint.write(path, 1, {"a": 1})

    def broken(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken)
    with pytest.raises(OSError):
        checkpoint.write(path, 2, {"a": 2})
    assert checkpoint.read(path) == (1, {"a": 1})
    assert [p.name for p in tmp_path.iterdir()] == [checkpoint.FILE_NAME]
