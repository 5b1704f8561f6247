"""Wheel-speed and gyro odometry of the connected vehicles: pure, seeded, cheap to step.

Each vehicle dead-reckons its own motion from two sensors (docs/world.md, Odometry):

- a wheel-speed odometer: distance = true distance x (1 + s) + white noise, where the
  scale-factor error s is drawn once per vehicle and the noise variance grows with the
  distance of the step (wheel_noise_m_per_sqrt_m^2 x metres);
- a yaw-rate gyro: turn = true turn + (b + white rate noise) x dt, where the bias b is
  drawn once per vehicle and the noise has a constant density (deg/s/sqrt(Hz)).

The truth is the traffic model's motion between two consecutive steps: the true
displacement (its length, the chord, and its direction in the vehicle's frame) and the
true change of heading. The odometer reads the length through its wheel error and the
turn through its gyro. The direction of the chord, which a real odometer infers from its
integrated heading (midpoint rule: half the step's turn), is taken from the truth and
tilted by half of the step's gyro error, the error the midpoint rule would make. This
lets the odometer follow the world's instant turns at intersection centres, which no
wheel-and-gyro model could reproduce, while keeping every error a real odometer makes.

The estimate starts at the identity (zero covariance) at the reference step and is given
in the vehicle's frame at that step: never a global pose. Its covariance is propagated
with an EKF over the augmented error state (dx, dy, dyaw, s, b): the scale error and the
bias are random constants, unknown to the vehicle, whose prior variances enter the
covariance through the Jacobians, so the reported [3 x 3] covariance covers their
effect. Only the first three rows and columns are reported.

Noise comes from one stream per vehicle, SeedSequence(seed, spawn_key=(8, vehicle)), and
is consumed once per step whatever is queried, so every copy of the world gives the same
odometry for a vehicle at a step. The world's other streams are untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nope.odometry import Odometry, wrap_angle
from v2x.world.config import OdometryConfig

__all__ = ["ODOMETRY_STREAM", "Odometers", "OdometryConfig", "SensorErrors"]

# SeedSequence spawn keys in use with a world seed: 1 town, 2 traffic, 3 appearance,
# 4 detection, 5 pair sampling, 6 features, 7 track sampling; 8 is the odometers'.
ODOMETRY_STREAM = 8
# Standard normals drawn per vehicle at a time: a draw costs a Python call per vehicle,
# so it is done once every NOISE_BLOCK_STEPS steps rather than every step.
NOISE_BLOCK_STEPS = 256
STATE_DIM = 5  # error state: x, y, yaw, wheel scale error, gyro bias


@dataclass(frozen=True)
class SensorErrors:
    """The per-vehicle constants of the sensors, unknown to the vehicle, for the run."""

    wheel_scale: np.ndarray  # [V] share of distance: measured = true x (1 + this)
    gyro_bias: np.ndarray  # [V] rad/s added to the true yaw rate


class Odometers:
    """The odometry of several vehicles, stepped together (all arrays are over vehicles).

    `vehicles` names the vehicles, and each name seeds its own noise stream; `xy` [V x 2]
    and `yaw` [V] are their true poses at `reference_step`, the start of the estimate.
    """

    def __init__(
        self,
        config: OdometryConfig,
        seed: int,
        vehicles: np.ndarray,
        dt: float,
        xy: np.ndarray,
        yaw: np.ndarray,
        reference_step: int = 0,
    ):
        self.config = config
        self.dt = float(dt)
        self.vehicles = np.asarray(vehicles, dtype=np.int64)
        self.reference_step = reference_step
        self.step = reference_step
        self._generators = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ODOMETRY_STREAM, v)))
            for v in self.vehicles.tolist()
        ]
        constants = np.array([g.standard_normal(2) for g in self._generators]).reshape(-1, 2)
        self.errors = SensorErrors(
            wheel_scale=config.wheel_scale_sigma * constants[:, 0],
            gyro_bias=math.radians(config.gyro_bias_sigma_deg_s) * constants[:, 1],
        )
        self._wheel_variance_per_m = config.wheel_noise_m_per_sqrt_m**2
        # The angle a white rate noise of density N adds over dt has variance N^2 dt.
        self._gyro_angle_sigma = math.radians(config.gyro_noise_deg_s_per_sqrt_hz) * math.sqrt(
            self.dt
        )
        count = len(self.vehicles)
        self._true_xy = np.array(xy, dtype=np.float64).reshape(count, 2)
        self._true_yaw = np.array(yaw, dtype=np.float64).reshape(count)
        self.poses = np.zeros((count, 3))  # the estimate: x, y, yaw in the reference frame
        self.state_covariance = np.zeros((count, STATE_DIM, STATE_DIM))
        self.state_covariance[:, 3, 3] = config.wheel_scale_sigma**2
        self.state_covariance[:, 4, 4] = math.radians(config.gyro_bias_sigma_deg_s) ** 2
        # The step's Jacobians F (error on error) and G (error on sensor noise), kept between
        # steps because only their motion-dependent entries change.
        self._jacobian = np.tile(np.eye(STATE_DIM), (count, 1, 1))
        self._jacobian[:, 2, 4] = self.dt  # the bias turns the vehicle by dt each step
        self._noise_gain = np.zeros((count, STATE_DIM, 2))
        self._noise_gain[:, 2, 1] = 1.0  # the gyro's angle noise goes to yaw
        self._noise_variance = np.zeros((count, 2))  # wheel, gyro
        self._noise_variance[:, 1] = self._gyro_angle_sigma**2
        self._noise = np.zeros((count, 0, 2))
        self._noise_cursor = 0

    def __len__(self) -> int:
        return len(self.vehicles)

    def _next_noise(self) -> np.ndarray:
        """[V x 2] standard normals for this step: wheel, gyro."""
        if self._noise_cursor == self._noise.shape[1]:
            self._noise = np.stack(
                [g.standard_normal((NOISE_BLOCK_STEPS, 2)) for g in self._generators]
            ).reshape(len(self), NOISE_BLOCK_STEPS, 2)
            self._noise_cursor = 0
        noise = self._noise[:, self._noise_cursor]
        self._noise_cursor += 1
        return noise

    def advance(self, xy: np.ndarray, yaw: np.ndarray) -> None:
        """One step: the vehicles' true poses [V x 2], [V] at the next step."""
        # The true motion since the last step, in the vehicle's frame at the last step.
        cos_true, sin_true = np.cos(self._true_yaw), np.sin(self._true_yaw)
        delta = xy - self._true_xy
        forward = cos_true * delta[:, 0] + sin_true * delta[:, 1]
        left = cos_true * delta[:, 1] - sin_true * delta[:, 0]
        distance = np.hypot(forward, left)
        chord = np.arctan2(left, forward)  # 0 when the vehicle did not move
        turn = wrap_angle(yaw - self._true_yaw)
        self._true_xy = np.array(xy, dtype=np.float64)
        self._true_yaw = np.array(yaw, dtype=np.float64)

        # What the sensors read.
        noise = self._next_noise()
        wheel_sigma = np.sqrt(self._wheel_variance_per_m * distance)
        measured_distance = distance * (1.0 + self.errors.wheel_scale) + wheel_sigma * noise[:, 0]
        gyro_error = self.errors.gyro_bias * self.dt + self._gyro_angle_sigma * noise[:, 1]
        measured_chord = chord + gyro_error / 2  # the midpoint rule's share of the error

        # Dead reckoning in the reference frame.
        heading = self.poses[:, 2] + measured_chord
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        self.poses[:, 0] += measured_distance * cos_h
        self.poses[:, 1] += measured_distance * sin_h
        self.poses[:, 2] = wrap_angle(self.poses[:, 2] + turn + gyro_error)

        # EKF propagation of the error (estimate - truth) in (x, y, yaw, scale, bias),
        # linearised at the estimate, since the vehicle knows only what it measured:
        # P <- F P F^T + G Q G^T.
        along = measured_distance[:, None] * np.stack([cos_h, sin_h], axis=1)  # [V x 2]
        across = np.stack([-along[:, 1], along[:, 0]], axis=1)
        jacobian, noise_gain = self._jacobian, self._noise_gain
        jacobian[:, 0:2, 2] = across  # a heading error turns the step
        jacobian[:, 0:2, 3] = along  # a scale error lengthens it
        # The bias adds dt of turn, and the midpoint rule tilts the step by half of it.
        jacobian[:, 0:2, 4] = across * (self.dt / 2)
        noise_gain[:, 0, 0], noise_gain[:, 1, 0] = cos_h, sin_h  # wheel noise: along the step
        noise_gain[:, 0:2, 1] = across / 2  # gyro noise: the turn, and half of it across
        self._noise_variance[:, 0] = self._wheel_variance_per_m * np.abs(measured_distance)
        spread = noise_gain * self._noise_variance[:, None, :]
        self.state_covariance = jacobian @ self.state_covariance @ jacobian.transpose(
            0, 2, 1
        ) + spread @ noise_gain.transpose(0, 2, 1)
        self.step += 1

    def covariance(self, index: int) -> np.ndarray:
        """[3 x 3] covariance of vehicle `index`'s (x, y, yaw) estimate."""
        block = self.state_covariance[index, :3, :3]
        return (block + block.T) / 2

    def odometry(self, index: int) -> Odometry:
        """Vehicle `index` (a position in `vehicles`) at the current step."""
        return Odometry(
            reference_step=self.reference_step,
            step=self.step,
            pose=self.poses[index].copy(),
            covariance=self.covariance(index),
        )
