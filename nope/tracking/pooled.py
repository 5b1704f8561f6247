"""Multi-frame matching: a first pose from the objects two vehicles shared over a second.

One frame verifies a pose only when the views share three or more objects, and 29 % of
overlapping pairs share one or two. But both vehicles know their own motion, so the
frames of the last second can be laid over one another: the ego's objects of every frame
moved into its frame now by its odometry, the teammate's into the teammate's frame now by
its own. Candidate correspondences of every frame (the network's match probabilities)
then live in one pair of frames, and one rigid motion must explain the true ones of all
of them. Objects shared one or two at a time add up: on the 300 training tracks of
tracks8080, needing four distinct shared objects within one frame caps tracked overlap
accuracy at 0.920; within a window of 10 frames, at 0.969 (`v2x bench
tracking-ceiling`).

`PooledMatcher` keeps each teammate's window and finds that motion by RANSAC:

- hypotheses from two candidates of different objects (a 2-point yaw and translation
  solve), among the most probable candidates;
- each candidate scored by the squared Mahalanobis distance of its residual under both
  points' noise (nope.geometry.PointNoise at capture, turned into the frame of now), an
  inlier within GATE_CHI2_2DOF;
- a hypothesis counts its inliers' *distinct objects*: one object seen in several frames
  lands near one place in both frames of now, and is one piece of evidence, not several;
- the best hypothesis is refit by Gauss-Newton on its inliers, and is a fix when it has
  `min_objects` distinct objects from at least two frames (a single frame is the
  single-frame matcher's to judge).

It is pure: no clock, no I/O; steps and odometry come with every call.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np

from nope.odometry import Odometry, between
from nope.tracking.fixes import fit_information, residual_covariances
from nope.tracking.gating import GATE_CHI2_2DOF, moved

default_conf = {
    "window_steps": 10,  # frames laid over one another: 1 s at 10 Hz
    "min_probability": 0.05,  # a candidate correspondence's match probability
    "candidates_per_frame": 12,  # the most probable candidates of each frame
    "hypothesis_candidates": 40,  # hypotheses come from pairs of this many best candidates
    "min_objects": 4,  # distinct objects a pooled fix needs
    "min_frames": 2,  # frames its inliers come from
    "same_object_m": 2.5,  # inliers this close on both sides are one object
    "min_baseline_m": 3.0,  # a 2-point hypothesis's points at least this far apart
    "refit_iterations": 3,  # Gauss-Newton steps of the refit
}


@dataclass
class _Frame:
    """One frame's candidates: positions in the capture frames, and their covariances."""

    step: int
    ego_points: np.ndarray  # [K x 3] in the ego frame at `step`
    mate_points: np.ndarray  # [K x 3] in the teammate's frame at `step`
    ego_covariances: np.ndarray  # [K x 3 x 3]
    mate_covariances: np.ndarray  # [K x 3 x 3]
    probabilities: np.ndarray  # [K]
    mate_odometry: Odometry


@dataclass(frozen=True)
class PooledFix:
    """A pose from several frames: the teammate in the ego frame at the newest step."""

    pose: np.ndarray  # [3] x, y (m), yaw (rad)
    covariance: np.ndarray  # [3 x 3] (component form)
    objects: int  # distinct objects among the inliers
    frames: int  # frames the inliers come from
    inliers: int  # candidate correspondences within the gate


@dataclass
class _Window:
    frames: list[_Frame] = field(default_factory=list)


def _turn(covariances: np.ndarray, yaw: float) -> np.ndarray:
    """Covariances [K x 3 x 3] of points given in a frame turned by `yaw` from this one."""
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rotation @ covariances @ rotation.T


