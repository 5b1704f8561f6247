"""Negative evidence: a track whose pose says two views overlap, where they never match.

A look-alike alignment can be confirmed by a handful of consistent fixes, and then coast
for as long as both vehicles' odometry stays certain, which is indefinitely when they stand
still. Nothing in the pairwise rules can end it: it is never contradicted by a fix, because
no fix comes. But its pose makes a prediction: placed where the track says, one vehicle's
objects fall in the other's field of view. When a track predicts that at least
`contradiction_min_covisible` objects are in view, and the pair is decided without overlap
`contradiction_frames` times in a row, the views contradict the track: the team stops
using it (nope.team.team). A right track through non-overlap predicts few objects in
view, so it is not struck.
"""

from __future__ import annotations

import numpy as np

from nope.odometry import inverse


def in_view(points: np.ndarray, half_angle_deg: float, reach_m: float) -> np.ndarray:
    """[N] bool: points [N x 2] of a vehicle's frame (x ahead) inside its camera's view."""
    ranges = np.linalg.norm(points, axis=1)
    bearing = np.degrees(np.abs(np.arctan2(points[:, 1], points[:, 0])))
    return (points[:, 0] > 0) & (bearing <= half_angle_deg) & (ranges <= reach_m)


def moved(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points [N x 2] of a frame posed at `pose` [3], in the frame it is posed in."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return points @ np.array([[c, s], [-s, c]]) + pose[:2]


def covisible(
    pose: np.ndarray,
    positions_a: np.ndarray,
    positions_b: np.ndarray,
    half_angle_deg: float,
    reach_m: float,
) -> int:
    """How many objects one view should see of the other's, if b is at `pose` [3] in a's
    frame: b's nodes inside a's view, plus a's nodes inside b's."""
    b_in_a = moved(np.asarray(positions_b, np.float64)[:, :2], pose)
    a_in_b = moved(np.asarray(positions_a, np.float64)[:, :2], inverse(pose))
    seen = in_view(b_in_a, half_angle_deg, reach_m).sum()
    return int(seen + in_view(a_in_b, half_angle_deg, reach_m).sum())
