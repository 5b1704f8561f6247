"""The driving world: a town, its traffic and the connected vehicles' sensors, at 10 Hz.

The roads and road users are the built-in town's and traffic's, or Eclipse SUMO's
(config.backend "sumo:...": v2x.world.sumo_town, v2x.world.sumo_traffic); the sensor,
detector, depth, appearance and odometry models are the same for both.

Everything is a pure function of (config, seed): stepping a copy of the world in another
process and observing one vehicle there gives exactly the same observation, which is what
lets every vehicle process of the emulator run its own copy.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from nope.graph import ObservationGraph
from nope.odometry import Odometry
from nope.pose import matrix_to_quaternion, quaternion_from_yaw
from v2x.world.appearance import Encoder, LatentAppearance, ViewedObjects
from v2x.world.config import WorldConfig
from v2x.world.odometry import Odometers
from v2x.world.sensor import Camera, Detections, detect, visible_objects
from v2x.world.sensor_profiles import declared_noise, sensor_profiles
from v2x.world.sumo_scenario import is_sumo, load
from v2x.world.sumo_town import SumoTown
from v2x.world.sumo_traffic import SumoTraffic
from v2x.world.terrain import Terrain, VehicleFrame
from v2x.world.town import Objects, Town
from v2x.world.traffic import Traffic

# Every process's copy of the world logs its digest() at these steps, and the emulator's
# report checks that they agree (v2x.emulator.run_checks): once a second.
DIGEST_EVERY_STEPS = 10
SUMO_ROAD_USER_LOOKS = 2000  # distinct instance looks for a SUMO world's road users
IMU_STREAM = 12  # the random stream of the vehicles' up measurements


@dataclass
class Observation:
    """One connected vehicle's camera frame: the graph it would send, and ground truth."""

    vehicle: int  # index of the connected vehicle
    step: int  # world step at capture
    pose: np.ndarray  # [7] vehicle pose in the world frame (ground truth, never sent)
    graph: ObservationGraph  # nodes sorted by estimated range, nearest first
    object_ids: np.ndarray  # [N] world object id per node, -1 = false positive
    groups: np.ndarray  # [N] look-alike group per node
    true_positions: np.ndarray  # [N x 3] true box centres, vehicle frame
    occlusion: np.ndarray  # [N]
    boxes2d: np.ndarray  # [N x 4] image boxes

    @property
    def timestamp_ns(self) -> int:
        return int(round(self.step * 1e8))  # 10 Hz: 100 ms per step


