"""The bird's-eye panel of a pair figure: the ego's frame seen from above, ahead to the right.

It shows the ego, the teammate at its true pose and where a model puts it, both vehicles'
fields of view and detected objects, and the town's buildings. The limits cover both
vehicles and every object with a margin at one scale on both axes (`birds_eye_limits`), so
the teammate is never clipped; an estimate far outside is pointed at from the edge.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Polygon

from nope.pose import inverse_transform_points, quaternion_to_matrix, transform_points
from v2x.palette import PALETTE
from v2x.world.sensor import Camera

MIN_BEV_SPAN_M = 40.0  # the bird's-eye view never zooms in further than this
VEHICLE_MIN_PX = 24.0  # a vehicle glyph is at least this long on screen


def yaw_of(pose: np.ndarray) -> float:
    """Heading (radians) of a [7] pose's x axis in the ground plane."""
    forward = quaternion_to_matrix(np.asarray(pose)[3:7])[:2, 0]
    return float(np.arctan2(forward[1], forward[0]))


def buildings_in_ego_frame(corners: np.ndarray, ego_pose_in_town: np.ndarray) -> np.ndarray:
    """[B x 4 x 2] the town's building footprints (Town.footprints' corners [B x 4 x 2]) in
    the ego's frame."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    flat = np.concatenate([corners.reshape(-1, 2), np.zeros((len(corners) * 4, 1))], axis=1)
    return inverse_transform_points(ego_pose_in_town, flat)[:, :2].reshape(-1, 4, 2)


def birds_eye_limits(
    spots: np.ndarray, box_px: tuple[float, float]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """x (ahead) and y (left) limits that show every spot [N x 2] with a margin, at one
    scale on both axes, filling a box of (width, height) pixels."""
    spots = np.asarray(spots, dtype=np.float64).reshape(-1, 2)
    low, high = spots.min(axis=0), spots.max(axis=0)
    centre = (low + high) / 2
    margin = 0.08 * float(np.max(high - low)) + 6.0  # metres on every side
    span = np.maximum(high - low + 2 * margin, MIN_BEV_SPAN_M * np.array([1.0, 0.5]))
    metres_per_px = max(span[0] / box_px[0], span[1] / box_px[1])
    half = np.array(box_px, dtype=np.float64) * metres_per_px / 2
    return (
        (centre[0] - half[0], centre[0] + half[0]),
        (centre[1] - half[1], centre[1] + half[1]),
    )


def vehicle_outline(pose: np.ndarray, length_m: float) -> np.ndarray:
    """[5 x 2] an arrow-nosed box of the vehicle at a [7] pose, nose forward."""
    half_width = 0.45 * length_m / 2
    shape = np.array(
        [
            [length_m / 2, 0.0],
            [length_m / 4, half_width],
            [-length_m / 2, half_width],
            [-length_m / 2, -half_width],
            [length_m / 4, -half_width],
        ]
    )
    rotation = quaternion_to_matrix(np.asarray(pose)[3:7])[:2, :2]
    return np.asarray(pose)[:2] + shape @ rotation.T


def field_of_view(pose: np.ndarray, camera: Camera, range_m: float) -> np.ndarray:
    """[K x 2] the camera's ground-plane field of view, a wedge out to `range_m`."""
    half_fov = float(np.arctan(camera.cx / camera.fx))
    angles = yaw_of(pose) + np.linspace(-half_fov, half_fov, 24)
    arc = np.asarray(pose)[:2] + range_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.concatenate([np.asarray(pose)[None, :2], arc])


