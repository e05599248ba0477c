"""The simulated senses against the simulator's truth, and the estimator walking on them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_description.estimation import pose_error
from ntuhr_description.sensors import SensorConfig, SimSensors
from ntuhr_description.sim_cli import walk_in_sim
from ntuhr_description.walker import SimWalker, WorldSpec, build_simulation
from ntuhr_description.walking import WalkingController, scripted_footsteps

pytestmark = pytest.mark.unit


@pytest.fixture()
def standing():
    sim = build_simulation(WorldSpec(sim_kwargs={"solver_iterations": 30}))
    ctrl = WalkingController(sim.model)
    walker = SimWalker(sim, ctrl, feedback="open_loop")
    sim.step(300)
    yield sim, walker
    sim.close()


def test_standing_robot_feels_gravity_and_its_weight(standing):
    sim, walker = standing
    sensors = SimSensors(sim, SensorConfig.ideal())
    for _ in range(5):
        walker.tick()
        r = sensors.read()
    R = sim.link_pose("torso")[:3, :3]
    assert r.imu.linear_acceleration == pytest.approx(R.T @ [0, 0, 9.81], abs=0.02)
    assert np.abs(r.imu.angular_velocity).max() < 0.01
    total = sum(w.force[2] for w in r.wrenches.values())
    assert total == pytest.approx(sim.total_mass() * 9.81, rel=0.02)
    lateral = sum(w.force[:2] for w in r.wrenches.values())
    assert np.abs(lateral).max() < 0.05 * total  # the floor's friction forces cancel
    assert r.q == pytest.approx(sim.joint_state()[0], abs=1e-12)


def test_noise_bias_and_quantisation_are_seeded_and_configurable(standing):
    sim, _ = standing
    cfg = SensorConfig(encoder_counts_per_rev=4096, seed=7)
    a, b = SimSensors(sim, cfg), SimSensors(sim, cfg)
    ra, rb = a.read(), b.read()
    assert np.array_equal(ra.q, rb.q) and np.array_equal(a.gyro_bias, b.gyro_bias)
    lsb = 2 * math.pi / 4096
    assert np.allclose(ra.q / lsb, np.round(ra.q / lsb), atol=1e-9)
    assert np.abs(ra.q - sim.joint_state()[0]).max() <= lsb / 2 + 1e-12
    other = SimSensors(sim, SensorConfig(seed=8))
    assert not np.array_equal(other.gyro_bias, a.gyro_bias)


@pytest.mark.parametrize("kw, match", [
    ({"gyro_noise_rad_s": -0.1}, "gyro_noise_rad_s"), ({"force_noise_n": math.nan}, "force_noise_n"),
    ({"encoder_counts_per_rev": -1}, "encoder_counts_per_rev"), ({"imu_link": ""}, "imu_link"),
])
def test_sensor_config_checks_itself(kw, match):
    with pytest.raises(ValueError, match=match):
        SensorConfig(**kw)


@pytest.mark.slow
def test_walking_on_the_estimate_lands_the_feet_and_keeps_the_odometry():
    """Eight steps closed on the estimator (noisy, biased sensors): the feet land within 3 mm
    of the plan (scored against the simulator's truth) and the odometry stays within 1 % of
    the distance walked."""
    sim = build_simulation(WorldSpec(sim_kwargs={"solver_iterations": 30}))
    try:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl, feedback="estimated", sensors=SensorConfig(seed=3))
        sim.step(200)
        report = walk_in_sim(walker, scripted_footsteps(ctrl.feet, 8, length_m=0.06))
        assert not report.fell
        assert np.mean(report.landing_errors_m) < 0.003
        pos, yaw = pose_error(walker.estimate.base_pose, sim.base_pose())
        walked = abs(sim.base_pose()[0, 3])
        assert walked > 0.3
        assert pos < 0.01 * walked
        assert abs(math.degrees(yaw)) < 2.0 * walked
    finally:
        sim.close()
