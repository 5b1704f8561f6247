"""World configuration: every knob of the town, traffic, sensors and appearance, validated."""

from __future__ import annotations

import dataclasses
import difflib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nope.odometry import OdometryNoise

ODOMETRY_NOISE = OdometryNoise()


class ConfigError(ValueError):
    """A configuration key is unknown or a value is invalid; the message names it."""


@dataclass
class OdometryConfig:
    """A connected vehicle's own motion sensors: wheel-speed odometer and yaw-rate gyro.

    Defaults are an automotive wheel odometer and MEMS gyro after calibration;
    docs/world.md (Odometry) gives the model and where the numbers come from.
    """

    # The noise model's defaults are nope.odometry.OdometryNoise's, which receivers assume.
    # wheel-speed distance: a scale-factor error drawn once per vehicle, then white noise
    wheel_scale_sigma: float = ODOMETRY_NOISE.wheel_scale_sigma  # 1 sigma, share of distance
    wheel_noise_m_per_sqrt_m: float = ODOMETRY_NOISE.wheel_noise_m_per_sqrt_m  # x sqrt(m)
    # gyro: a yaw-rate bias drawn once per vehicle (what calibration leaves), white noise
    gyro_bias_sigma_deg_s: float = ODOMETRY_NOISE.gyro_bias_sigma_deg_s  # 1 sigma
    gyro_noise_deg_s_per_sqrt_hz: float = ODOMETRY_NOISE.gyro_noise_deg_s_per_sqrt_hz
    reference_step: int = 0  # the step whose vehicle frame the odometry is given in

    def validate(self) -> None:
        for name in (
            "wheel_noise_m_per_sqrt_m",
            "gyro_bias_sigma_deg_s",
            "gyro_noise_deg_s_per_sqrt_hz",
            "reference_step",
        ):
            _check(f"odometry.{name}", getattr(self, name) >= 0, "must be >= 0")
        # A scale error near 100 % would let the odometer read distance backwards.
        _check(
            "odometry.wheel_scale_sigma",
            0 <= self.wheel_scale_sigma <= 0.2,
            "must be within [0, 0.2]",
        )


@dataclass
class SensorRandomizationConfig:
    """Domain randomization of the connected vehicles' sensors (v2x.world.sensor_profiles).

    When enabled, each connected vehicle of a town draws its true depth and bearing error,
    false-positive rate and extra miss probability once, uniformly within these ranges, in
    place of the world's fixed values. The default ranges span what monocular detectors
    on cars show, from a well-calibrated stereo-like depth (2 %) to a poor one (15 %).
    """

    enabled: bool = False
    depth_rel_sigma_min: float = 0.02
    depth_rel_sigma_max: float = 0.15
    bearing_sigma_deg_min: float = 0.1
    bearing_sigma_deg_max: float = 1.0
    false_positives_min: float = 0.0  # per frame (Poisson mean)
    false_positives_max: float = 3.0
    extra_miss_min: float = 0.0  # added to every miss probability
    extra_miss_max: float = 0.2

    def validate(self) -> None:
        for name in ("depth_rel_sigma", "bearing_sigma_deg", "false_positives", "extra_miss"):
            lo, hi = getattr(self, f"{name}_min"), getattr(self, f"{name}_max")
            _check(f"sensor_randomization.{name}_min", lo >= 0, "must be >= 0")
            _check(f"sensor_randomization.{name}_max", hi >= lo, f"must be >= {name}_min")
        _check("sensor_randomization.extra_miss_max", self.extra_miss_max <= 1, "must be <= 1")
        _check(
            "sensor_randomization.depth_rel_sigma_min",
            self.depth_rel_sigma_min > 0 and self.bearing_sigma_deg_min > 0,
            "depth and bearing errors must be > 0",
        )


