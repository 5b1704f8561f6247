"""Gravity-aligned geometry: both frames levelled by what each IMU says is up.

On a slope a vehicle's frame tilts with the road. Two vehicles on different grades see the
same objects in frames that differ by a roll and a pitch as well as a yaw. The geometric
pose is planar: its 2-point solver fits a yaw and a translation. So its rotation error
cannot fall below the true relative tilt. A 3-point 6-DoF solver is badly conditioned in
roll and pitch, because road objects are nearly coplanar. But every vehicle knows gravity:
at rest or in steady motion its accelerometer measures the up direction in its own frame
to a few hundredths of a degree.

So a sender declares its up vector (`graph.up`, a unit [3] with positive z). The receiver
rotates each side's positions by a levelling rotation L, the smallest rotation taking that
side's up to +z. Both point sets then share the world's vertical, and the planar solver
fits what is left, a yaw and a translation: L_e p_e = Rz(psi) L_m p_m + t. The full pose is
R = L_e^T Rz(psi) L_m and t_full = L_e^T t.
"""

from __future__ import annotations

import math

import numpy as np

from nope.pose import matrix_to_quaternion, quaternion_to_matrix

# A declaration may tilt up to 30 degrees from the frame's z axis: steeper than any road.
MAX_TILT_DEG = 30.0


def up_problem(up: np.ndarray) -> str | None:
    """Why `up` [3] is not a declarable up vector, or None."""
    up = np.asarray(up, np.float64)
    if up.shape != (3,) or not np.isfinite(up).all():
        return "declared up must be 3 finite numbers"
    if abs(float(np.linalg.norm(up)) - 1.0) > 1e-3:
        return f"declared up must be a unit vector, its norm is {np.linalg.norm(up):.4g}"
    if up[2] < math.cos(math.radians(MAX_TILT_DEG)):
        return f"declared up tilts more than {MAX_TILT_DEG:g} degrees from the frame's z axis"
    return None


def levelling(up: np.ndarray | None) -> np.ndarray:
    """The smallest rotation [3 x 3] taking unit `up` to +z (the identity for None)."""
    if up is None:
        return np.eye(3)
    u = np.asarray(up, np.float64) / np.linalg.norm(up)
    axis = np.cross(u, [0.0, 0.0, 1.0])  # |axis| = sin(angle)
    s, c = float(np.linalg.norm(axis)), float(u[2])
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * skew + (1 - c) * skew @ skew  # Rodrigues


def unlevel_pose(pose: np.ndarray, ego_level: np.ndarray, mate_level: np.ndarray) -> np.ndarray:
    """The pose [7] between the original frames, from one between the levelled ones."""
    rotation = ego_level.T @ quaternion_to_matrix(pose[3:7]) @ mate_level
    translation = ego_level.T @ np.asarray(pose[:3], np.float64)
    return np.concatenate([translation, matrix_to_quaternion(rotation)])
