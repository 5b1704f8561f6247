"""The connected vehicles' wheel-speed and gyro odometry (v2x.world.odometry, docs/world.md).

- the noise model has its documented statistics: distance error as a share of distance,
  the white distance noise growing with distance, heading drift from the gyro's bias and
  noise;
- the covariance is consistent with the actual errors: the mean NEES over many runs is
  within chi-square bounds of 3, on the world's own trajectories (turns included);
- every copy of a world gives bit-identical odometry, whatever was queried before, and
  the odometry leaves the world's observations untouched;
- standing still and driving straight give the poses and covariances they must.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from nope.odometry import Odometry, between, wrap_angle
from v2x.world import ConfigError, DatasetConfig, World, WorldConfig
from v2x.world.odometry import Odometers, OdometryConfig

ROOT = Path(__file__).resolve().parent.parent
DT = 0.1  # the world's 10 Hz
DEFAULTS = OdometryConfig()
BIAS_SIGMA = math.radians(DEFAULTS.gyro_bias_sigma_deg_s)  # rad/s
GYRO_DENSITY = math.radians(DEFAULTS.gyro_noise_deg_s_per_sqrt_hz)  # rad/s/sqrt(Hz)
# The sample standard deviation of n normals is within this relative tolerance of the true
# one with probability better than 1 - 1e-4 for n >= 2000 (its relative error is about
# 1 / sqrt(2 n) = 1.6 % at n = 2000, and 6 % is 3.8 of those).
SIGMA_TOLERANCE = 0.06


def straight_run(
    config: OdometryConfig, vehicles: int, steps: int, speed: float, seed: int = 0
) -> Odometers:
    """`vehicles` odometers driving along +x at `speed` m/s from the origin."""
    odometers = Odometers(
        config, seed, np.arange(vehicles), DT, np.zeros((vehicles, 2)), np.zeros(vehicles)
    )
    for k in range(1, steps + 1):
        xy = np.zeros((vehicles, 2))
        xy[:, 0] = speed * DT * k
        odometers.advance(xy, np.zeros(vehicles))
    return odometers


def relative_std_error(samples: np.ndarray, expected_sigma: float) -> float:
    return abs(float(np.std(samples)) / expected_sigma - 1)


# --- (1) the noise model has its documented statistics ------------------------------------


def test_distance_error_share_matches_the_configured_sigmas():
    vehicles, steps, speed = 3000, 400, 10.0  # 400 m in 40 s
    distance = speed * DT * steps
    run = straight_run(DEFAULTS, vehicles, steps, speed)
    share = (run.poses[:, 0] - distance) / distance
    expected = math.sqrt(
        DEFAULTS.wheel_scale_sigma**2 + DEFAULTS.wheel_noise_m_per_sqrt_m**2 / distance
    )
    assert relative_std_error(share, expected) < SIGMA_TOLERANCE
    assert abs(np.mean(share)) < 4 * expected / math.sqrt(vehicles)  # unbiased
    # the per-vehicle constants are drawn with the configured sigmas
    assert relative_std_error(run.errors.wheel_scale, DEFAULTS.wheel_scale_sigma) < SIGMA_TOLERANCE
    assert relative_std_error(run.errors.gyro_bias, BIAS_SIGMA) < SIGMA_TOLERANCE


def test_white_distance_noise_variance_grows_with_distance():
    config = dataclasses.replace(DEFAULTS, wheel_scale_sigma=0.0, wheel_noise_m_per_sqrt_m=0.05)
    for steps in (20, 320):  # 20 m and 320 m
        distance = 10.0 * DT * steps
        run = straight_run(config, 3000, steps, 10.0, seed=1)
        expected = config.wheel_noise_m_per_sqrt_m * math.sqrt(distance)
        assert relative_std_error(run.poses[:, 0] - distance, expected) < SIGMA_TOLERANCE


def test_heading_drift_rate_matches_the_gyro_bias_and_noise():
    vehicles, steps = 3000, 300  # 30 s
    duration = DT * steps
    run = straight_run(DEFAULTS, vehicles, steps, 12.0, seed=2)
    drift_rate = run.poses[:, 2] / duration  # rad/s; the true heading stays 0
    expected = math.sqrt(BIAS_SIGMA**2 + GYRO_DENSITY**2 / duration)
    assert relative_std_error(drift_rate, expected) < SIGMA_TOLERANCE
    # with the bias known, what is left is the white noise's random walk
    residual = run.poses[:, 2] - run.errors.gyro_bias * duration
    assert relative_std_error(residual, GYRO_DENSITY * math.sqrt(duration)) < SIGMA_TOLERANCE


# --- (2) the covariance is consistent with the errors --------------------------------------


def mean_nees_bounds(runs: int, probability: float = 0.999) -> tuple[float, float]:
    """Where the mean of `runs` independent chi-square(3) values falls with `probability`."""
    tail = (1 - probability) / 2
    return chi2.ppf(tail, 3 * runs) / runs, chi2.ppf(1 - tail, 3 * runs) / runs


def nees(estimate: np.ndarray, covariance: np.ndarray, truth: np.ndarray) -> float:
    error = estimate - truth
    error[2] = wrap_angle(error[2])
    return float(error @ np.linalg.solve(covariance, error))


@pytest.fixture(scope="module")
def world_trajectories() -> tuple[np.ndarray, np.ndarray]:
    """True poses of the default world's 24 connected vehicles over 30 s (with turns)."""
    world = World(seed=1)
    xy, yaw = [], []
    for _ in range(301):
        positions, headings = world.traffic.poses(world.num_connected)
        xy.append(positions)
        yaw.append(headings)
        world.step()
    return np.array(xy), np.array(yaw)


