"""Walking controller: plans, IK along the plan, re-anchoring, replacement (ntuhr_description.walking)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import Footstep
from ntuhr_description.errors import InfeasibleFootstep
from ntuhr_description.feet import FootstepLimits
from ntuhr_description.gait import DOUBLE_SUPPORT
from ntuhr_description.robot_model import ntuhr2, pose_xyz_rpy
from ntuhr_description.walking import WalkingConfig, WalkingController, reanchor, scripted_footsteps

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def model():
    return ntuhr2()


@pytest.fixture
def ctrl(model):
    return WalkingController(model)


def test_plan_targets_reproduce_feet_and_com_by_forward_kinematics(model, ctrl):
    plan = ctrl.plan(scripted_footsteps(ctrl.feet, 4, length_m=0.06, turn_rad=0.1))
    assert np.all(np.isfinite(plan.leg_targets))
    idx = [model.index[n] for n in ctrl.leg_joints]
    lower, upper = model.lower[idx], model.upper[idx]
    assert np.all(plan.leg_targets >= lower - 1e-9) and np.all(plan.leg_targets <= upper + 1e-9)
    for k in range(0, plan.n_ticks, 37):
        q = model.q_vector(ctrl.full_posture(plan.leg_targets[k]))
        base = pose_xyz_rpy(*plan.pelvis[k, :3], 0.0, 0.0, plan.pelvis[k, 3])
        soles = model.sole_poses(q, base)
        for side in ("left", "right"):
            x, y, z, yaw = plan.pattern.feet[side][k]
            np.testing.assert_allclose(soles[side][:3, 3], [x, y, z], atol=1e-9)
            assert math.atan2(soles[side][1, 0], soles[side][0, 0]) == pytest.approx(
                math.remainder(yaw, 2 * math.pi), abs=1e-9)
        # whole-body CoM on the preview servo's CoM reference
        com = model.center_of_mass(q, base)
        np.testing.assert_allclose(com[:2], plan.com_ref[k], atol=1e-4)


def test_batch_leg_ik_equals_the_models_leg_ik(model):
    from ntuhr_description.walking import _rot_z_batch, leg_ik_batch

    rng = np.random.default_rng(7)
    n = 100
    yaw = rng.uniform(-0.6, 0.6, n)
    for side, y0 in (("left", 0.04), ("right", -0.04)):
        p = np.column_stack([rng.uniform(-0.06, 0.06, n), y0 + rng.uniform(-0.03, 0.03, n),
                             rng.uniform(-0.245, -0.2, n)])
        R = _rot_z_batch(yaw)
        q, _ = leg_ik_batch(model, side, R, p)
        for i in range(n):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R[i], p[i]
            np.testing.assert_allclose(q[i], model.leg_ik(side, T, check_limits=False), atol=1e-12)


def test_joint_targets_are_continuous(ctrl):
    plan = ctrl.plan(scripted_footsteps(ctrl.feet, 6, length_m=0.06))
    jumps = np.abs(np.diff(np.vstack([ctrl.standing_targets(), plan.leg_targets]), axis=0))
    assert jumps.max() < 0.03  # rad per 5 ms tick: 6 rad/s is the servos' limit


def test_walk_runs_the_plan_to_its_end_and_stands_on_the_last_footsteps(ctrl):
    steps = scripted_footsteps(ctrl.feet, 3, length_m=0.05)
    plan = ctrl.walk(steps)
    assert ctrl.walking
    for _ in range(plan.n_ticks):
        ctrl.step()
    assert not ctrl.walking
    assert ctrl.feet["left"].x == pytest.approx(steps[-1].x if steps[-1].side == "left" else steps[-2].x)
    np.testing.assert_allclose(ctrl.step(), plan.leg_targets[-1])


def test_infeasible_plan_is_rejected_before_anything_moves(ctrl):
    before = ctrl.standing_targets()
    bad = [*scripted_footsteps(ctrl.feet, 0), Footstep("left", 0.2, 0.04, 0.0)]
    with pytest.raises(InfeasibleFootstep, match=r"footstep 0 .*beyond the legs' reach"):
        ctrl.walk(bad)
    assert not ctrl.walking
    np.testing.assert_allclose(ctrl.step(), before)


def test_reach_is_checked_by_leg_ik_along_the_whole_plan(model):
    # Loose footstep limits let a 0.18 m step through the geometric checks; the IK along
    # the plan still refuses it, naming the step.
    ctrl = WalkingController(model, config=WalkingConfig(limits=FootstepLimits(max_forward_m=0.3)))
    bad = [*scripted_footsteps(ctrl.feet, 0), Footstep("left", 0.18, 0.04, 0.0)]
    with pytest.raises(InfeasibleFootstep, match=r"footstep 0 \(left.*beyond the legs' reach at t = .*out of reach"):
        ctrl.plan(bad)


def test_plan_is_reanchored_onto_the_stance(ctrl):
    feet = ctrl.feet
    plan = scripted_footsteps(feet, 2, length_m=0.06)
    shifted = [Footstep(s.side, s.x + 0.02, s.y - 0.01, s.yaw) for s in plan]
    steps, offset = reanchor(shifted, feet, tolerance_m=0.05, tolerance_rad=0.3)
    np.testing.assert_allclose(offset, [-0.02, 0.01, 0.0], atol=1e-12)
    for a, b in zip(steps, plan[2:], strict=True):
        assert (a.side, a.x, a.y) == (b.side, pytest.approx(b.x), pytest.approx(b.y))


def test_plan_far_from_the_robot_is_rejected_with_the_reason(ctrl):
    far = [Footstep(s.side, s.x + 0.5, s.y, s.yaw) for s in scripted_footsteps(ctrl.feet, 2)]
    with pytest.raises(InfeasibleFootstep, match=r"first pair lies 0.5.. m .*plan again from the current pose"):
        ctrl.plan(far)


def test_plan_without_stance_pair_is_walked_in_map(ctrl):
    steps = scripted_footsteps(ctrl.feet, 3, length_m=0.06)[2:]  # as ntuhr_planning generates them
    plan = ctrl.plan(steps)
    assert plan.anchor_offset is None
    assert plan.steps == tuple(steps)


def test_new_plan_replaces_the_rest_at_a_safe_point(ctrl):
    first = ctrl.walk(scripted_footsteps(ctrl.feet, 8, length_m=0.06))
    targets = [ctrl.step() for _ in range(200)]
    # re-plan from where the feet will be at the switch point: turn instead
    switch, stance = ctrl.next_switch()
    k = switch - first.start_tick
    second = ctrl.plan(scripted_footsteps(stance, 4, length_m=0.04, turn_rad=0.2))
    assert second.start_tick == switch
    assert second.anchor_offset is not None and np.allclose(second.anchor_offset, 0.0)
    assert first.pattern.support[k] == DOUBLE_SUPPORT
    assert k in first.pattern.safe_ticks
    assert ctrl.execute(second)
    while ctrl.tick < second.end_tick:
        targets.append(ctrl.step())
    jumps = np.abs(np.diff(np.array(targets), axis=0))
    assert jumps.max() < 0.03  # continuous through the switch
    final = ctrl.feet
    assert final["left"].yaw == pytest.approx(0.8, abs=1e-9)


def test_a_stale_plan_is_not_executed(ctrl):
    ctrl.walk(scripted_footsteps(ctrl.feet, 4))
    plan = ctrl.plan(scripted_footsteps(ctrl.next_switch()[1], 0))
    while ctrl.tick <= plan.start_tick:
        ctrl.step()
    assert not ctrl.execute(plan)


def test_stop_brings_the_feet_together_at_the_next_safe_point(ctrl):
    ctrl.walk(scripted_footsteps(ctrl.feet, 10, length_m=0.06))
    for _ in range(300):
        ctrl.step()
    plan = ctrl.stop()
    assert plan is not None
    assert len(plan.steps) <= 1
    while ctrl.walking:
        ctrl.step()
    feet = ctrl.feet
    assert feet["left"].x == pytest.approx(feet["right"].x, abs=1e-9)
    assert feet["left"].x < 0.6


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"stance_width_m": 0.02}, "stance_width_m"),
        ({"com_iterations": 0}, "com_iterations"),
        ({"pelvis_drop_m": float("nan")}, "pelvis_drop_m"),
        ({"r": 0.0}, "r = 0"),
    ],
)
def test_walking_config_validates(kwargs, match):
    with pytest.raises(ValueError, match=match):
        WalkingConfig(**kwargs)


def test_upper_body_may_not_name_leg_joints(model):
    with pytest.raises(ValueError, match="owns the legs"):
        WalkingController(model, upper_body={"l_knee": 0.3})


def test_scripted_side_steps_lead_with_the_foot_of_travel(ctrl):
    plan = scripted_footsteps(ctrl.feet, 4, length_m=0.0, side_m=-0.03)
    assert [s.side for s in plan[2:]] == ["right", "left", "right", "left", "right"]
    ctrl.plan(plan)  # feasible


# ----------------------------------------------------------------------------- in PyBullet


@pytest.fixture(scope="module")
def sim_walk_report():
    from ntuhr_description.sim_cli import walk_in_sim
    from ntuhr_description.walker import SimWalker, WorldSpec, build_simulation

    sim = build_simulation(WorldSpec(sim_kwargs={"solver_iterations": 30}))
    try:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl)
        sim.step(100)
        plan = scripted_footsteps(ctrl.feet, 3, length_m=0.06, turn_rad=0.1)
        return walk_in_sim(walker, plan, settle_s=0.1), plan
    finally:
        sim.close()


def test_short_walk_in_the_simulation_does_not_fall_and_lands_on_the_plan(sim_walk_report):
    report, plan = sim_walk_report
    assert not report.fell
    assert report.steps == len(plan) - 2
    assert len(report.landing_errors_m) == report.steps
    assert max(report.landing_errors_m) < 0.005  # 5 mm
    assert report.final_error_m < 0.005


def test_cli_walks_a_footsteps_file_and_reports_json(tmp_path, capsys):
    import json

    from ntuhr_bringup.cli import main

    stance = {"left": Footstep("left", 0.5, 0.54, 0.0), "right": Footstep("right", 0.5, 0.46, 0.0)}
    steps = scripted_footsteps(stance, 2, length_m=0.05)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({"footsteps": [s.to_dict() for s in steps]}))
    assert main(["sim", "walk", "--footsteps", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["fell"] is False
    assert set(out["landing_error_mm"]) == {"mean", "max"}
    assert out["landing_error_mm"]["max"] < 5.0
    assert out["final_error_m"] < 0.005 and out["rtf"] > 0
    # the physics-only reference of the same run: the ticks alone are never slower than the walk
    assert out["rtf_physics"] >= out["rtf"] > 0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("not json", "is not JSON"),
        ('{"steps": []}', "holds no footstep list"),
        ('[{"side": "middle", "x": 0, "y": 0}]', "footstep 0 .* is not"),
    ],
)
def test_cli_rejects_bad_footsteps_files(tmp_path, text, match):
    from ntuhr_bringup.cli import CliError
    from ntuhr_description.sim_cli import load_footsteps

    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(CliError, match=match):
        load_footsteps(path)


def test_cli_stands_at_the_start_of_a_planner_plan(tmp_path):
    import json

    from ntuhr_description.sim_cli import _start_stance, load_footsteps

    # the `ntuhr plan --json` form: footsteps after the start, the path from the start
    start = {"left": Footstep("left", 1.0, 2.04, 0.0), "right": Footstep("right", 1.0, 1.96, 0.0)}
    steps = scripted_footsteps(start, 3)[2:]
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({"path": [[1.0, 2.0, 0.0], [1.2, 2.0, 0.0]],
                                "footsteps": [s.to_dict() for s in steps]}))
    loaded, pose = load_footsteps(path)
    assert loaded == steps and pose == (1.0, 2.0, 0.0)
    stance = _start_stance(loaded, 0.08, pose)
    assert stance["left"].y == pytest.approx(2.04) and stance["right"].x == pytest.approx(1.0)


def test_cli_refuses_an_infeasible_plan_with_the_reason(tmp_path, capsys):
    import json

    from ntuhr_bringup.cli import main

    stance = scripted_footsteps({"left": Footstep("left", 0.0, 0.04, 0.0),
                                 "right": Footstep("right", 0.0, -0.04, 0.0)}, 0)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps([s.to_dict() for s in [*stance, Footstep("left", 0.3, 0.04, 0.0)]]))
    assert main(["sim", "walk", "--footsteps", str(path), "--json"]) == 2
    assert "beyond the legs' reach" in capsys.readouterr().err


def test_plan_made_while_walking_joins_at_the_matching_pair(ctrl):
    # The robot stands where the plan's 2nd pair is: the plan is joined there, not replayed.
    feet = ctrl.feet
    plan = scripted_footsteps(feet, 4, length_m=0.06)
    earlier = [Footstep(s.side, s.x - 0.06, s.y, s.yaw) for s in plan[:1]] + plan
    steps, offset = reanchor(earlier, feet, tolerance_m=0.05, tolerance_rad=0.3)
    assert offset is not None and np.allclose(offset, 0.0)
    assert steps == plan[2:]


def test_a_stale_stance_pair_is_refused_not_walked_back_to(ctrl):
    feet = ctrl.feet
    stale = [Footstep(s.side, s.x - 0.5, s.y, s.yaw) for s in scripted_footsteps(feet, 3)]
    with pytest.raises(InfeasibleFootstep, match=r"first pair lies 0.500 m .*plan again"):
        ctrl.plan(stale)


def test_stereo_worker_renders_what_the_simulation_sees():
    # The render processes rebuild the same world (same seed, same order) and mirror the
    # robot: their pair equals the physics process's own rendering of the same instant.
    from ntuhr_description.render import StereoWorker
    from ntuhr_description.walker import WorldSpec, build_simulation

    spec = WorldSpec(seed=3)
    sim = build_simulation(spec)
    stereo = StereoWorker(spec, processes=2)
    try:
        sim.reset_pose(0.1, -0.2, 0.4)
        sim.step(50)
        left, right = sim.render_stereo()
        assert stereo.request(sim.time_s, sim.base_pose(), sim.joint_state()[0])
        assert not stereo.request(sim.time_s, sim.base_pose(), sim.joint_state()[0])  # busy
        out = stereo.poll(timeout_s=30.0)
        assert out is not None
        stamp, wl, wr = out
        assert stamp == sim.time_s
        assert np.mean(np.abs(wl.astype(int) - left.astype(int))) < 0.5
        assert np.mean(np.abs(wr.astype(int) - right.astype(int))) < 0.5
        assert not np.array_equal(wl, wr)  # two viewpoints
    finally:
        stereo.close()
        sim.close()


def test_closed_loop_with_perfect_feet_reproduces_the_plan_across_yaw_pi(model):
    # Soles measured exactly where the plan puts them (yaws wrapped to [-pi, pi), as a
    # simulator reports them): the closed loop must give the plan's own joint targets, also
    # while the heading crosses +-pi.
    feet = {"left": Footstep("left", -0.04 * math.sin(3.0), 0.04 * math.cos(3.0), 3.0),
            "right": Footstep("right", 0.04 * math.sin(3.0), -0.04 * math.cos(3.0), 3.0)}
    ctrl = WalkingController(model, feet)
    plan = ctrl.walk(scripted_footsteps(feet, 6, length_m=0.04, turn_rad=0.15))
    assert plan.pattern.feet["left"][:, 3].max() > math.pi > plan.pattern.feet["left"][0, 3]  # crosses pi
    worst = 0.0
    for k in range(plan.n_ticks):
        f = {s: plan.pattern.feet[s][k] for s in ("left", "right")}
        measured = {s: (f[s][0], f[s][1], math.remainder(f[s][3], 2 * math.pi)) for s in f}
        worst = max(worst, float(np.abs(ctrl.step(measured) - plan.leg_targets[k]).max()))
    assert worst < 1e-6


def test_standing_still_the_robot_stays_where_it_stands():
    """No creep: 30 s of standing (the node's 30 solver iterations) leave the pelvis within
    1 mm and 0.005 rad of where it stood (without friction anchors on the soles it turned
    0.19 rad in 40 s)."""
    from ntuhr_description.walker import CONTROL_DT_S, SimWalker, WorldSpec, build_simulation

    sim = build_simulation(WorldSpec(sim_kwargs={"solver_iterations": 30}))
    try:
        walker = SimWalker(sim, WalkingController(sim.model))
        sim.step(100)
        T0 = sim.base_pose()
        for _ in range(int(round(30.0 / CONTROL_DT_S))):
            walker.tick()
        T = sim.base_pose()
    finally:
        sim.close()
    turned = math.atan2(T[1, 0], T[0, 0]) - math.atan2(T0[1, 0], T0[0, 0])
    assert abs(turned) < 0.005
    assert np.linalg.norm(T[:2, 3] - T0[:2, 3]) < 0.001
