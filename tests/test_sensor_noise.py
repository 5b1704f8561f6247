"""Sensor noise as data: declared in packets and datasets, used by the matcher, estimated."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from codec import DecodeError, decode, encode, smallest_packet_size
from nope import geomatch, noise_estimate
from nope import geometry_kernels as kernels
from nope.dataset import Dataset, DatasetError
from nope.graph import ObservationGraph
from nope.noise_estimate import NoiseEstimator, residual_samples, robust_sigma
from nope.pose import quaternion_from_yaw, quaternion_to_matrix
from nope.sensor_noise import SensorNoise
from v2x.pairs import generate
from v2x.world import DatasetConfig, World, WorldConfig
from v2x.world.config import ConfigError
from v2x.world.sensor_profiles import sensor_profiles


def graph_with(noise: SensorNoise | None, n: int = 12, seed: int = 0) -> ObservationGraph:
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, 32))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    positions = np.column_stack([rng.uniform(5, 70, n), rng.uniform(-30, 30, n), np.zeros(n)])
    return ObservationGraph(positions, features, np.arange(n), np.full(n, 0.8), noise=noise)


# --- the codec ------------------------------------------------------------------------------


@pytest.mark.parametrize("budget", [None, 250])
def test_declared_noise_round_trips_through_the_codec(budget):
    declared = SensorNoise(0.1, 0.45)
    data = encode(graph_with(declared), budget=budget)
    received = decode(data).graph.noise
    assert received == SensorNoise(float(np.float16(0.1)), float(np.float16(0.45)))
    assert decode(encode(graph_with(None), budget=budget)).graph.noise is None
    if budget is not None:
        assert len(data) <= budget and decode(data).dropped  # the record stays, nodes go


def test_the_noise_record_counts_in_the_smallest_packet():
    assert smallest_packet_size(32, noise=True) == smallest_packet_size(32) + 12
    with pytest.raises(ValueError):
        encode(graph_with(SensorNoise(0.1, 0.3)), budget=smallest_packet_size(32) + 11)


def _with_noise_record(packet: bytes, record: bytes) -> bytes:
    """The packet with its (last) noise record replaced, CRC fixed."""
    body = packet[:-8] + record
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize(
    "values, reason",
    [((float("nan"), 0.3), "depth_rel_sigma"), ((0.05, 20.0), "bearing_sigma_deg"),
     ((0.0, 0.3), "depth_rel_sigma"), ((-0.1, 0.3), "depth_rel_sigma")],
)  # fmt: skip
def test_decoder_rejects_an_impossible_declaration(values, reason):
    packet = encode(graph_with(SensorNoise(0.05, 0.3)))
    with pytest.raises(DecodeError, match=reason):
        decode(_with_noise_record(packet, struct.pack("<ee", *values)))
    assert decode(_with_noise_record(packet, struct.pack("<ee", 0.2, 2.0))).graph.noise


def test_encoder_refuses_a_declaration_a_decoder_would_refuse():
    with pytest.raises(ValueError, match="depth_rel_sigma"):
        encode(graph_with(SensorNoise(1.5, 0.3)))


# --- the matcher ------------------------------------------------------------------------------


def test_the_inlier_test_follows_the_declared_covariance():
    """One match off along the teammate's viewing ray by 15 % of its range: an inlier when
    the teammate declares 10 %, an outlier when it declares 2 %."""
    rng = np.random.default_rng(3)
    k = 10
    ranges, bearings = rng.uniform(20, 60, k), rng.uniform(-0.6, 0.6, k)
    ego = np.column_stack([ranges * np.cos(bearings), ranges * np.sin(bearings), np.zeros(k)])
    mate = ego.copy()  # the teammate at the ego's pose: identity
    mate[0] *= 1.15  # off along its ray (both sensors sit at the origin)
    probs = np.eye(k) * 0.9
    ego_noise = SensorNoise(0.02, 0.3)
    wide = geomatch.geometric_matches(ego, mate, probs, noise=(ego_noise, SensorNoise(0.10, 0.3)))
    narrow = geomatch.geometric_matches(ego, mate, probs, noise=(ego_noise, SensorNoise(0.02, 0.3)))
    assert wide.overlap and narrow.overlap
    assert [0, 0] in wide.matches.tolist()
    assert [0, 0] not in narrow.matches.tolist()
    assert len(narrow.matches) == k - 1  # the other nine are exact either way


# --- the world and datasets ---------------------------------------------------------------------


def test_randomized_sensors_differ_per_vehicle_within_their_ranges():
    config = WorldConfig()
    config.sensor_randomization.enabled = True
    profiles = sensor_profiles(config, seed=4)
    depth = np.array([p.depth_rel_sigma for p in profiles])
    assert len(set(depth.tolist())) == len(profiles) == config.connected_vehicles
    assert depth.min() >= 0.02 and depth.max() <= 0.15
    assert all(0 <= p.extra_miss <= 0.2 and 0 <= p.false_positives_per_frame <= 3 for p in profiles)
    assert sensor_profiles(config, seed=4) == profiles  # seeded
    assert len(set(sensor_profiles(WorldConfig(), seed=4))) == 1  # off: one sensor for all


def test_each_vehicle_errs_as_its_sensor_says_and_declares_it():
    config = WorldConfig(connected_vehicles=6)
    config.sensor_randomization.enabled = True
    world = World(config, seed=2)
    world.step(20)
    for vehicle, profile in enumerate(world.sensors):
        errors = []
        for _ in range(6):
            found = world.observe(vehicle)
            true = np.linalg.norm(found.true_positions - [0, 0, world.camera.mount_height], axis=1)
            seen = np.linalg.norm(found.graph.positions - [0, 0, world.camera.mount_height], axis=1)
            errors.append((seen / true - 1)[found.object_ids >= 0])
            world.step(3)
        measured = np.std(np.concatenate(errors))
        assert measured == pytest.approx(profile.depth_rel_sigma, rel=0.3)
        assert found.graph.noise == profile.noise


def test_a_wrong_specification_or_none_is_declared_as_configured():
    wrong = World(WorldConfig(depth_rel_sigma=0.10, declared_depth_rel_sigma=0.05), seed=1)
    assert wrong.observe(0).graph.noise == SensorNoise(0.05, 0.3)
    silent = World(WorldConfig(declare_noise=False), seed=1)
    assert silent.observe(0).graph.noise is None


@pytest.mark.parametrize(
    "world, message",
    [({"declared_depth_rel_sigma": 2.0}, "declared_depth_rel_sigma"),
     ({"sensor_randomization": {"depth_rel_sigma_min": 0.2}}, "depth_rel_sigma_max"),
     ({"sensor_randomization": {"extra_miss_max": 1.5}}, "extra_miss_max")],
)  # fmt: skip
def test_bad_sensor_settings_are_named(world, message):
    with pytest.raises(ConfigError, match=message):
        DatasetConfig.from_dict({"world": world})


def test_datasets_keep_each_views_declared_noise(tmp_path):
    config = DatasetConfig()
    config.world.sensor_randomization.enabled = True
    config.sampling.pairs_per_town = 40
    path = generate(config, tmp_path / "d", pairs=40, seed=5)
    dataset = Dataset(path, "train")
    shard = dataset.shard(0)
    vehicles = shard.arrays["view_vehicle"]
    world = World(config.world, seed=0)  # the same draw rule; towns have their own seeds
    declared = {shard.noise(v) for v in range(shard.num_views)}
    assert len(declared) == len(set(vehicles.tolist())) > 1  # one sensor per vehicle
    assert all(n is not None and n.problem() is None for n in declared)
    pair = dataset[0]
    assert pair.ego.noise is not None and pair.mate.noise is not None
    del world
    # a shard that says something impossible is refused by name
    arrays = dict(shard.arrays)
    arrays["view_noise"] = arrays["view_noise"].copy()
    arrays["view_noise"][0] = (3.0, 0.3)
    np.savez(path / dataset.shard_entries[0]["file"], **arrays)
    with pytest.raises(DatasetError, match="view 0: declared noise depth_rel_sigma"):
        Dataset(path, "train").shard(0)


# --- the estimate -------------------------------------------------------------------------------


def _noisy(points: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """The world's error model: range by a share, azimuth and elevation by an angle."""
    r = np.linalg.norm(points, axis=1)
    azimuth = np.arctan2(points[:, 1], points[:, 0]) + rng.normal(0, 1, len(r)) * np.radians(
        noise.bearing_sigma_deg
    )
    elevation = np.arcsin(points[:, 2] / r) + rng.normal(0, 1, len(r)) * np.radians(
        noise.bearing_sigma_deg
    )
    r = r * (1 + rng.normal(0, noise.depth_rel_sigma, len(r)))
    return np.column_stack(
        [r * np.cos(elevation) * np.cos(azimuth), r * np.cos(elevation) * np.sin(azimuth),
         r * np.sin(elevation)]
    )  # fmt: skip


