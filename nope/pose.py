"""Rigid poses: a translation and a unit quaternion (w, x, y, z), Hamilton convention.

A pose `[7]` = (tx, ty, tz, qw, qx, qy, qz) maps points of a child frame into a parent
frame: p_parent = R(q) p_child + t. The teammate's pose in the ego frame therefore moves
the teammate's observed positions onto the ego's.
"""

from __future__ import annotations

import math

import numpy as np


def quaternion_from_yaw(yaw: float | np.ndarray) -> np.ndarray:
    """Rotation about +z by `yaw` radians: [..., 4]."""
    if np.ndim(yaw) == 0:  # Python floats: several times faster than 0-d array arithmetic
        half = 0.5 * float(yaw)
        return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """[..., 4] unit quaternions (w, x, y, z) to [..., 3 x 3] rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    single = q.ndim == 1  # Python floats then: ~10x faster than 0-d array arithmetic
    w, x, y, z = q.tolist() if single else np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    if single:
        return np.array(rows)
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """[3 x 3] rotation matrix to a unit quaternion [4] with w >= 0."""
    # Python floats: numpy scalars cost ~10x more per operation, for the same IEEE results.
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(r, np.float64).tolist()
    # Shepperd's method: pivot on the largest diagonal term for numerical stability.
    trace = r00 + r11 + r22
    candidates = [trace, r00, r11, r22]
    k = candidates.index(max(candidates))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = [(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = [(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s]
    q = np.array(q)
    q /= math.sqrt(q.dot(q))  # np.linalg.norm(q), as it computes it
    return q if q[0] >= 0 else -q


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """[7] pose to a [4 x 4] homogeneous transform."""
    pose = np.asarray(pose, dtype=np.float64)
    t = np.eye(4)
    t[:3, :3] = quaternion_to_matrix(pose[3:7])
    t[:3, 3] = pose[:3]
    return t


def matrix_to_pose(t: np.ndarray) -> np.ndarray:
    """[4 x 4] homogeneous transform to a [7] pose."""
    return np.concatenate([t[:3, 3], matrix_to_quaternion(t[:3, :3])])


def relative_pose(parent_in_world: np.ndarray, child_in_world: np.ndarray) -> np.ndarray:
    """The child's pose in the parent's frame, both given in a common world frame: [7]."""
    t = np.linalg.inv(pose_to_matrix(parent_in_world)) @ pose_to_matrix(child_in_world)
    return matrix_to_pose(t)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a [7] pose to points [N x 3]."""
    r = quaternion_to_matrix(np.asarray(pose)[3:7])
    return np.asarray(points, dtype=np.float64) @ r.T + np.asarray(pose, dtype=np.float64)[:3]


def inverse_transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points [N x 3] of the parent frame into the frame the [7] pose places: R^T (p - t)."""
    pose = np.asarray(pose, dtype=np.float64)
    return (np.asarray(points, dtype=np.float64) - pose[:3]) @ quaternion_to_matrix(pose[3:7])