class World:
    def __init__(
        self, config: WorldConfig | None = None, seed: int = 0, encoder: Encoder | None = None
    ):
        self.config = config or WorldConfig()
        self.config.validate()
        self.seed = seed
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))
        if is_sumo(self.config.backend):
            scenario, network = load(self.config.backend)
            self.town = SumoTown(network, self.config, seed)
            first = len(self.town.static)
            self.traffic = SumoTraffic(scenario, self.config, rng, seed, first_id=first)
            total = first + SUMO_ROAD_USER_LOOKS
        else:
            self.town = Town(self.config, seed)
            self.traffic = Traffic(self.town, self.config, rng, first_id=len(self.town.static))
            total = len(self.town.static) + len(self.traffic.ids)
        self.camera = Camera.from_config(self.config)
        self.terrain = Terrain(self.config, seed)
        self.sensors = sensor_profiles(self.config, seed)  # each connected vehicle's own
        self.encoder = encoder or LatentAppearance(
            self.config.feature_dim,
            seed,
            total,
            self.config.appearance_noise,
            self.config.appearance_noise_far,
            self.config.appearance_noise_occluded,
            self.config.max_range_m,
        )
        self.step_index = 0
        self._objects: Objects | None = None
        self._poses: tuple[np.ndarray, np.ndarray] | None = None
        self._odometers: Odometers | None = None  # from the odometry's reference step on
        self._advance_odometry()

    def close(self) -> None:
        """Release the world's simulator (a SUMO world's libsumo); the built-in has none."""
        close = getattr(self.traffic, "close", None)
        if close is not None:
            close()

    @property
    def dt(self) -> float:
        return 1.0 / self.config.hz

    @property
    def num_connected(self) -> int:
        return self.config.connected_vehicles

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            self.traffic.step(self.dt)
            self.step_index += 1
            self._advance_odometry()
        self._objects = self._poses = None

    def _advance_odometry(self) -> None:
        """Every step, whatever is queried, so that every copy of the world agrees."""
        reference = self.config.odometry.reference_step
        if self.step_index < reference:
            return
        xy, yaw = self.traffic.poses(self.num_connected)
        if self._odometers is None:
            self._odometers = Odometers(
                self.config.odometry,
                self.seed,
                np.arange(self.num_connected),
                self.dt,
                xy,
                yaw,
                reference_step=self.step_index,
            )
        else:
            self._odometers.advance(xy, yaw)

    def digest(self) -> str:
        """A short fingerprint of every road user's id and pose now (mm, mrad): copies of
        one world in other processes must give the same at the same step."""
        ids = np.asarray(self.traffic.objects().ids, np.int64)
        xy, yaw = self.traffic.poses()
        rounded = np.round(np.concatenate([np.ravel(xy), np.ravel(yaw)]) * 1000).astype(np.int64)
        return hashlib.sha256(ids.tobytes() + rounded.tobytes()).hexdigest()[:16]

    def odometry(self, vehicle: int) -> Odometry:
        """Connected vehicle `vehicle`'s own estimate of its motion, from its wheel speed and
        gyro: its pose now in the frame it had at the reference step (config
        odometry.reference_step), with covariance. Never a global pose."""
        if not 0 <= vehicle < self.num_connected:
            raise IndexError(f"vehicle {vehicle} is not one of the {self.num_connected} connected")
        if self._odometers is None:
            raise ValueError(
                f"odometry starts at its reference step {self.config.odometry.reference_step}; "
                f"the world is at step {self.step_index}"
            )
        return self._odometers.odometry(vehicle)

    def objects(self) -> Objects:
        """All objects, static and moving, at the current step."""
        if self._objects is None:
            found = Objects.concat([self.town.static, self.traffic.objects()])
            raised = self.terrain.on_ground(found.centres)  # standing on the ground
            self._objects = dataclasses.replace(found, centres=raised)
        return self._objects

    def vehicle_state(self, vehicle: int) -> tuple[np.ndarray, float]:
        if self._poses is None:
            self._poses = self.traffic.poses()
        xy, yaw = self._poses
        return xy[vehicle], float(yaw[vehicle])

    def vehicle_frame(self, vehicle: int) -> VehicleFrame:
        """The vehicle's frame on the ground under it (tilted with it on a slope)."""
        return VehicleFrame.on(self.terrain, *self.vehicle_state(vehicle))

    def vehicle_pose(self, vehicle: int) -> np.ndarray:
        xy, yaw = self.vehicle_state(vehicle)
        if self.terrain.flat:
            return np.concatenate([xy, [0.0], quaternion_from_yaw(yaw)])
        frame = self.vehicle_frame(vehicle)
        return np.concatenate([frame.origin, matrix_to_quaternion(frame.rotation)])

    def vehicle_object_id(self, vehicle: int) -> int:
        return int(self.traffic.ids[vehicle])

    def observe(self, vehicle: int) -> Observation:
        """What connected vehicle `vehicle` sees now, as the graph it would send."""
        return self.describe(vehicle, self.detect(vehicle))

    def detect(self, vehicle: int) -> Detections:
        """The detector's output for `vehicle` now, nearest first; noise is seeded by
        (seed, step, vehicle), so every copy of the world detects the same."""
        rng = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(4, self.step_index, vehicle))
        )
        frame = self.vehicle_frame(vehicle)
        objects = self.objects()
        index, occlusion, boxes = visible_objects(
            objects,
            frame,
            self.camera,
            self.config,
            self.town.buildings,
            exclude_id=self.vehicle_object_id(vehicle),
        )
        found = detect(
            objects, index, occlusion, boxes, frame, self.camera, self.config, rng,
            self.sensors[vehicle],
        )  # fmt: skip
        ranges = np.linalg.norm(found.positions, axis=1)
        return found.reordered(np.lexsort((np.arange(len(ranges)), ranges)))

    def measured_up(self, vehicle: int) -> np.ndarray:
        """The up direction in the vehicle's frame as its IMU measures it now: the truth
        turned by gravity_sigma_deg of noise about each horizontal axis, seeded by (seed,
        step, vehicle) so that every copy of the world measures the same."""
        rng = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(IMU_STREAM, self.step_index, vehicle))
        )
        roll, pitch = np.radians(self.config.gravity_sigma_deg) * rng.standard_normal(2)
        turn = np.array([roll, pitch, 0.0])  # a small rotation about x and y
        up = self.vehicle_frame(vehicle).up
        up = up + np.cross(turn, up)
        return up / np.linalg.norm(up)

    def describe(self, vehicle: int, found: Detections) -> Observation:
        """Add the appearance features to detections made at the current step. Kept apart
        from detection because features cost most and many detections are never sent."""
        rng = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(6, self.step_index, vehicle))
        )
        view = ViewedObjects(
            found.ids,
            found.classes,
            found.groups,
            found.relative_yaw,
            np.linalg.norm(found.true_positions, axis=1),
            found.occlusion,
        )
        features = self.encoder.encode(view, rng)
        declared = declared_noise(self.config, self.sensors[vehicle])
        graph = ObservationGraph(
            found.positions,
            features,
            found.classes,
            found.confidences,
            noise=declared,
            up=self.measured_up(vehicle) if self.config.declare_gravity else None,
        )
        return Observation(
            vehicle,
            self.step_index,
            self.vehicle_pose(vehicle),
            graph,
            found.ids,
            found.groups,
            found.true_positions.astype(np.float32),
            found.occlusion.astype(np.float32),
            found.boxes2d.astype(np.float32),
        )
