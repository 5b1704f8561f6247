"""Each connected vehicle's own sensor: its true noise, and what it declares of it.

Cameras and depth networks differ, so a world may give its vehicles different sensors: the
configuration's fixed values for all, or, with `sensor_randomization`, values each vehicle
draws once per town (domain randomization, for training a model that works across them).
What a vehicle declares in its packets is its true noise, a fixed specification that may be
wrong (`declared_depth_rel_sigma`, `declared_bearing_sigma_deg`), or nothing.

The draws come from their own stream, SeedSequence(seed, spawn_key=(SENSOR_STREAM,)), so
that a world without randomization draws exactly what it drew before this module existed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nope.sensor_noise import BEARING_SIGMA_DEG_RANGE, DEPTH_REL_SIGMA_RANGE, SensorNoise
from v2x.world.config import WorldConfig

SENSOR_STREAM = 10


@dataclass(frozen=True)
class SensorProfile:
    """One vehicle's detector and depth error, as the world applies them."""

    depth_rel_sigma: float  # range error, share of range (along the ray)
    bearing_sigma_deg: float  # angular error across the ray
    false_positives_per_frame: float  # Poisson mean
    extra_miss: float  # added to every miss probability

    @property
    def noise(self) -> SensorNoise:
        """Its true position noise, within what a declaration may say."""
        return SensorNoise(
            float(np.clip(self.depth_rel_sigma, *DEPTH_REL_SIGMA_RANGE)),
            float(np.clip(self.bearing_sigma_deg, *BEARING_SIGMA_DEG_RANGE)),
        )


def fixed_profile(config: WorldConfig) -> SensorProfile:
    """The sensor of the configuration's fixed values."""
    return SensorProfile(
        config.depth_rel_sigma,
        config.bearing_sigma_deg,
        config.false_positives_per_frame,
        config.extra_miss,
    )


def sensor_profiles(config: WorldConfig, seed: int) -> list[SensorProfile]:
    """The sensors of the world's connected vehicles, in vehicle order."""
    count = config.connected_vehicles
    spread = config.sensor_randomization
    if not spread.enabled:
        return [fixed_profile(config)] * count
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SENSOR_STREAM,)))
    names = ("depth_rel_sigma", "bearing_sigma_deg", "false_positives", "extra_miss")
    low = np.array([getattr(spread, f"{name}_min") for name in names])
    high = np.array([getattr(spread, f"{name}_max") for name in names])
    return [SensorProfile(*map(float, row)) for row in rng.uniform(low, high, (count, len(names)))]


def declared_noise(config: WorldConfig, profile: SensorProfile) -> SensorNoise | None:
    """What a vehicle with this sensor declares in its packets, or None."""
    if not config.declare_noise:
        return None
    true = profile.noise
    return SensorNoise(
        config.declared_depth_rel_sigma or true.depth_rel_sigma,
        config.declared_bearing_sigma_deg or true.bearing_sigma_deg,
    )
