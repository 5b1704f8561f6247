"""A forward pinhole camera with depth, a YOLO-like detector and a monocular-depth error model.

Vehicle frame: x forward, y left, z up, origin on the ground below the camera. Camera
frame (OpenCV): x right, y down, z forward, at `camera_height_m` above the origin.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from v2x.world import sensor_kernels
from v2x.world.config import WorldConfig
from v2x.world.sensor_profiles import SensorProfile, fixed_profile
from v2x.world.terrain import VehicleFrame
from v2x.world.town import CLASSES, CONFUSABLE, GROUPS_PER_CLASS, Objects, group_offset

OCCLUSION_SAMPLES = 5  # per box side: a 5 x 5 grid estimates the hidden fraction


@dataclass
class Camera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_height: float

    @classmethod
    def from_config(cls, config: WorldConfig) -> Camera:
        fx = config.image_width / 2 / np.tan(np.radians(config.hfov_deg) / 2)
        return cls(
            config.image_width,
            config.image_height,
            fx,
            fx,
            config.image_width / 2,
            config.image_height / 2,
            config.camera_height_m,
        )

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_camera(self, points_vehicle: np.ndarray) -> np.ndarray:
        """[..., 3] vehicle-frame points to [..., 3] OpenCV camera-frame points."""
        x, y, z = np.moveaxis(points_vehicle, -1, 0)
        return np.stack([-y, self.mount_height - z, x], axis=-1)

    def project(self, points_vehicle: np.ndarray, min_depth: float = 0.1) -> np.ndarray:
        """[..., 3] vehicle-frame points to [..., 2] pixels (depth clamped at min_depth)."""
        c = self.to_camera(points_vehicle)
        depth = np.maximum(c[..., 2], min_depth)
        return np.stack(
            [self.fx * c[..., 0] / depth + self.cx, self.fy * c[..., 1] / depth + self.cy], axis=-1
        )


def box_corners(objects: Objects) -> np.ndarray:
    """[K x 8 x 3] world-frame corners of the objects' 3D boxes."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) / 2
    local = signs[None] * objects.sizes[:, None, :].astype(np.float64)
    c, s = np.cos(objects.yaws)[:, None], np.sin(objects.yaws)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return objects.centres[:, None, :] + np.stack([x, y, local[..., 2]], axis=-1)


def segments_blocked(start: np.ndarray, ends: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """[K] bool: does the ground segment start -> ends[k] cross any building footprint?

    Slab test of each segment against each axis-aligned box [B x (x0, y0, x1, y1, ...)]
    (v2x.world.sensor_kernels). Buildings are taller than the camera, so crossing a
    footprint blocks the view.
    """
    # C-contiguous float64 throughout: one compiled signature, the one warm() loads
    c = np.ascontiguousarray
    return sensor_kernels.segments_blocked(
        c(start, np.float64), c(ends, np.float64), c(boxes, np.float64)
    )


ORIENTED_BUILDING_COLUMNS = 6  # cx, cy, half length, half width, yaw, height (SUMO worlds)


def segments_blocked_oriented(start: np.ndarray, ends: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """`segments_blocked` for oriented footprints [B x (cx, cy, half l, half w, yaw, ...)]:
    each segment is turned into each box's own frame, where the box is axis-aligned."""
    if len(boxes) == 0 or len(ends) == 0:
        return np.zeros(len(ends), dtype=bool)
    cos, sin = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])

    def local(points: np.ndarray) -> np.ndarray:  # [K x B x 2]
        dx = points[..., None, 0] - boxes[:, 0]
        dy = points[..., None, 1] - boxes[:, 1]
        return np.stack([dx * cos + dy * sin, -dx * sin + dy * cos], axis=-1)

    a = local(np.broadcast_to(start, ends.shape))
    direction = local(ends) - a
    half = boxes[:, 2:4]
    safe = np.where(np.abs(direction) < 1e-9, 1e-9, direction)
    t0, t1 = (-half - a) / safe, (half - a) / safe
    enter = np.minimum(t0, t1).max(axis=2)
    leave = np.maximum(t0, t1).min(axis=2)
    return ((enter <= leave) & (leave > 0) & (enter < 1)).any(axis=1)


