"""Relative poses between team members, and what a chain of them composes to.

An edge is what one pairwise track knows at one frame: member b's pose in member a's frame,
with its covariance. Members are the vehicles' indices (the ego is one of them). A chain of
edges composes by the usual Pose2 product; its covariance follows to first order, each
edge's right perturbation carried to the end of the chain by the adjoint of what follows it
(nope.tracking.se2.transport).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from nope.tracking.se2 import symmetric, tangent_covariance, to_pose2, transport

DIRECT = "direct"  # an edge of the ego's own tracks: the ego and a teammate
RELAYED = "teammates"  # an edge between two teammates, matched by the ego on their graphs


@dataclass(frozen=True)
class Edge:
    """Member b in member a's frame, from a pairwise track."""

    a: int
    b: int
    pose: np.ndarray  # [3] x, y (m), yaw (rad) of b in a's frame
    covariance: np.ndarray  # [3 x 3] of (x, y, yaw), in a's frame (component form)
    source: str  # DIRECT or RELAYED
    support: int  # fixes fused into the track behind it

    @property
    def tangent_covariance(self) -> np.ndarray:
        """GTSAM's form: a right perturbation of the measured Pose2."""
        return tangent_covariance(self.covariance, float(self.pose[2]))

    def joins(self, node: int) -> int:
        """The other end of the edge from `node`."""
        return self.b if node == self.a else self.a

    def walk(self, start: int) -> tuple[gtsam.Pose2, np.ndarray]:
        """The motion from `start` to the other end, with its tangent covariance."""
        z, covariance = to_pose2(self.pose), self.tangent_covariance
        if start == self.a:
            return z, covariance
        # (Z exp(xi))^-1 = exp(-xi) Z^-1 = Z^-1 exp(-Ad(Z) xi)
        adjoint = z.AdjointMap()
        return z.inverse(), adjoint @ covariance @ adjoint.T


def compose_walk(start: int, edges: list[Edge]) -> tuple[gtsam.Pose2, np.ndarray, int]:
    """The motion along `edges` walked in order from `start`, its tangent covariance, and
    the node it ends at."""
    total, covariance, node = gtsam.Pose2(), np.zeros((3, 3)), start
    for edge in edges:
        motion, noise = edge.walk(node)
        # T exp(xi) Z exp(eta) = T Z exp(Ad(Z^-1) xi + eta)
        covariance = transport(covariance, motion) + noise
        total, node = total.compose(motion), edge.joins(node)
    return total, symmetric(covariance), node