def _move(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points [K x 3] of a frame posed at `pose` (x, y, yaw), in the frame it is posed in."""
    out = np.array(points, np.float64)
    out[:, :2] = moved(out, pose)
    return out


def two_point_poses(ego: np.ndarray, mate: np.ndarray, first: np.ndarray, second: np.ndarray):
    """The planar motions [H x 3] taking mate points onto ego points for the candidate
    pairs (first[h], second[h]): yaw from the two points' directions, translation from
    their midpoints. ego, mate: [K x 2]."""
    de, dm = ego[second] - ego[first], mate[second] - mate[first]
    yaw = np.arctan2(de[:, 1], de[:, 0]) - np.arctan2(dm[:, 1], dm[:, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    mid_e, mid_m = (ego[first] + ego[second]) / 2, (mate[first] + mate[second]) / 2
    tx = mid_e[:, 0] - (c * mid_m[:, 0] - s * mid_m[:, 1])
    ty = mid_e[:, 1] - (s * mid_m[:, 0] + c * mid_m[:, 1])
    return np.stack([tx, ty, yaw], -1)


def mahalanobis2(
    ego: np.ndarray, mate: np.ndarray, ego_cov: np.ndarray, mate_cov: np.ndarray, poses
) -> np.ndarray:
    """[H x K] squared distance of each candidate's residual R m + t - e under each pose,
    in the covariance C_e + R C_m R^T. ego, mate: [K x 2]; covariances [K x 2 x 2]."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]  # [H x 1]
    rx = c * mate[None, :, 0] - s * mate[None, :, 1] + poses[:, 0:1] - ego[None, :, 0]
    ry = s * mate[None, :, 0] + c * mate[None, :, 1] + poses[:, 1:2] - ego[None, :, 1]
    mxx, mxy, myy = mate_cov[None, :, 0, 0], mate_cov[None, :, 0, 1], mate_cov[None, :, 1, 1]
    # R C R^T for a 2 x 2 symmetric C
    a = c * c * mxx - 2 * c * s * mxy + s * s * myy + ego_cov[None, :, 0, 0]
    b = c * s * (mxx - myy) + (c * c - s * s) * mxy + ego_cov[None, :, 0, 1]
    d = s * s * mxx + 2 * c * s * mxy + c * c * myy + ego_cov[None, :, 1, 1]
    return (d * rx * rx - 2 * b * rx * ry + a * ry * ry) / (a * d - b * b)


def distinct_objects(ego: np.ndarray, mate: np.ndarray, same_m: float) -> int:
    """How many objects the inlier candidates [K x 2] (both frames of now) stand for: two
    within `same_m` of each other on both sides are one, and so is a chain of them."""
    k = len(ego)
    if k == 0:
        return 0
    near = (np.linalg.norm(ego[:, None] - ego[None], axis=-1) <= same_m) & (
        np.linalg.norm(mate[:, None] - mate[None], axis=-1) <= same_m
    )
    label = np.arange(k)
    for _ in range(k):  # connected components by label propagation
        merged = np.where(near, label[None, :], k).min(axis=1)
        if np.array_equal(merged, label):
            break
        label = merged
    return len(np.unique(label))


class PooledMatcher:
    """Each teammate's window of frames, and the pooled fix over it."""

    def __init__(self, conf: dict | None = None) -> None:
        unknown = sorted(set(conf or {}) - set(default_conf))
        if unknown:
            raise ValueError(f"unknown multi-frame matching setting {unknown[0]!r}")
        self.conf = {**default_conf, **(conf or {})}
        self._windows: dict[Hashable, _Window] = {}

    def forget(self, teammate: Hashable) -> None:
        self._windows.pop(teammate, None)

    def add(
        self,
        teammate: Hashable,
        step: int,
        ego_points: np.ndarray,
        mate_points: np.ndarray,
        ego_covariances: np.ndarray,
        mate_covariances: np.ndarray,
        match_probs: np.ndarray | None,
        mate_odometry: Odometry | None,
    ) -> None:
        """One frame of the pair: both graphs' positions [N x 3], [M x 3], their
        covariances, NOPE's match probabilities [N x M] and the teammate's odometry of
        `step`. A frame without probabilities or odometry empties the window: it cannot be
        laid over the others."""
        window = self._windows.setdefault(teammate, _Window())
        if match_probs is None or mate_odometry is None or not np.size(match_probs):
            window.frames.clear()
            return
        newest = window.frames[-1].mate_odometry if window.frames else None
        if newest is not None and newest.reference_step != mate_odometry.reference_step:
            window.frames.clear()  # a new odometry reference: the old frames cannot be moved
        probs = np.asarray(match_probs, np.float64)
        order = np.argsort(probs, axis=None)[::-1][: self.conf["candidates_per_frame"]]
        rows, cols = np.unravel_index(order, probs.shape)
        keep = probs[rows, cols] >= self.conf["min_probability"]
        rows, cols = rows[keep], cols[keep]
        window.frames.append(
            _Frame(
                step,
                np.asarray(ego_points, np.float64)[rows],
                np.asarray(mate_points, np.float64)[cols],
                np.asarray(ego_covariances, np.float64)[rows],
                np.asarray(mate_covariances, np.float64)[cols],
                probs[rows, cols],
                mate_odometry,
            )
        )
        oldest = step - self.conf["window_steps"] + 1
        window.frames = [f for f in window.frames if f.step >= oldest]

    def fix(self, teammate: Hashable, step: int, ego_poses) -> PooledFix | None:
        """The pooled fix at `step` (the newest frame added), or None. `ego_poses(s)` gives
        the ego's dead-reckoned pose (x, y, yaw) at step s, or None without it."""
        window = self._windows.get(teammate)
        if window is None or not window.frames or window.frames[-1].step != step:
            return None
        now_ego, now_mate = ego_poses(step), window.frames[-1].mate_odometry.pose
        if now_ego is None:
            return None
        parts = []
        for index, frame in enumerate(window.frames):
            then_ego = ego_poses(frame.step)
            if then_ego is None or not len(frame.probabilities):
                continue
            ego_motion = between(now_ego, then_ego)  # the ego then, in its frame now
            mate_motion = between(now_mate, frame.mate_odometry.pose)
            parts.append(
                (
                    _move(frame.ego_points, ego_motion),
                    _move(frame.mate_points, mate_motion),
                    _turn(frame.ego_covariances, ego_motion[2]),
                    _turn(frame.mate_covariances, mate_motion[2]),
                    frame.probabilities,
                    np.full(len(frame.probabilities), index),
                )
            )
        if len({int(p[5][0]) for p in parts}) < self.conf["min_frames"]:
            return None
        ego, mate, ego_cov, mate_cov, probs, frame_of = (np.concatenate(x) for x in zip(*parts))
        return self._ransac(ego, mate, ego_cov, mate_cov, probs, frame_of)

    def _ransac(self, ego, mate, ego_cov, mate_cov, probs, frame_of) -> PooledFix | None:
        c = self.conf
        e2, m2 = ego[:, :2], mate[:, :2]
        best = np.argsort(probs)[::-1][: c["hypothesis_candidates"]]
        first, second = np.triu_indices(len(best), 1)
        first, second = best[first], best[second]
        # two points of one object, or too close together, fix no yaw
        baseline = np.linalg.norm(m2[second] - m2[first], axis=1)
        stretch = np.abs(np.linalg.norm(e2[second] - e2[first], axis=1) - baseline)
        usable = (baseline >= c["min_baseline_m"]) & (stretch <= 0.2 * baseline + 1.0)
        first, second = first[usable], second[usable]
        if not len(first):
            return None
        poses = two_point_poses(e2, m2, first, second)
        inliers = mahalanobis2(e2, m2, ego_cov[:, :2, :2], mate_cov[:, :2, :2], poses)
        inliers = inliers <= GATE_CHI2_2DOF
        # rank by probability mass first, then count distinct objects of the best few
        mass = inliers @ probs
        chosen, chosen_objects = None, 0
        for h in np.argsort(mass)[::-1][:8]:
            members = np.flatnonzero(inliers[h])
            objects = distinct_objects(e2[members], m2[members], c["same_object_m"])
            if objects > chosen_objects:
                chosen, chosen_objects = h, objects
        if chosen is None or chosen_objects < c["min_objects"]:
            return None
        pose, members = poses[chosen], np.flatnonzero(inliers[chosen])
        try:
            return self._refine(pose, members, ego, mate, ego_cov, mate_cov, frame_of)
        except np.linalg.LinAlgError:  # inliers that fix no yaw
            return None

    def _refine(self, pose, members, ego, mate, ego_cov, mate_cov, frame_of):
        c = self.conf
        e2, m2 = ego[:, :2], mate[:, :2]
        for _ in range(c["refit_iterations"]):
            pose, information = self._refit(pose, e2[members], mate[members], ego_cov[members],
                                            mate_cov[members])  # fmt: skip
            again = mahalanobis2(e2, m2, ego_cov[:, :2, :2], mate_cov[:, :2, :2], pose[None])
            members = np.flatnonzero(again[0] <= GATE_CHI2_2DOF)
            if len(members) < 2:
                return None
        objects = distinct_objects(e2[members], m2[members], c["same_object_m"])
        frames = len(np.unique(frame_of[members]))
        if objects < c["min_objects"] or frames < c["min_frames"]:
            return None
        _, information = self._refit(pose, e2[members], mate[members], ego_cov[members],
                                     mate_cov[members])  # fmt: skip
        covariance = np.linalg.inv(information)
        # An object seen in n frames enters n times, with errors that are nearly the same
        # each time: count the information once per object, not once per sighting.
        covariance *= len(members) / objects
        return PooledFix(pose, 0.5 * (covariance + covariance.T), objects, frames, len(members))

    @staticmethod
    def _refit(pose, ego2, mate3, ego_cov, mate_cov):
        """One Gauss-Newton step on the inliers, and the information at the result."""
        noise = residual_covariances(ego_cov, mate_cov, float(pose[2]))
        jacobians, weights, information = fit_information(mate3, pose, noise)
        residual = moved(mate3, pose) - ego2
        gradient = np.einsum("kai,kab,kb->i", jacobians, weights, residual)
        pose = pose - np.linalg.solve(information, gradient)
        noise = residual_covariances(ego_cov, mate_cov, float(pose[2]))
        _, _, information = fit_information(mate3, pose, noise)
        return pose, information