def sight_blocked(start: np.ndarray, ends: np.ndarray, buildings: np.ndarray) -> np.ndarray:
    """Lines of sight start -> ends[k] through a building: axis-aligned footprints (the
    built-in town) or oriented ones (a SUMO world's, v2x.world.sumo_town)."""
    if buildings.ndim == 2 and buildings.shape[1] == ORIENTED_BUILDING_COLUMNS:
        return segments_blocked_oriented(start, ends, buildings)
    return segments_blocked(start, ends, buildings)


@dataclass
class Detections:
    """Raw detector output for one camera frame, before the graph is built."""

    ids: np.ndarray  # [K] world object id, -1 for false positives
    classes: np.ndarray  # [K] reported class (may be confused)
    groups: np.ndarray  # [K] look-alike group
    true_positions: np.ndarray  # [K x 3] vehicle frame, true box centre
    positions: np.ndarray  # [K x 3] vehicle frame, as the depth model estimates it
    confidences: np.ndarray  # [K]
    occlusion: np.ndarray  # [K] fraction hidden by nearer objects
    relative_yaw: np.ndarray  # [K] object heading relative to the line of sight
    boxes2d: np.ndarray  # [K x 4] u0, v0, u1, v1 pixels (clipped to the image)

    def reordered(self, order: np.ndarray) -> Detections:
        return Detections(*(getattr(self, f.name)[order] for f in dataclasses.fields(self)))