def test_covariance_is_consistent_on_the_worlds_trajectories(world_trajectories):
    xy, yaw = world_trajectories
    assert np.ptp(yaw, axis=0).max() > 1.0  # the vehicles do turn
    repeats = 20  # independent noise on every trajectory: 480 runs
    runs = np.arange(xy.shape[1] * repeats)
    trajectory = runs % xy.shape[1]
    odometers = Odometers(DEFAULTS, 3, runs, DT, xy[0, trajectory], yaw[0, trajectory])
    low, high = mean_nees_bounds(len(runs))
    for step in range(1, xy.shape[0]):
        odometers.advance(xy[step, trajectory], yaw[step, trajectory])
        if step not in (10, 100, 300):
            continue
        values = []
        for run, k in enumerate(trajectory):
            start = np.array([*xy[0, k], yaw[0, k]])
            truth = between(start, np.array([*xy[step, k], yaw[step, k]]))
            values.append(nees(odometers.poses[run].copy(), odometers.covariance(run), truth))
        assert low < np.mean(values) < high, f"mean NEES {np.mean(values):.2f} at step {step}"


def test_world_odometry_is_consistent_with_the_worlds_ground_truth():
    steps, values = 150, []
    for seed in range(4):  # 96 vehicles
        world = World(seed=seed)
        starts = [
            np.array([*world.vehicle_state(v)[0], world.vehicle_state(v)[1]]) for v in range(24)
        ]
        world.step(steps)
        for v in range(world.num_connected):
            xy, yaw = world.vehicle_state(v)
            reading = world.odometry(v)
            assert (reading.reference_step, reading.step) == (0, steps)
            truth = between(starts[v], np.array([*xy, yaw]))
            values.append(nees(reading.pose.copy(), reading.covariance, truth))
    low, high = mean_nees_bounds(len(values))
    assert low < np.mean(values) < high


# --- (3) determinism -----------------------------------------------------------------------


def test_every_copy_of_the_world_gives_the_same_odometry_whatever_it_queried():
    first, second = World(seed=7), World(seed=7)
    first.step(5)
    for v in (3, 0, 11):  # another copy queries others, in another order, and observes
        first.odometry(v)
    first.observe(3)
    first.step(20)
    second.step(25)
    for v in (11, 23, 0):
        a, b = first.odometry(v), second.odometry(v)
        assert (a.reference_step, a.step) == (b.reference_step, b.step) == (0, 25)
        assert np.array_equal(a.pose, b.pose)
        assert np.array_equal(a.covariance, b.covariance)
    assert not np.array_equal(first.odometry(0).pose, first.odometry(1).pose)


def test_noise_is_seeded_by_world_seed_and_vehicle_only():
    def trajectory(k: int) -> tuple[np.ndarray, np.ndarray]:
        return np.array([[k * 1.2, 0.1 * k]]), np.array([0.01 * k])

    def run(seed: int, vehicles: list[int]) -> np.ndarray:
        xy, yaw = trajectory(0)
        odometers = Odometers(
            DEFAULTS,
            seed,
            np.array(vehicles),
            DT,
            xy.repeat(len(vehicles), 0),
            yaw.repeat(len(vehicles)),
        )
        for k in range(1, 300):  # past one block of pre-drawn noise
            xy, yaw = trajectory(k)
            odometers.advance(xy.repeat(len(vehicles), 0), yaw.repeat(len(vehicles)))
        return odometers.poses

    alone = run(4, [5])[0]
    among_others = run(4, [2, 5, 9])[1]
    assert np.array_equal(alone, among_others)  # vehicle 5's noise, whoever else is stepped
    assert not np.array_equal(alone, run(5, [5])[0])  # another world seed, other noise


def test_odometry_leaves_the_worlds_observations_untouched():
    plain = World(seed=2)
    other = dataclasses.replace(DEFAULTS, reference_step=3, gyro_bias_sigma_deg_s=0.5)
    changed = World(dataclasses.replace(WorldConfig(), odometry=other), seed=2)
    plain.step(12)
    changed.step(12)
    for v in (0, 4):
        a, b = plain.observe(v), changed.observe(v)
        assert np.array_equal(a.object_ids, b.object_ids)
        assert np.array_equal(a.graph.positions, b.graph.positions)
        assert np.array_equal(a.graph.features, b.graph.features)