@dataclass
class WorldConfig:
    # where the roads and road users come from: "builtin" (the town and traffic below), or
    # Eclipse SUMO: "sumo:NAME" (a shipped scenario) or "sumo:PATH.sumocfg" (v2x.world.sumo_*)
    backend: str = "builtin"
    # town layout
    blocks_x: int = 4  # building blocks along x
    blocks_y: int = 4  # building blocks along y
    block_min_m: float = 50.0  # shortest block side
    block_max_m: float = 110.0  # longest block side
    park_fraction: float = 0.15  # blocks without buildings (trees instead)
    building_min_height_m: float = 8.0
    building_max_height_m: float = 40.0
    lamp_spacing_m: float = 22.0  # street lamps along every sidewalk
    sign_rate_per_100m: float = 3.0  # traffic signs per 100 m of curb
    tree_rate_per_100m: float = 5.0
    bin_rate_per_100m: float = 2.0
    parked_car_probability: float = 0.3  # per 6 m parking slot
    # terrain (v2x.world.terrain): 0 is flat; else crests and sags up to this grade
    terrain_max_grade: float = 0.0  # rise over run, e.g. 0.06 for 6 %
    terrain_wavelength_m: float = 300.0  # typical distance from one crest to the next
    # traffic
    moving_cars: int = 150
    trucks: int = 10
    buses: int = 6
    cyclists: int = 20
    pedestrians: int = 320
    connected_vehicles: int = 24  # cars carrying a camera and a radio
    convoy_fraction: float = 0.6  # connected vehicles spawned close behind/opposite another
    # camera (forward pinhole)
    image_width: int = 1280
    image_height: int = 720
    hfov_deg: float = 90.0
    camera_height_m: float = 1.6
    max_range_m: float = 80.0
    occlusion_hidden: float = 0.7  # objects more hidden than this by nearer ones are not seen
    # detector (YOLO-like)
    miss_near: float = 0.02  # miss probability of a close, unoccluded object
    miss_far: float = 0.45  # extra miss probability at max range (grows with range squared)
    miss_occluded: float = 0.5  # extra miss probability when fully occluded
    false_positives_per_frame: float = 0.8  # Poisson mean
    class_confusion: float = 0.02  # probability of reporting a look-alike class
    # depth (monocular-network-like)
    depth_rel_sigma: float = 0.05  # range error, fraction of range (along the ray)
    bearing_sigma_deg: float = 0.3  # angular error across the ray
    extra_miss: float = 0.0  # added to every miss probability (a weaker detector)
    # what each sender declares of its sensor in its packets (nope.sensor_noise)
    declare_noise: bool = True  # False: packets say nothing, receivers assume their defaults
    declared_depth_rel_sigma: float = 0.0  # 0: the sensor's true depth error; else this value
    declared_bearing_sigma_deg: float = 0.0  # 0: the true bearing error; else this value
    # each vehicle's IMU: it declares the up direction in its frame (nope.gravity)
    declare_gravity: bool = True
    gravity_sigma_deg: float = 0.05  # 1 sigma of the declared tilt, per axis
    # each connected vehicle's own sensor, drawn per town (off: all have the values above)
    sensor_randomization: SensorRandomizationConfig = field(
        default_factory=SensorRandomizationConfig
    )
    # appearance (stands in for a DINOv2 ViT-S/14 feature)
    feature_dim: int = 384
    appearance_noise: float = 0.35  # feature noise of a close, unoccluded view
    appearance_noise_far: float = 0.5  # extra noise at max range
    appearance_noise_occluded: float = 0.5  # extra noise when fully occluded
    # time
    hz: float = 10.0
    # the connected vehicles' odometry (a section of its own)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)

    def validate(self) -> None:
        self.odometry.validate()
        self.sensor_randomization.validate()
        _check(
            "backend",
            self.backend == "builtin" or self.backend.startswith("sumo:"),
            'must be "builtin", "sumo:NAME" or "sumo:PATH.sumocfg"',
        )
        positive = [
            "blocks_x",
            "blocks_y",
            "block_min_m",
            "block_max_m",
            "image_width",
            "image_height",
            "hfov_deg",
            "max_range_m",
            "feature_dim",
            "hz",
            "terrain_wavelength_m",
            "connected_vehicles",
            "lamp_spacing_m",
        ]
        non_negative = [
            "moving_cars",
            "trucks",
            "buses",
            "cyclists",
            "pedestrians",
            "sign_rate_per_100m",
            "tree_rate_per_100m",
            "bin_rate_per_100m",
            "false_positives_per_frame",
            "depth_rel_sigma",
            "bearing_sigma_deg",
            "declared_depth_rel_sigma",
            "declared_bearing_sigma_deg",
            "gravity_sigma_deg",
            "appearance_noise",
            "appearance_noise_far",
            "appearance_noise_occluded",
            "miss_far",
            "miss_occluded",
        ]
        fractions = [
            "park_fraction",
            "parked_car_probability",
            "convoy_fraction",
            "occlusion_hidden",
            "miss_near",
            "class_confusion",
            "extra_miss",
        ]
        for name in positive:
            _check(name, getattr(self, name) > 0, "must be > 0")
        for name in non_negative:
            _check(name, getattr(self, name) >= 0, "must be >= 0")
        for name in fractions:
            _check(name, 0 <= getattr(self, name) <= 1, "must be within [0, 1]")
        for name, most in (("declared_depth_rel_sigma", 1.0), ("declared_bearing_sigma_deg", 10.0)):
            value = getattr(self, name)
            _check(
                name, value == 0 or 1e-3 <= value <= most, f"must be 0 or within [0.001, {most}]"
            )
        _check("terrain_max_grade", 0 <= self.terrain_max_grade <= 0.2, "must be within [0, 0.2]")
        _check("block_max_m", self.block_max_m >= self.block_min_m, "must be >= block_min_m")
        _check("block_min_m", self.block_min_m >= 20, "must be >= 20 (room for a building)")
        _check("hfov_deg", self.hfov_deg < 170, "must be < 170 for a pinhole camera")
        _check(
            "building_max_height_m",
            self.building_max_height_m >= self.building_min_height_m,
            "must be >= building_min_height_m",
        )
        _check(
            "building_min_height_m",
            self.building_min_height_m > self.camera_height_m,
            "must exceed camera_height_m (buildings occlude)",
        )
        _check(
            "connected_vehicles",
            self.connected_vehicles <= self.moving_cars,
            "must be <= moving_cars (connected vehicles are cars)",
        )


