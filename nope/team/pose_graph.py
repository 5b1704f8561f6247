"""The team's pose graph at one frame, on GTSAM: every member's pose in the ego frame.

Variables: the pose of every member the kept edges connect to the ego, in the ego frame
(the ego itself is held at the identity by a tight prior). Factors: one
BetweenFactorPose2 per edge, under its covariance and Huber's robust loss. The optimum
(Levenberg-Marquardt, started from the most certain paths) fuses every path to a member,
and GTSAM's marginals give each pose's covariance. Members the edges do not connect to the
ego get no pose: nothing relates their frame to the ego's.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from nope.team.cycles import spanning_tree
from nope.team.edges import DIRECT, Edge
from nope.tracking.se2 import component_covariance, from_pose2, symmetric

ANCHOR_SIGMA = 1e-6  # the ego's own pose in its own frame: known exactly


@dataclass(frozen=True)
class TeamPose:
    """One member's pose in the ego frame at one frame."""

    member: int
    pose: np.ndarray  # [3] x, y (m), yaw (rad) in the ego frame
    covariance: np.ndarray  # [3 x 3] of (x, y, yaw), in the ego frame (component form)
    path: tuple[int, ...]  # the most certain path of kept edges, ego first, member last
    direct: bool  # a kept edge joins it to the ego

    @property
    def via(self) -> int | None:
        """The member before it on the most certain path; None when it is the ego."""
        return None if len(self.path) < 2 else self.path[-2]

    @property
    def position_sigma_m(self) -> float:
        return float(np.sqrt(max(np.linalg.eigvalsh(self.covariance[:2, :2]).max(), 0.0)))

    @property
    def yaw_sigma_deg(self) -> float:
        return float(np.degrees(np.sqrt(max(self.covariance[2, 2], 0.0))))


def key(member: int) -> int:
    return gtsam.symbol("m", member)


def solve(ego: int, edges: list[Edge], robust_threshold: float) -> dict[int, TeamPose]:
    """Every member connected to `ego` by `edges`, with its fused pose; the ego included."""
    tree = spanning_tree(edges, [ego])
    members = _connected(ego, tree)
    used = [e for e in edges if e.a in members and e.b in members]
    initial = gtsam.Values()
    poses = {ego: gtsam.Pose2()}
    for member in sorted(members, key=lambda m: tree.depth[m]):
        link = tree.parent[member]
        if link is not None:
            parent, index = link
            poses[member] = poses[parent].compose(edges[index].walk(parent)[0])
    for member, pose in poses.items():
        initial.insert(key(member), pose)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.PriorFactorPose2(
            key(ego), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, ANCHOR_SIGMA)
        )
    )
    loss = gtsam.noiseModel.mEstimator.Huber.Create(robust_threshold)
    for edge in used:
        noise = gtsam.noiseModel.Gaussian.Covariance(symmetric(edge.tangent_covariance))
        graph.add(
            gtsam.BetweenFactorPose2(
                key(edge.a),
                key(edge.b),
                gtsam.Pose2(*map(float, edge.pose)),
                gtsam.noiseModel.Robust.Create(loss, noise),
            )
        )
    result = initial
    if used:
        result = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    marginals = gtsam.Marginals(graph, result)
    direct = {e.joins(ego) for e in used if e.source == DIRECT and ego in (e.a, e.b)}
    out = {}
    for member in members:
        pose = result.atPose2(key(member))
        tangent = symmetric(marginals.marginalCovariance(key(member)))
        out[member] = TeamPose(
            member,
            from_pose2(pose),
            component_covariance(tangent, pose.theta()),
            _path(member, tree),
            member in direct,
        )
    return out


def _connected(ego: int, tree) -> set[int]:
    """The members whose tree reaches the ego."""
    members = set()
    for member in tree.parent:
        node = member
        while (link := tree.parent[node]) is not None:
            node = link[0]
        if node == ego:
            members.add(member)
    members.add(ego)
    return members


def _path(member: int, tree) -> tuple[int, ...]:
    nodes = [member]
    while (link := tree.parent[nodes[-1]]) is not None:
        nodes.append(link[0])
    return tuple(reversed(nodes))
