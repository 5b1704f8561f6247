"""The driving world: town, traffic, camera, detector, depth and appearance models."""

from v2x.world.config import (
    ConfigError,
    DatasetConfig,
    OdometryConfig,
    SamplingConfig,
    WorldConfig,
)
from v2x.world.world import Observation, World

__all__ = [
    "ConfigError",
    "DatasetConfig",
    "Observation",
    "OdometryConfig",
    "SamplingConfig",
    "World",
    "WorldConfig",
]