def _pairs(truth: SensorNoise, count: int, seed: int):
    """Synthetic verified matches: (ego points, mate points, mate pose) with the ego's sensor
    at 5 % / 0.3 deg and the teammate's at `truth`."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yaw, t = rng.uniform(-2, 2), np.array([*rng.uniform(-30, 30, 2), 0.0])
        pose = np.concatenate([t, quaternion_from_yaw(yaw)])
        k = 15
        ranges, bearings = rng.uniform(10, 70, k), rng.uniform(-0.7, 0.7, k)
        mate = np.column_stack(
            [ranges * np.cos(bearings), ranges * np.sin(bearings), rng.uniform(-1, 2, k)]
        )
        ego = mate @ quaternion_to_matrix(pose[3:]).T + t
        yield _noisy(ego, SensorNoise(0.05, 0.3), rng), _noisy(mate, truth, rng), pose


@pytest.mark.parametrize("truth", [SensorNoise(0.10, 0.3), SensorNoise(0.03, 1.0)])
def test_the_estimate_converges_on_residuals_of_a_known_scale(truth):
    estimator = NoiseEstimator({"window": 2000})
    for ego, mate, pose in _pairs(truth, 100, seed=7):
        estimator.add(residual_samples(ego, mate, pose, SensorNoise(0.05, 0.3)))
    found = estimator.estimate()
    assert found.depth_rel_sigma == pytest.approx(truth.depth_rel_sigma, rel=0.12)
    # the bearing is the less observable: the held-out fits' own yaw error adds to it
    assert found.bearing_sigma_deg == pytest.approx(truth.bearing_sigma_deg, rel=0.35)


def test_look_alikes_move_the_estimate_little():
    """A fifth of gross outliers (look-alikes) moves the median-based sigma by under 35 %
    (to the 62.5 % quantile of the rest), where the root mean square grows five-fold."""
    rng = np.random.default_rng(1)
    squared = rng.normal(0, 2.0, 1000) ** 2  # sigma 2 at scale 1
    squared[:200] = rng.uniform(100, 1000, 200)
    found = robust_sigma(squared, np.zeros(1000), np.ones(1000), (1e-3, 100.0))
    assert 2.0 < found < 2.7
    assert np.sqrt(squared.mean()) > 10


def test_a_declaration_is_kept_while_the_estimate_agrees_and_replaced_when_it_does_not():
    estimator = NoiseEstimator()
    declared = SensorNoise(0.05, 0.3)
    for ego, mate, pose in _pairs(SensorNoise(0.10, 0.3), 19, seed=2):
        estimator.add(residual_samples(ego, mate, pose, SensorNoise(0.05, 0.3)))
    assert estimator.effective(declared) is declared  # too few samples yet (285)
    for ego, mate, pose in _pairs(SensorNoise(0.10, 0.3), 21, seed=3):
        estimator.add(residual_samples(ego, mate, pose, SensorNoise(0.05, 0.3)))
    assumed = estimator.effective(declared)
    assert assumed.depth_rel_sigma > 0.08 and assumed.bearing_sigma_deg == 0.3
    honest = NoiseEstimator()
    for ego, mate, pose in _pairs(SensorNoise(0.05, 0.3), 40, seed=3):
        honest.add(residual_samples(ego, mate, pose, SensorNoise(0.05, 0.3)))
    assert honest.effective(declared) is declared
    nothing = honest.effective(None)  # nothing declared: the estimated depth error
    assert nothing.depth_rel_sigma == honest.estimate().depth_rel_sigma
    assert nothing.bearing_sigma_deg == 0.3  # and the matcher's default bearing error


def test_pairs_of_too_few_matches_give_no_samples():
    estimator = NoiseEstimator()
    for k in (0, 1, 3):
        ego, mate, pose = next(_pairs(SensorNoise(0.05, 0.3), 1, seed=k))
        estimator.add(residual_samples(ego[:k], mate[:k], pose, SensorNoise(0.05, 0.3)))
    assert estimator.num_samples == 0
    ego, mate, pose = next(_pairs(SensorNoise(0.05, 0.3), 1, seed=4))
    estimator.add(residual_samples(ego[:4], mate[:4], pose, SensorNoise(0.05, 0.3)))
    assert estimator.num_samples == 4


def test_warm_compiles_every_kernel_signature_an_estimate_needs():
    """An ego calls warm() before real time: its first verified pair then compiles nothing."""

    def signatures() -> dict[str, set]:
        jitted = {n: f for n, f in vars(kernels).items() if hasattr(f, "signatures")}
        return {name: set(f.signatures) for name, f in jitted.items()}

    noise_estimate.warm()
    compiled = signatures()
    assert compiled["refit_planar"]
    ego, mate, pose = next(_pairs(SensorNoise(0.10, 0.3), 1, seed=3))
    residual_samples(ego.astype(np.float32), mate.astype(np.float32), pose, SensorNoise(0.05, 0.3))
    assert signatures() == compiled
