"""ZMP preview control, walking pattern and footstep feasibility (ntuhr_description.gait)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_common.types import Footstep
from ntuhr_description.errors import InfeasibleFootstep, WalkingError
from ntuhr_description.feet import FootstepLimits, sole_corners, soles_gap
from ntuhr_description.gait import (
    DOUBLE_SUPPORT,
    LEFT_SUPPORT,
    RIGHT_SUPPORT,
    GaitConfig,
    PreviewConfig,
    PreviewState,
    build_pattern,
    cart_table_zmp,
    check_footsteps,
    preview_gains,
    run_preview,
)

pytestmark = pytest.mark.unit

FEET0 = {"left": Footstep("left", 0.0, 0.04, 0.0), "right": Footstep("right", 0.0, -0.04, 0.0)}


def straight(n: int, length: float = 0.06, width: float = 0.08) -> list[Footstep]:
    steps = []
    for i in range(n):
        side = "left" if i % 2 == 0 else "right"
        steps.append(Footstep(side, length * (i + 1), width / 2 if side == "left" else -width / 2, 0.0))
    return steps


def arc(n: int, turn: float, length: float = 0.06, width: float = 0.08) -> list[Footstep]:
    """Footsteps along a circular path: the path advances ``length`` and turns ``turn``
    per step; each sole sits width/2 beside the path."""
    steps, x, y, yaw = [], 0.0, 0.0, 0.0
    for i in range(n):
        x += length * math.cos(yaw + turn / 2)
        y += length * math.sin(yaw + turn / 2)
        yaw += turn
        side = "left" if i % 2 == 0 else "right"
        off = width / 2 if side == "left" else -width / 2
        steps.append(Footstep(side, x - off * math.sin(yaw), y + off * math.cos(yaw), yaw))
    return steps


# ----------------------------------------------------------------------------- preview


def test_preview_tracks_a_walking_zmp_reference():
    cfg = PreviewConfig()
    pattern = build_pattern(FEET0, straight(20), GaitConfig())
    result = run_preview(pattern.zmp_ref, PreviewState.at_rest(0.0, 0.0), cfg)
    # The ZMP of the resulting CoM (cart-table model, recomputed here from the CoM state).
    zmp = cart_table_zmp(result.com[:, 0], result.com[:, 2], cfg.com_height_m)
    np.testing.assert_allclose(zmp, result.zmp, atol=1e-12)
    err = np.linalg.norm(zmp - pattern.zmp_ref, axis=1)
    assert err.max() < 0.007  # under the sole's half width (30 mm) by far
    assert np.sqrt(np.mean(err**2)) < 0.002
    # During single support the ZMP stays on the stance sole (10 x 6 cm).
    for code, side in ((LEFT_SUPPORT, "left"), (RIGHT_SUPPORT, "right")):
        idx = pattern.support == code
        foot = pattern.feet[side][idx]
        assert np.all(np.abs(zmp[idx, 0] - foot[:, 0]) < 0.05)
        assert np.all(np.abs(zmp[idx, 1] - foot[:, 1]) < 0.03)
    # The CoM comes to rest between the last two feet.
    last = pattern.steps[-2:]
    middle = np.array([(last[0].x + last[1].x) / 2, (last[0].y + last[1].y) / 2])
    np.testing.assert_allclose(result.final.com[0], middle, atol=2e-3)
    assert np.all(np.abs(result.final.com[1]) < 0.01)


def test_preview_consistent_with_cart_table_dynamics():
    """Integrating the CoM acceleration reproduces the CoM positions (a consistent state)."""
    cfg = PreviewConfig()
    pattern = build_pattern(FEET0, straight(4), GaitConfig())
    r = run_preview(pattern.zmp_ref, PreviewState.at_rest(0.0, 0.0), cfg)
    vel = np.gradient(r.com[:, 0], cfg.dt_s, axis=0)
    np.testing.assert_allclose(vel[1:-1], r.com[1:-1, 1], atol=2e-3)


def test_standing_away_from_the_origin_is_an_equilibrium():
    cfg = PreviewConfig()
    ref = np.tile([1.5, -2.0], (400, 1))
    r = run_preview(ref, PreviewState.at_rest(1.5, -2.0), cfg)
    np.testing.assert_allclose(r.com[:, 0], ref, atol=1e-9)


def test_resuming_from_a_cut_state_continues_the_same_trajectory():
    cfg = PreviewConfig()
    pattern = build_pattern(FEET0, straight(6), GaitConfig())
    full = run_preview(pattern.zmp_ref, PreviewState.at_rest(0.0, 0.0), cfg)
    k = pattern.safe_ticks[3]
    rest = run_preview(pattern.zmp_ref[k:], full.state_at(k), cfg)
    np.testing.assert_allclose(rest.com, full.com[k:], atol=1e-12)


def test_preview_gains_decay_over_the_horizon():
    gains = preview_gains(PreviewConfig())
    assert gains.gd.shape == (240,)
    assert abs(gains.gd[-2]) < 0.01 * np.abs(gains.gd).max()


@pytest.mark.parametrize(
    ("ref", "match"),
    [
        (np.zeros((10, 3)), r"\(N, 2\)"),
        (np.zeros((0, 2)), r"\(N, 2\)"),
        (np.full((10, 2), np.nan), "not finite"),
    ],
)
def test_run_preview_rejects_bad_references(ref, match):
    with pytest.raises(ValueError, match=match):
        run_preview(ref, PreviewState.at_rest(0.0, 0.0), PreviewConfig())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt_s": 0.0}, "dt_s"),
        ({"com_height_m": -0.2}, "com_height_m"),
        ({"r": float("nan")}, "r = nan"),
        ({"horizon_s": 0.005}, "horizon_s"),
    ],
)
def test_preview_config_validates(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PreviewConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"double_support_ratio": 0.0}, "double_support_ratio"),
        ({"step_period_s": 0.01}, "single-support ticks"),
        ({"swing_height_m": 0.3}, "swing_height_m"),
        ({"settle_s": -1.0}, "settle_s"),
    ],
)
def test_gait_config_validates(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GaitConfig(**kwargs)


# ----------------------------------------------------------------------------- pattern


def test_pattern_lands_every_foot_on_its_footstep_and_keeps_the_stance_foot_still():
    cfg = GaitConfig()
    steps = arc(8, 0.15)
    pattern = build_pattern(FEET0, steps, cfg)
    for step, tick in zip(steps, pattern.landing_ticks, strict=True):
        pose = pattern.feet[step.side][tick]
        np.testing.assert_allclose(pose[[0, 1]], [step.x, step.y], atol=1e-12)
        assert pose[2] == pytest.approx(0.0, abs=1e-12)
        assert math.remainder(pose[3] - step.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    for side, code in (("left", LEFT_SUPPORT), ("right", RIGHT_SUPPORT)):
        feet = pattern.feet[side]
        down = (pattern.support == code) | (pattern.support == DOUBLE_SUPPORT)
        assert np.all(feet[down, 2] == 0.0)
        # a foot on the floor does not slide: consecutive down samples are equal
        both = down[1:] & down[:-1]
        assert np.all(np.abs(np.diff(feet[:, :2], axis=0)[both]) < 1e-12)
    assert max(pattern.feet["left"][:, 2].max(), pattern.feet["right"][:, 2].max()) == pytest.approx(
        cfg.swing_height_m, rel=1e-3
    )
    # a safe point has both feet down
    for tick in pattern.safe_ticks[:-1]:
        assert pattern.support[tick] == DOUBLE_SUPPORT


def test_pattern_timing_matches_the_config():
    cfg = GaitConfig(step_period_s=0.4, double_support_ratio=0.2)
    pattern = build_pattern(FEET0, straight(5), cfg)
    ticks = np.diff(pattern.landing_ticks)
    assert np.all(ticks == round(0.4 / cfg.dt_s))
    single = np.count_nonzero(pattern.support != DOUBLE_SUPPORT)
    assert single == 5 * round(0.32 / cfg.dt_s)


@pytest.mark.parametrize("from_rest", [True, False])
def test_each_tick_knows_its_phase(from_rest):
    # the phase (a step's double support, or its swing) of every tick, as the controller
    # asks for it each tick, equals a search of the whole pattern
    pattern = build_pattern(FEET0, arc(5, 0.1), GaitConfig(), from_rest=from_rest)
    for k in range(pattern.n_ticks):
        ds = pattern.support == DOUBLE_SUPPORT
        same = np.flatnonzero((pattern.step_index == pattern.step_index[k]) & (ds == ds[k]))
        assert pattern.phase(k) == (same[0], len(same))
        assert np.all(np.diff(same) == 1)  # one run


def test_empty_plan_only_settles():
    pattern = build_pattern(FEET0, [], GaitConfig())
    assert np.all(pattern.support == DOUBLE_SUPPORT)
    np.testing.assert_allclose(pattern.zmp_ref[-1], [0.0, 0.0])


# ----------------------------------------------------------------------------- feasibility


@pytest.mark.parametrize(
    ("steps", "match"),
    [
        ([Footstep("left", 0.2, 0.04, 0.0)], r"footstep 0 .*200 mm forward .*beyond the legs' reach"),
        ([Footstep("left", -0.1, 0.04, 0.0)], r"backward .*beyond the legs' reach"),
        ([Footstep("left", 0.0, 0.25, 0.0)], r"beside the stance foot, beyond the legs' reach"),
        ([Footstep("left", 0.06, 0.04, 0.6)], r"turns 0.60 rad .*sharper than the 0.35 rad limit"),
        ([Footstep("left", 0.06, -0.08, 0.0)], r"crosses over the stance foot"),
        ([Footstep("right", 0.0, 0.0, 0.0)], r"side step to the left must be led by the left foot"),
        ([Footstep("left", 0.0, 0.0, 0.0)], r"side step to the right must be led by the right foot"),
        (
            [Footstep("left", 0.06, 0.04, 0.0), Footstep("left", 0.12, 0.04, 0.0)],
            r"footstep 1 .*two left steps in a row",
        ),
        # 65 mm beside the stance foot, but toed in by 0.35 rad: the soles' corners collide
        ([Footstep("left", 0.0, 0.025, -0.35)], r"the soles overlap by .* at landing"),
    ],
)
def test_infeasible_footsteps_are_rejected_with_the_reason(steps, match):
    with pytest.raises(InfeasibleFootstep, match=match):
        check_footsteps(FEET0, steps)


def test_swing_path_through_the_stance_foot_is_rejected():
    # The right foot, standing in front-left, swings to behind-right: its straight path
    # sweeps through the left sole although both ends are clear of it.
    feet0 = {"left": Footstep("left", 0.0, 0.04, 0.0), "right": Footstep("right", 0.11, 0.03, 0.0)}
    with pytest.raises(InfeasibleFootstep, match=r"overlap by .* during the swing"):
        check_footsteps(feet0, [Footstep("right", -0.11, -0.03, 0.0)],
                        FootstepLimits(max_backward_m=0.2))


def test_overlapping_start_stance_is_rejected():
    feet0 = {"left": Footstep("left", 0.0, 0.02, 0.0), "right": Footstep("right", 0.0, -0.02, 0.0)}
    with pytest.raises(InfeasibleFootstep, match="start stance"):
        check_footsteps(feet0, straight(2))


def test_infeasible_footstep_is_a_walking_error():
    assert issubclass(InfeasibleFootstep, WalkingError)


def test_the_target_plans_are_feasible():
    check_footsteps(FEET0, straight(20))
    check_footsteps(FEET0, arc(20, 0.15))
    side = []
    for i in range(10):  # side steps to the left, led by the left foot
        side.append(Footstep("left", 0.0, 0.04 + 0.03 * (i + 1), 0.0))
        side.append(Footstep("right", 0.0, -0.04 + 0.03 * (i + 1), 0.0))
    check_footsteps(FEET0, side)


@settings(max_examples=40, deadline=None)
@given(
    length=st.floats(0.0, 0.1),
    turn=st.floats(-0.3, 0.3),
    n=st.integers(1, 12),
)
def test_arcs_within_the_limits_are_feasible_and_keep_the_soles_apart(length, turn, n):
    steps = arc(n, turn, length=length, width=0.09)
    check_footsteps(FEET0, steps)
    pattern = build_pattern(FEET0, steps, GaitConfig())
    gaps = [
        soles_gap(*sole_corners([pattern.feet["left"][k, [0, 1, 3]], pattern.feet["right"][k, [0, 1, 3]]]))
        for k in range(0, pattern.n_ticks, 5)
    ]
    assert min(gaps) > 0.0