@dataclass
class SamplingConfig:
    pairs_per_town: int = 600  # pairs drawn from one simulated town before a new one is built
    sample_every_steps: int = 10  # world steps between two sampled instants (10 = 1 s)
    warmup_steps: int = 20  # steps before the first sample, so traffic mixes
    overlap_fraction: float = 0.5  # share of overlapping pairs
    hard_negative_share: float = 0.7  # preferred share of hard negatives among non-overlapping
    max_pairs_per_instant: int = 20  # limits how often one instant's views are reused
    test_fraction: float = 0.1  # pairs in the test split (its towns are never trained on)

    def validate(self) -> None:
        for name in ("pairs_per_town", "sample_every_steps", "max_pairs_per_instant"):
            _check(name, getattr(self, name) >= 1, "must be >= 1")
        _check("warmup_steps", self.warmup_steps >= 0, "must be >= 0")
        for name in ("overlap_fraction", "hard_negative_share", "test_fraction"):
            _check(name, 0 <= getattr(self, name) <= 1, "must be within [0, 1]")


@dataclass
class DatasetConfig:
    world: WorldConfig = field(default_factory=WorldConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)

    def validate(self) -> None:
        self.world.validate()
        self.sampling.validate()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DatasetConfig:
        if not isinstance(data, dict):
            raise ConfigError("configuration must be a JSON object with 'world' and 'sampling'")
        _reject_unknown(data, {"world", "sampling"}, "")
        config = cls(
            world=_build(WorldConfig, data.get("world", {}), "world."),
            sampling=_build(SamplingConfig, data.get("sampling", {}), "sampling."),
        )
        config.validate()
        return config

    @classmethod
    def load(cls, path: str | Path) -> DatasetConfig:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"configuration file not found: {path}") from None
        except json.JSONDecodeError as error:
            raise ConfigError(f"configuration file {path} is not valid JSON: {error}") from None
        return cls.from_dict(data)


def _check(name: str, ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(f"invalid value for '{name}': {message}")


def _reject_unknown(data: dict[str, Any], known: set[str], prefix: str) -> None:
    for key in data:
        if key not in known:
            hint = difflib.get_close_matches(str(key), sorted(known), n=1)
            suffix = f" (did you mean '{prefix}{hint[0]}'?)" if hint else ""
            raise ConfigError(f"unknown configuration key '{prefix}{key}'{suffix}")


def _build(kind: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"configuration section '{prefix.rstrip('.')}' must be an object")
    fields = {f.name: f for f in dataclasses.fields(kind)}
    _reject_unknown(data, set(fields), prefix)
    defaults = kind()
    values = {}
    for key, value in data.items():
        default = getattr(defaults, key)
        if dataclasses.is_dataclass(default):  # a nested section, e.g. world.odometry
            values[key] = _build(type(default), value, f"{prefix}{key}.")
            continue
        expected = type(default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not expected:
            raise ConfigError(
                f"invalid value for '{prefix}{key}': expected {expected.__name__}, "
                f"got {type(value).__name__} {value!r}"
            )
        values[key] = value
    return kind(**values)