def birds_eye(
    axes: Axes,
    ego_points: np.ndarray,
    mate_points: np.ndarray,
    true_pose: np.ndarray,
    estimate: np.ndarray | None,
    camera: Camera,
    buildings: np.ndarray | None = None,
    view_range_m: float = 80.0,
) -> None:
    """Top view in the ego frame, ahead to the right and left up: the ego, the teammate at
    its true pose with the objects it detects (mate_points [M x 3], its frame) moved there,
    the objects the ego detects (ego_points [N x 3]), the estimate when given, buildings.

    The limits cover both vehicles and all objects with a margin (birds_eye_limits); an
    estimate far outside that is pointed at from the panel's edge instead."""
    true_pose = np.asarray(true_pose, dtype=np.float64)
    moved = transform_points(true_pose, mate_points)
    spots = [np.zeros((1, 2)), true_pose[None, :2], ego_points[:, :2], moved[:, :2]]
    base = np.concatenate(spots)
    reach = max(float(np.ptp(base, axis=0).max()), 50.0)
    estimate_shown = estimate is not None and bool(
        np.all(np.isfinite(estimate))
        and np.all(np.abs(estimate[:2] - (base.min(0) + base.max(0)) / 2) < reach)
    )
    if estimate_shown:
        spots.append(np.asarray(estimate)[None, :2])
    bbox = axes.get_position()
    figure_px = axes.figure.get_size_inches() * axes.figure.dpi
    box_px = (bbox.width * figure_px[0], bbox.height * figure_px[1])
    xlim, ylim = birds_eye_limits(np.concatenate(spots), box_px)
    metres_per_px = (xlim[1] - xlim[0]) / box_px[0]
    length_m = max(4.5, VEHICLE_MIN_PX * metres_per_px)

    axes.set_facecolor("white")
    if buildings is not None:
        for footprint in buildings:
            axes.add_patch(
                Polygon(footprint, closed=True, facecolor=PALETTE["building"], edgecolor="none")
            )
    ego_pose = np.array([0, 0, 0, 1, 0, 0, 0.0])
    for pose, key in ((ego_pose, "ego"), (true_pose, "teammate")):
        wedge = field_of_view(pose, camera, view_range_m)
        axes.plot(*wedge[[1, 0, -1]].T, color=PALETTE[key], linewidth=1.0, alpha=0.6, zorder=3)
    axes.scatter(
        moved[:, 0],
        moved[:, 1],
        s=110,
        facecolors="none",
        edgecolors=PALETTE["teammate"],
        linewidths=1.4,
        zorder=4,
    )
    axes.scatter(
        ego_points[:, 0],
        ego_points[:, 1],
        s=30,
        color=PALETTE["ego"],
        edgecolors="white",
        linewidths=0.5,
        zorder=5,
    )
    label_style = {"fontsize": 12, "fontweight": "bold", "textcoords": "offset points"}
    white_box = {"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "lw": 0}
    vehicles = [(ego_pose, "ego", "ego", (-14, -4), "right")]
    vehicles.append((true_pose, "teammate", "teammate (true)", (0, 16), "center"))
    if estimate_shown:
        vehicles.append((np.asarray(estimate), "estimate", "estimate", (0, -30), "center"))
    for pose, key, name, offset, align in vehicles:
        axes.add_patch(
            Polygon(
                vehicle_outline(pose, length_m),
                closed=True,
                facecolor=PALETTE[key],
                edgecolor="white",
                linewidth=1.0,
                alpha=0.9 if key == "estimate" else 1.0,
                zorder=7 if key == "estimate" else 6,
            )
        )
        axes.annotate(
            name,
            pose[:2],
            xytext=offset,
            ha=align,
            color=PALETTE[key],
            bbox=white_box,
            zorder=8,
            **label_style,
        )
    if estimate is not None and not estimate_shown:
        off_panel_pointer(axes, np.asarray(estimate), true_pose, xlim, ylim)
    axes.set_xlim(*xlim)
    axes.set_ylim(*ylim)
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_xlabel("metres ahead of the ego", fontsize=12)
    axes.set_ylabel("metres to the ego's left", fontsize=12)
    axes.tick_params(labelsize=11)
    axes.grid(True, color="#E8E8E8", linewidth=0.8)
    axes.set_axisbelow(True)


def off_panel_pointer(
    axes: Axes,
    estimate: np.ndarray,
    true_pose: np.ndarray,
    xlim: tuple[float, float],
    ylim: tuple[float, float],
) -> None:
    """An arrow from the panel's centre towards an estimate too far away to show."""
    centre = np.array([np.mean(xlim), np.mean(ylim)])
    direction = estimate[:2] - centre
    if not np.all(np.isfinite(direction)) or not np.any(direction):
        return
    half = np.array([xlim[1] - xlim[0], ylim[1] - ylim[0]]) / 2 * 0.9
    tip = centre + direction * float(np.min(half / np.maximum(np.abs(direction), 1e-9)))
    distance = float(np.linalg.norm(estimate[:3] - true_pose[:3]))
    axes.annotate(
        f"estimate off the panel, {distance:.0f} m from the truth",
        tip,
        xytext=centre + (tip - centre) * 0.6,
        color=PALETTE["estimate"],
        fontsize=12,
        fontweight="bold",
        ha="center",
        arrowprops={"arrowstyle": "-|>", "color": PALETTE["estimate"], "lw": 2},
        zorder=8,
    )
