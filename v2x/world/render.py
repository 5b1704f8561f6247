"""Render a connected vehicle's camera view with OpenCV.

Painter's algorithm over clipped polygons: road and sidewalk surfaces, building facades and
the objects' 3D boxes coloured by class, drawn far to near. The image serves the
qualitative figures and the packet size of raw-image sharing.
"""

from __future__ import annotations

import cv2
import numpy as np

from v2x.world.sensor import box_corners
from v2x.world.town import CLASSES, Objects
from v2x.world.world import World

# BGR colours per class, in CLASSES order
CLASS_COLOURS = [
    (200, 90, 40),
    (40, 120, 200),
    (30, 180, 230),
    (180, 60, 180),
    (60, 60, 220),
    (40, 200, 40),
    (20, 20, 230),
    (150, 150, 150),
    (40, 140, 40),
    (90, 90, 60),
]
SKY, GROUND, ROAD, SIDEWALK = (235, 206, 170), (90, 130, 90), (70, 70, 70), (160, 160, 160)
BOX_FACES = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
NEAR = 0.2  # metres: polygons are clipped to lie in front of this plane


def clip_near(points_cam: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of one polygon [K x 3] (camera frame) against z >= NEAR."""
    out = []
    for k in range(len(points_cam)):
        a, b = points_cam[k - 1], points_cam[k]
        a_in, b_in = a[2] >= NEAR, b[2] >= NEAR
        if a_in != b_in:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
        if b_in:
            out.append(b)
    return np.array(out).reshape(-1, 3)


def render_view(
    world: World,
    vehicle: int,
    show_ids: bool = False,
    highlight: dict[int, tuple[int, int, int]] | None = None,
) -> np.ndarray:
    """The current camera image [H x W x 3] uint8 BGR of connected vehicle `vehicle`.

    highlight maps object ids to a colour drawn as a thick outline (used by figures)."""
    camera, config = world.camera, world.config
    image = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
    horizon = int(camera.cy)
    image[:horizon], image[horizon:] = SKY, GROUND
    xy, yaw = world.vehicle_state(vehicle)
    polygons: list[tuple[float, np.ndarray, tuple, tuple | None, str | None]] = []

    def add(
        world_points: np.ndarray,
        colour: tuple,
        outline: tuple | None = None,
        label: str | None = None,
        depth_bias: float = 0.0,
    ) -> None:
        cam = camera.to_camera(world.vehicle_frame(vehicle).to_vehicle(world_points))
        cam = clip_near(cam)
        if len(cam) < 3:
            return
        depth = float(np.linalg.norm(cam, axis=1).min())
        if depth > 2.5 * config.max_range_m:
            return
        depth = float(np.linalg.norm(cam, axis=1).mean()) + depth_bias
        uv = np.stack(
            [
                camera.fx * cam[:, 0] / cam[:, 2] + camera.cx,
                camera.fy * cam[:, 1] / cam[:, 2] + camera.cy,
            ],
            axis=1,
        )
        polygons.append((depth, uv, colour, outline, label))

    town = world.town
    bias = {"sidewalk": 2000.0, "road": 1000.0}  # ground surfaces are drawn first
    for kind, outline in town.ground():
        ground = np.concatenate([outline, np.zeros((len(outline), 1))], axis=1)
        add(ground, SIDEWALK if kind == "sidewalk" else ROAD, depth_bias=bias[kind])
    corners, heights = town.footprints()
    for footprint, height in zip(corners, heights):
        x0, y0 = footprint[0]
        shade = 110 + int(60 * ((x0 * 7 + y0 * 13) % 1.0))
        for (ax, ay), (bx, by) in zip(footprint, np.roll(footprint, -1, axis=0)):
            wall = np.array([[ax, ay, 0], [bx, by, 0], [bx, by, height], [ax, ay, height]])
            add(wall, (shade, shade - 10, shade - 25), outline=(60, 60, 60))
    objects: Objects = world.objects()
    rel = objects.centres[:, :2] - xy
    near = np.flatnonzero(
        (np.einsum("ij,ij->i", rel, rel) < (1.5 * config.max_range_m) ** 2)
        & (objects.ids != world.vehicle_object_id(vehicle))
    )
    corners = box_corners(
        Objects(
            *(
                getattr(objects, f)[near]
                for f in ("ids", "classes", "groups", "centres", "yaws", "sizes")
            )
        )
    )
    highlight = highlight or {}
    for k, obj in enumerate(near.tolist()):
        colour = CLASS_COLOURS[int(objects.classes[obj])]
        oid = int(objects.ids[obj])
        outline = highlight.get(oid, tuple(int(c * 0.5) for c in colour))
        for face in BOX_FACES:
            add(corners[k][list(face)], colour, outline)
        if show_ids:
            add(corners[k][[1, 3, 7, 5]], colour, outline, label=str(oid), depth_bias=-0.01)

    for _, uv, colour, outline, label in sorted(polygons, key=lambda p: -p[0]):
        pts = np.round(np.clip(uv, -1e5, 1e5) * 4).astype(np.int32)  # 2 sub-pixel bits
        cv2.fillPoly(image, [pts], colour, lineType=cv2.LINE_AA, shift=2)
        if outline is not None:
            cv2.polylines(image, [pts], True, outline, 1, cv2.LINE_AA, shift=2)
        if label is not None:
            u, v = uv.mean(axis=0)
            if 0 <= u < camera.width and 0 <= v < camera.height:
                cv2.putText(
                    image,
                    label,
                    (int(u), int(v) - 4),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.4,
                    (0, 0, 0),
                    1,
                    cv2.LINE_AA,
                )
    return image


def class_legend() -> list[tuple[str, tuple[int, int, int]]]:
    return list(zip(CLASSES, CLASS_COLOURS))
