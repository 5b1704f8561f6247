"""Roads that are not flat: a smooth height field, and each vehicle's frame on it.

The built-in town is flat unless `terrain_max_grade` is set. Then the ground's height is a
sum of two sinusoidal waves of random directions and phases, with wavelengths around
`terrain_wavelength_m`. Their crests and sags give grades up to `terrain_max_grade`: each
wave's amplitude is half of what would give that grade alone, so the sum never exceeds
it. Road users and street furniture stand on the ground. Buildings keep their footprints,
and sight lines are still tested against them on the ground plane. A vehicle's frame
follows the ground under it: z along the ground's normal, x along its heading on the
slope. Its camera tilts with it.

The waves come from their own random stream, SeedSequence(seed, spawn_key=(TERRAIN_STREAM,)),
so that a flat world draws exactly what it drew before terrain existed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from v2x.world.config import WorldConfig

TERRAIN_STREAM = 11
WAVES = 2


class Terrain:
    """The ground's height h(x, y) and its gradient, in the world frame."""

    def __init__(self, config: WorldConfig, seed: int):
        self.flat = config.terrain_max_grade == 0
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(TERRAIN_STREAM,)))
        angles = rng.uniform(0, math.pi, WAVES)
        wavelengths = config.terrain_wavelength_m * rng.uniform(0.7, 1.3, WAVES)
        self.wavenumbers = (2 * math.pi / wavelengths)[:, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=1
        )  # [W x 2] rad/m
        self.phases = rng.uniform(0, 2 * math.pi, WAVES)
        # a wave a sin(k . x) has slope a |k| at most: half of the grade each
        reach = np.linalg.norm(self.wavenumbers, axis=1)
        self.amplitudes = config.terrain_max_grade / WAVES / reach

    def height(self, xy: np.ndarray) -> np.ndarray:
        """[...] metres above the datum at points xy [... x 2]."""
        if self.flat:
            return np.zeros(np.shape(xy)[:-1])
        return np.sin(np.asarray(xy) @ self.wavenumbers.T + self.phases) @ self.amplitudes

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """[... x 2] dh/dx, dh/dy at points xy [... x 2]."""
        if self.flat:
            return np.zeros(np.shape(xy))
        slopes = np.cos(np.asarray(xy) @ self.wavenumbers.T + self.phases) * self.amplitudes
        return slopes @ self.wavenumbers

    def on_ground(self, centres: np.ndarray) -> np.ndarray:
        """World-frame points [K x 3] given above flat ground, raised onto this ground."""
        if self.flat:
            return centres
        raised = centres.copy()
        raised[:, 2] += self.height(centres[:, :2])
        return raised


@dataclass(frozen=True)
class VehicleFrame:
    """A vehicle's frame: origin on the ground below its camera, x forward, z up from it."""

    xy: np.ndarray  # [2] world position
    yaw: float  # heading about the world's z axis
    origin: np.ndarray  # [3] world position, on the ground
    rotation: np.ndarray | None  # [3 x 3] columns: the frame's axes in the world; None: Rz(yaw)

    @classmethod
    def on(cls, terrain: Terrain, xy: np.ndarray, yaw: float) -> VehicleFrame:
        if terrain.flat:
            return cls(np.asarray(xy), float(yaw), np.array([xy[0], xy[1], 0.0]), None)
        hx, hy = terrain.gradient(np.asarray(xy, np.float64))
        up = np.array([-hx, -hy, 1.0]) / math.sqrt(hx * hx + hy * hy + 1.0)
        heading = np.array([math.cos(yaw), math.sin(yaw), hx * math.cos(yaw) + hy * math.sin(yaw)])
        forward = heading - (heading @ up) * up
        forward /= np.linalg.norm(forward)
        rotation = np.stack([forward, np.cross(up, forward), up], axis=1)
        origin = np.array([xy[0], xy[1], float(terrain.height(np.asarray(xy, np.float64)))])
        return cls(np.asarray(xy), float(yaw), origin, rotation)

    def to_vehicle(self, points: np.ndarray) -> np.ndarray:
        """World points [... x 3] in this frame."""
        if self.rotation is None:  # the flat world's arithmetic, bit for bit
            c, s = np.cos(self.yaw), np.sin(self.yaw)
            dx, dy = points[..., 0] - self.xy[0], points[..., 1] - self.xy[1]
            return np.stack([c * dx + s * dy, -s * dx + c * dy, points[..., 2]], axis=-1)
        return (np.asarray(points) - self.origin) @ self.rotation

    @property
    def up(self) -> np.ndarray:
        """The world's up direction in this frame [3] (what an accelerometer at rest feels)."""
        return np.array([0.0, 0.0, 1.0]) if self.rotation is None else self.rotation[2].copy()