# --- (4) standing still, driving straight, the reference step --------------------------------


def test_a_vehicle_standing_still_only_drifts_in_heading():
    vehicles, steps = 500, 200
    odometers = Odometers(
        DEFAULTS, 0, np.arange(vehicles), DT, np.ones((vehicles, 2)), np.ones(vehicles)
    )
    for _ in range(steps):
        odometers.advance(np.ones((vehicles, 2)), np.ones(vehicles))
    duration = DT * steps
    assert np.array_equal(odometers.poses[:, :2], np.zeros((vehicles, 2)))  # wheels read 0
    assert np.all(np.abs(odometers.poses[:, 2]) > 0)  # the gyro drifts
    covariance = odometers.covariance(0)
    assert np.array_equal(covariance[:2], np.zeros((2, 3)))
    expected_yaw_variance = (BIAS_SIGMA * duration) ** 2 + GYRO_DENSITY**2 * duration
    assert covariance[2, 2] == pytest.approx(expected_yaw_variance, rel=1e-9)


def test_straight_driving_covariance_follows_the_model():
    steps, speed = 200, 12.0
    run = straight_run(DEFAULTS, 200, steps, speed, seed=3)
    distance, duration = speed * DT * steps, DT * steps
    assert np.abs(run.poses[:, 0] / distance - 1).max() < 5 * DEFAULTS.wheel_scale_sigma
    covariance = run.covariance(0)
    measured = run.poses[0, 0]
    along = (
        DEFAULTS.wheel_scale_sigma**2 * measured**2
        + DEFAULTS.wheel_noise_m_per_sqrt_m**2 * measured
    )
    assert covariance[0, 0] == pytest.approx(along, rel=1e-3)
    # a heading error bends the path: across-track variance grows faster than along-track
    # for long enough; from the bias alone it is (speed sigma_b t^2 / 2)^2
    assert covariance[1, 1] >= (speed * BIAS_SIGMA * duration**2 / 2) ** 2
    assert covariance[1, 2] > 0  # y error and yaw error go together
    assert np.all(np.linalg.eigvalsh(covariance) > 0)


def test_the_odometry_starts_as_the_identity_at_its_reference_step():
    world = World(seed=0)
    start = world.odometry(2)
    assert start == Odometry(0, 0, start.pose, start.covariance)
    assert np.array_equal(start.pose, np.zeros(3))
    assert np.array_equal(start.covariance, np.zeros((3, 3)))

    later = dataclasses.replace(
        WorldConfig(), odometry=dataclasses.replace(DEFAULTS, reference_step=5)
    )
    world = World(later, seed=0)
    world.step(4)
    with pytest.raises(ValueError, match="reference step 5"):
        world.odometry(0)
    world.step()
    assert np.array_equal(world.odometry(0).pose, np.zeros(3))
    world.step()
    reading = world.odometry(0)
    assert (reading.reference_step, reading.step) == (5, 6)
    assert reading.pose[0] > 0.5  # about a step of 0.8 to 1.4 m ahead
    with pytest.raises(IndexError):
        world.odometry(world.num_connected)


# --- configuration ----------------------------------------------------------------------------


def test_odometry_configuration_is_loaded_and_validated():
    config = DatasetConfig.from_dict({"world": {"odometry": {"gyro_bias_sigma_deg_s": 0.05}}})
    assert config.world.odometry.gyro_bias_sigma_deg_s == 0.05
    assert config.world.odometry.wheel_scale_sigma == DEFAULTS.wheel_scale_sigma
    assert DatasetConfig.from_dict(config.to_dict()) == config  # as meta.json stores it
    with pytest.raises(ConfigError, match=r"'world\.odometry\.gyro_bias'.*gyro_bias_sigma_deg_s"):
        DatasetConfig.from_dict({"world": {"odometry": {"gyro_bias": 0.05}}})
    with pytest.raises(ConfigError, match="'world.odometry' must be an object"):
        DatasetConfig.from_dict({"world": {"odometry": 0.01}})
    with pytest.raises(ConfigError, match="odometry.wheel_scale_sigma"):
        DatasetConfig.from_dict({"world": {"odometry": {"wheel_scale_sigma": -0.01}}})


def test_example_and_readme_list_every_odometry_key():
    names = {f.name for f in dataclasses.fields(OdometryConfig)}
    example = json.loads((ROOT / "examples" / "world.json").read_text())
    assert set(example["world"]["odometry"]) == names
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`odometry\.([a-z0-9_]+)`", section))
    assert names <= named, f"README's configuration table does not name {sorted(names - named)}"