def visible_objects(
    objects: Objects,
    frame: VehicleFrame,
    camera: Camera,
    config: WorldConfig,
    buildings: np.ndarray,
    exclude_id: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices of the objects the camera sees, with their occlusion and image boxes.

    Seen means: box centre in the frustum and within range, the line of sight to it not
    crossing a building, and at most `occlusion_hidden` of its image box covered by nearer
    objects' boxes.
    """
    rel = objects.centres[:, :2] - frame.xy
    near = np.flatnonzero(
        (np.einsum("ij,ij->i", rel, rel) <= config.max_range_m**2) & (objects.ids != exclude_id)
    )
    centres = frame.to_vehicle(objects.centres[near])
    cam = camera.to_camera(centres)
    pixels = camera.project(centres)
    in_view = (
        (cam[:, 2] > 0.5)
        & (pixels[:, 0] >= 0)
        & (pixels[:, 0] < camera.width)
        & (pixels[:, 1] >= 0)
        & (pixels[:, 1] < camera.height)
    )
    near, centres = near[in_view], centres[in_view]
    blocked = sight_blocked(frame.xy, objects.centres[near, :2], buildings)
    near, centres = near[~blocked], centres[~blocked]
    subset = Objects(
        *(
            getattr(objects, f)[near]
            for f in ("ids", "classes", "groups", "centres", "yaws", "sizes")
        )
    )
    corners = frame.to_vehicle(box_corners(subset))
    uv = camera.project(corners)  # [K x 8 x 2]
    boxes = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
    boxes = np.clip(boxes, 0, [camera.width, camera.height, camera.width, camera.height])
    distance = np.linalg.norm(centres - [0, 0, camera.mount_height], axis=1)
    occlusion = occluded_fraction(boxes, distance)
    keep = occlusion <= config.occlusion_hidden
    return near[keep], occlusion[keep], boxes[keep]


def occluded_fraction(boxes: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """[K] share of each image box [K x 4] covered by the boxes of nearer objects, on an
    OCCLUSION_SAMPLES x OCCLUSION_SAMPLES grid of points (v2x.world.sensor_kernels)."""
    c = np.ascontiguousarray  # as in segments_blocked
    return sensor_kernels.occluded_fraction(
        c(boxes, np.float64), c(distance, np.float64), OCCLUSION_SAMPLES
    )


def detect(
    objects: Objects,
    index: np.ndarray,
    occlusion: np.ndarray,
    boxes: np.ndarray,
    frame: VehicleFrame,
    camera: Camera,
    config: WorldConfig,
    rng: np.random.Generator,
    profile: SensorProfile | None = None,
) -> Detections:
    """Apply misses, false positives, class confusion and depth error to the seen objects;
    `profile` is the vehicle's own sensor (default: the configuration's fixed values)."""
    profile = fixed_profile(config) if profile is None else profile
    centres = frame.to_vehicle(objects.centres[index])
    ray = centres - [0, 0, camera.mount_height]
    distance = np.linalg.norm(ray, axis=1)
    reach = distance / config.max_range_m
    miss = config.miss_near + config.miss_far * reach**2 + config.miss_occluded * occlusion
    miss = miss + profile.extra_miss
    hit = rng.random(len(index)) >= miss
    index, occlusion, boxes, centres, reach = (
        a[hit] for a in (index, occlusion, boxes, centres, reach)
    )
    classes = objects.classes[index].copy()
    confused = rng.random(len(index)) < config.class_confusion
    classes[confused] = [CONFUSABLE[int(c)] for c in classes[confused]]
    confidence = np.clip(
        0.95 - 0.35 * reach - 0.4 * occlusion + rng.normal(0, 0.08, len(index)), 0.2, 1.0
    )
    bearing = np.arctan2(centres[:, 1], centres[:, 0])
    relative_yaw = objects.yaws[index] - frame.yaw - bearing

    # false positives: clutter somewhere in the frustum, usually with low confidence
    fp = int(rng.poisson(profile.false_positives_per_frame))
    half_fov = np.radians(config.hfov_deg) / 2
    fp_bearing = rng.uniform(-0.9 * half_fov, 0.9 * half_fov, fp)
    fp_range = rng.uniform(5.0, config.max_range_m, fp)
    fp_centres = np.stack(
        [fp_range * np.cos(fp_bearing), fp_range * np.sin(fp_bearing), rng.uniform(0.3, 3.0, fp)],
        axis=1,
    )
    fp_classes = rng.integers(0, len(CLASSES), fp)
    fp_groups = np.array(
        [group_offset(c) + rng.integers(GROUPS_PER_CLASS[c]) for c in fp_classes], dtype=np.int64
    )
    fp_pixels = camera.project(fp_centres)
    fp_boxes = np.concatenate([fp_pixels - 10, fp_pixels + 10], axis=1)

    true_positions = np.concatenate([centres, fp_centres])
    return Detections(
        ids=np.concatenate([objects.ids[index], np.full(fp, -1)]).astype(np.int64),
        classes=np.concatenate([classes, fp_classes]).astype(np.int64),
        groups=np.concatenate([objects.groups[index], fp_groups]).astype(np.int64),
        true_positions=true_positions,
        positions=noisy_positions(true_positions, camera.mount_height, profile, rng),
        confidences=np.concatenate([confidence, rng.uniform(0.2, 0.65, fp)]),
        occlusion=np.concatenate([occlusion, np.zeros(fp)]),
        relative_yaw=np.concatenate([relative_yaw, rng.uniform(-np.pi, np.pi, fp)]),
        boxes2d=np.concatenate([boxes, fp_boxes]),
    )


def noisy_positions(
    points: np.ndarray, mount_height: float, profile: SensorProfile, rng: np.random.Generator
) -> np.ndarray:
    """Monocular depth error: mostly along the viewing ray, growing with range."""
    ray = points - [0, 0, mount_height]
    distance = np.linalg.norm(ray, axis=1)
    azimuth = np.arctan2(ray[:, 1], ray[:, 0])
    elevation = np.arcsin(np.clip(ray[:, 2] / np.maximum(distance, 1e-9), -1, 1))
    sigma_b = np.radians(profile.bearing_sigma_deg)
    distance = np.maximum(distance * (1 + rng.normal(0, profile.depth_rel_sigma, len(points))), 0.5)
    azimuth = azimuth + rng.normal(0, sigma_b, len(points))
    elevation = elevation + rng.normal(0, sigma_b, len(points))
    direction = np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=1,
    )
    return direction * distance[:, None] + [0, 0, mount_height]
