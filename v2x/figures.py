"""Figures of a dataset pair: both camera views with correspondence lines, and a bird's-eye
view of the ego, the teammate's true pose and (when given) its estimate."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from nope.dataset import Dataset, DatasetError
from nope.pose import quaternion_to_matrix
from v2x.world import DatasetConfig, World
from v2x.world.render import render_view
from v2x.world.sensor import Camera

GREEN, RED, GREY = (40, 180, 40), (40, 40, 220), (120, 120, 120)


def rebuild_world(dataset: Dataset, shard_index: int, step: int) -> World:
    """Replay the town a shard came from up to `step` (the world is deterministic)."""
    entry = dataset.shard_entries[shard_index]
    if "town_seed" not in entry or "config" not in dataset.meta:
        raise DatasetError(
            f"{dataset.path}: shard {entry['file']} names no town_seed, so its "
            "world cannot be rendered (datasets converted from recordings)"
        )
    config = DatasetConfig.from_dict(dataset.meta["config"])
    world = World(config.world, int(entry["town_seed"]))
    world.step(step)
    return world


def pair_figure(
    dataset: Dataset, k: int, matches: np.ndarray | None = None, estimate: np.ndarray | None = None
) -> np.ndarray:
    """A BGR image: ego view | teammate view on top, bird's-eye view below.

    matches [K x 2] (ego node, mate node) are drawn green when true and red when wrong;
    without them the true correspondences are drawn. estimate [7] is a teammate pose."""
    shard_index, local = dataset.locate(k)
    shard = dataset.shard(shard_index)
    pair = shard.pair(local)
    ego_view, mate_view = (int(v) for v in shard.arrays["pair_views"][local])
    step = int(shard.arrays["view_step"][ego_view])
    world = rebuild_world(dataset, shard_index, step)
    vehicles = [int(shard.arrays["view_vehicle"][v]) for v in (ego_view, mate_view)]
    images = [render_view(world, v) for v in vehicles]
    camera = world.camera
    true_sets = [shard.arrays["true_positions"][shard.view_slice(v)] for v in (ego_view, mate_view)]
    pixels = [camera.project(p) for p in true_sets]
    top = np.concatenate(images, axis=1)
    truth = {tuple(m) for m in pair.correspondences().tolist()}
    drawn = pair.correspondences() if matches is None else np.asarray(matches).reshape(-1, 2)
    for i, j in drawn.tolist():
        colour = GREEN if (i, j) in truth else RED
        a = tuple(int(x) for x in pixels[0][i])
        b = (int(pixels[1][j][0]) + camera.width, int(pixels[1][j][1]))
        cv2.circle(top, a, 5, colour, -1, cv2.LINE_AA)
        cv2.circle(top, b, 5, colour, -1, cv2.LINE_AA)
        cv2.line(top, a, b, colour, 2, cv2.LINE_AA)
    label = f"pair {k}: overlap={pair.overlap} true matches={len(truth)}"
    cv2.putText(top, label, (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2, cv2.LINE_AA)
    bev = birds_eye(
        pair.ego.positions,
        pair.mate.positions,
        pair.relative_pose,
        estimate,
        width=top.shape[1],
        height=480,
        camera=camera,
    )
    return np.concatenate([top, bev], axis=0)


def birds_eye(
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    true_pose: np.ndarray,
    estimate: np.ndarray | None,
    width: int,
    height: int,
    camera: Camera,
) -> np.ndarray:
    """Top view in the ego frame: ego (blue), teammate at its true pose (green) with its
    observed objects moved by that pose, and the estimated pose (red) when given."""
    image = np.full((height, width, 3), 245, dtype=np.uint8)
    poses = [true_pose] + ([estimate] if estimate is not None else [])
    spots = np.concatenate([ego_points[:, :2], [[0, 0]]] + [p[None, :2] for p in poses])
    centre = (spots.min(axis=0) + spots.max(axis=0)) / 2
    span = max(float(np.ptp(spots, axis=0).max()), 20.0) * 1.15
    scale = min(width, height) / span

    def px(xy: np.ndarray) -> tuple[int, int]:
        # ego x (forward) points up the image, ego y (left) points left
        return (
            int(width / 2 - (xy[1] - centre[1]) * scale),
            int(height / 2 - (xy[0] - centre[0]) * scale),
        )

    def vehicle(pose: np.ndarray, colour: tuple) -> None:
        r = quaternion_to_matrix(pose[3:7])[:2, :2]
        outline = np.array([[2.5, 0.0], [-2.0, 1.0], [-2.0, -1.0]]) * 1.6
        pts = np.array([px(pose[:2] + r @ p) for p in outline], dtype=np.int32)
        cv2.fillPoly(image, [pts], colour, cv2.LINE_AA)
        half_fov = np.arctan(camera.cx / camera.fx)
        for side in (-1, 1):
            ray = r @ np.array([np.cos(side * half_fov), np.sin(side * half_fov)]) * 30
            cv2.line(image, px(pose[:2]), px(pose[:2] + ray), colour, 1, cv2.LINE_AA)

    for metres in np.arange(np.floor((centre.min() - span) / 10) * 10, centre.max() + span, 10):
        u, v = px(np.array([metres, metres]))
        cv2.line(image, (u, 0), (u, height), (225, 225, 225), 1)
        cv2.line(image, (0, v), (width, v), (225, 225, 225), 1)
    rotation = quaternion_to_matrix(true_pose[3:7])
    moved = mate_points @ rotation.T + true_pose[:3]
    for p in ego_points:
        cv2.circle(image, px(p[:2]), 4, (200, 100, 30), -1, cv2.LINE_AA)
    for p in moved:
        cv2.circle(image, px(p[:2]), 4, GREEN, 1, cv2.LINE_AA)
    vehicle(np.array([0, 0, 0, 1, 0, 0, 0.0]), (200, 100, 30))
    vehicle(np.asarray(true_pose), GREEN)
    if estimate is not None:
        vehicle(np.asarray(estimate), RED)
    cv2.putText(
        image,
        "ego (blue), teammate true (green), estimate (red); 10 m grid",
        (12, 24),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.6,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    return image


def write_png(path: str | Path, image: np.ndarray) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")
