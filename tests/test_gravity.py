"""Gravity-aligned pose: terrain, each vehicle's declared up, and the levelled solver."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest

from codec import DecodeError, decode, encode
from nope import geomatch
from nope.geometry import rotation_error_deg, translation_error
from nope.graph import ObservationGraph
from nope.gravity import levelling, unlevel_pose, up_problem
from nope.pose import matrix_to_quaternion, quaternion_from_yaw, quaternion_to_matrix
from v2x.world import World, WorldConfig


def tilted(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_levelling_takes_up_to_z_by_the_smallest_rotation():
    up = tilted(2.0, -3.0, 0.0).T @ [0, 0, 1]
    level = levelling(up)
    np.testing.assert_allclose(level @ up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(level.T @ level, np.eye(3), atol=1e-12)
    angle = math.degrees(math.acos((np.trace(level) - 1) / 2))
    assert angle == pytest.approx(math.degrees(math.acos(up[2])), abs=1e-9)
    assert up_problem(up) is None and up_problem(np.array([0.6, 0, 0.8])) is not None


def _scene(seed: int):
    """A mate frame tilted against the ego's, 12 objects both see (no noise): the ego's and
    mate's points, both frames' up vectors and the true mate pose."""
    rng = np.random.default_rng(seed)
    ego_rotation = tilted(*rng.uniform(-3, 3, 2), 0.0)  # the ego's axes in the world
    mate_rotation = tilted(*rng.uniform(-3, 3, 2), 35.0)
    mate_origin = np.array([18.0, -6.0, 0.8])
    world = np.column_stack(
        [rng.uniform(10, 60, 12), rng.uniform(-20, 20, 12), rng.uniform(0, 3, 12)]
    )
    ego = world @ ego_rotation  # R^T p
    mate = (world - mate_origin) @ mate_rotation
    relative = ego_rotation.T @ mate_rotation
    pose = np.concatenate([ego_rotation.T @ mate_origin, matrix_to_quaternion(relative)])
    ups = ego_rotation.T @ [0, 0, 1], mate_rotation.T @ [0, 0, 1]
    return ego, mate, ups, pose


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_levelled_solver_recovers_roll_and_pitch_the_planar_one_cannot(seed):
    ego, mate, ups, truth = _scene(seed)
    probs = np.eye(12) * 0.9
    relative = quaternion_to_matrix(truth[3:])
    tilt = math.degrees(math.acos(relative[2, 2]))  # between the two frames' z axes
    levelled = geomatch.geometric_matches(ego, mate, probs, up=ups)
    planar = geomatch.geometric_matches(ego, mate, probs)
    assert levelled.overlap and len(levelled.matches) == 12
    assert rotation_error_deg(levelled.pose, truth) < 0.01
    assert translation_error(levelled.pose, truth) < 0.01
    assert tilt > 1.0
    assert rotation_error_deg(planar.pose, truth) > 0.5 * tilt  # planar: no roll, no pitch


def test_unlevel_pose_inverts_levelling():
    rng = np.random.default_rng(3)
    ego_level, mate_level = levelling(np.array([0.02, -0.03, 0.9993])), levelling(None)
    pose = np.concatenate([rng.normal(size=3), quaternion_from_yaw(0.7)])
    back = unlevel_pose(pose, ego_level, mate_level)
    points = rng.normal(size=(5, 3))
    through = points @ quaternion_to_matrix(back[3:]).T + back[:3]  # original frames
    levelled = (points @ mate_level.T) @ quaternion_to_matrix(pose[3:]).T + pose[:3]
    np.testing.assert_allclose(through @ ego_level.T, levelled, atol=1e-12)


def test_declared_up_round_trips_through_the_codec_and_bad_ones_are_refused():
    rng = np.random.default_rng(0)
    up = tilted(1.5, -2.5, 0.0).T @ [0, 0, 1]
    graph = ObservationGraph(rng.uniform(5, 40, (6, 3)), rng.normal(size=(6, 16)), np.arange(6),
                             np.full(6, 0.7), up=up)  # fmt: skip
    packet = encode(graph)
    received = decode(packet).graph.up
    assert math.degrees(math.acos(np.clip(received @ up, -1, 1))) < 0.01
    body = packet[:-8] + struct.pack("<ee", 0.6, 0.0)  # 37 degrees: steeper than any road
    with pytest.raises(DecodeError, match="tilts more than 30"):
        decode(body + struct.pack("<I", zlib.crc32(body)))
    graph.up = np.array([0.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="unit vector"):
        encode(graph)


def test_on_terrain_vehicles_tilt_with_the_ground_and_declare_it():
    world = World(WorldConfig(terrain_max_grade=0.06, connected_vehicles=8), seed=3)
    world.step(10)
    grades = []
    for vehicle in range(8):
        frame = world.vehicle_frame(vehicle)
        gradient = world.terrain.gradient(frame.xy)
        grades.append(float(np.hypot(*gradient)))
        normal = np.array([-gradient[0], -gradient[1], 1.0]) / math.hypot(*gradient, 1.0)
        np.testing.assert_allclose(frame.rotation[:, 2], normal, atol=1e-12)
        declared = world.observe(vehicle).graph.up
        error = math.degrees(math.acos(np.clip(declared @ frame.up, -1, 1)))
        assert error < 0.3  # the IMU's 0.05 degrees per axis, at most 4 sigma
        assert world.vehicle_pose(vehicle)[2] == pytest.approx(frame.origin[2])
    assert 0 < max(grades) <= 0.06 + 1e-12
    found = world.observe(0)
    # what the camera sees lies in the tilted frame: the true positions put back in the world
    # land on the objects
    frame = world.vehicle_frame(0)
    back = found.true_positions @ frame.rotation.T + frame.origin
    ids = world.objects().ids
    for position, object_id in zip(back, found.object_ids):
        if object_id >= 0:
            centre = world.objects().centres[np.flatnonzero(ids == object_id)[0]]
            np.testing.assert_allclose(position, centre, atol=1e-3)
    flat = World(WorldConfig(connected_vehicles=2), seed=3)
    assert flat.terrain.flat and flat.vehicle_frame(0).rotation is None
