"""Learning-free baselines that run on the same graphs as NOPE."""

from __future__ import annotations

import numpy as np

from nope.geometry import ransac_pose
from nope.graph import ObservationGraph
from nope.matching import hungarian_matches
from nope.pose import matrix_to_quaternion


def appearance_similarity(ego: ObservationGraph, mate: ObservationGraph) -> np.ndarray:
    """Cosine similarity of the node features [N x M] (features are unit norm)."""
    if ego.num_nodes == 0 or mate.num_nodes == 0:
        return np.zeros((ego.num_nodes, mate.num_nodes), dtype=np.float32)
    return ego.features @ mate.features.T


def appearance_matches(
    ego: ObservationGraph, mate: ObservationGraph, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Thresholded Hungarian matching on feature cosine similarity: ([K x 2], scores [K])."""
    return hungarian_matches(appearance_similarity(ego, mate), threshold)


def geometric_pose(
    ego: ObservationGraph, mate: ObservationGraph, matches: np.ndarray, scores: np.ndarray
) -> np.ndarray | None:
    """Rigid RANSAC pose of the teammate from matched 3D positions, None when it fails."""
    if len(matches) < 3:
        return None
    result = ransac_pose(mate.positions[matches[:, 1]], ego.positions[matches[:, 0]], scores)
    return result.pose if result.success else None


def essential_matrix_pose(
    ego: ObservationGraph,
    mate: ObservationGraph,
    matches: np.ndarray,
    camera_matrix: np.ndarray,
    camera_height: float,
    true_distance: float | None = None,
) -> np.ndarray | None:
    """The paper's procedure for its graph-matching baselines: object centres in the image,
    essential matrix with RANSAC (cv2.findEssentialMat) and its decomposition
    (cv2.recoverPose). Monocular geometry cannot recover scale, so the unit translation is
    scaled by `true_distance` when given (an oracle, generous to the baseline) and left at
    unit length otherwise. Needs 5 matches. Returns the teammate pose in the ego frame."""
    import cv2

    if len(matches) < 5:
        return None
    pixels = [
        _pixels(g.positions[idx], camera_matrix, camera_height)
        for g, idx in ((ego, matches[:, 0]), (mate, matches[:, 1]))
    ]
    essential, inliers = cv2.findEssentialMat(
        pixels[1], pixels[0], camera_matrix, method=cv2.RANSAC, prob=0.999, threshold=2.0
    )
    if essential is None or essential.shape != (3, 3):
        return None
    _, rotation, translation, _ = cv2.recoverPose(
        essential, pixels[1], pixels[0], camera_matrix, mask=inliers
    )
    # recoverPose maps mate-camera points into the ego camera: x_ego = R x_mate + t (camera
    # axes). The teammate's pose in the ego vehicle frame follows by changing axes.
    axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera -> vehicle
    r_vehicle = axes @ rotation @ axes.T
    t_vehicle = axes @ translation.ravel()
    t_vehicle = t_vehicle / max(np.linalg.norm(t_vehicle), 1e-12)
    t_vehicle *= true_distance if true_distance is not None else 1.0
    mount = np.array([0.0, 0.0, camera_height])
    t_vehicle = t_vehicle + mount - r_vehicle @ mount  # both cameras sit at the same height
    return np.concatenate([t_vehicle, matrix_to_quaternion(r_vehicle)])


def _pixels(points: np.ndarray, camera_matrix: np.ndarray, camera_height: float) -> np.ndarray:
    """Vehicle-frame points [K x 3] to pixels [K x 2] of a forward camera at camera_height."""
    camera = np.stack([-points[:, 1], camera_height - points[:, 2], points[:, 0]], axis=1)
    depth = np.maximum(camera[:, 2:3], 1e-3)
    return (camera[:, :2] / depth * np.diag(camera_matrix)[:2] + camera_matrix[:2, 2]).astype(
        np.float64
    )
