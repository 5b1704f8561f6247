"""The ego's own odometry, step by step, as one dead-reckoned chain.

The tracker expresses every teammate in the frame of the ego's dead reckoning (nope.tracking,
"The formulation"), so it needs the ego's dead-reckoned pose at every step a packet names,
and the ego's motion, with its covariance, between any two such steps (nope.tracking.motion).

When the ego's odometry changes its reference, the new reference frame is placed where the
chain has the ego at the reference step. When the chain never saw that step, it is placed
where the ego's last twist would have taken it, and the guess's covariance
(nope.tracking.motion.guessed_motion) is added to every motion that spans it. The chain is
therefore continuous, in the frame of its first reading's reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from nope.odometry import Odometry, between, compose, rotate_covariance
from nope.tracking.config import TrackerConfig
from nope.tracking.motion import Twist, guessed_motion, odometry_covariance
from nope.tracking.se2 import (
    component_covariance,
    symmetric,
    tangent_covariance,
    to_pose2,
)


@dataclass(frozen=True)
class ChainPose:
    """The ego at one step, in the chain's frame."""

    pose: np.ndarray  # [3]
    guessed: np.ndarray  # [3 x 3] what guessed stitches added before it, in the chain frame


class EgoDeadReckoning:
    """The ego's readings, chained into one frame."""

    def __init__(self, conf: TrackerConfig) -> None:
        self.conf = conf
        self._chain: dict[int, ChainPose] = {}
        self._last_step: int | None = None
        self._reference: int | None = None  # the reference step of the newest raw reading
        self._anchor = ChainPose(np.zeros(3), np.zeros((3, 3)))  # that reference's frame

    @property
    def newest_step(self) -> int | None:
        return self._last_step

    @property
    def oldest_step(self) -> int | None:
        """The oldest step the chain still holds (older ones were forgotten)."""
        return min(self._chain) if self._chain else None

    def has(self, step: int) -> bool:
        return step in self._chain

    def add(self, odometry: Odometry) -> None:
        """The ego's reading at odometry.step; steps must increase."""
        if self._last_step is not None and odometry.step <= self._last_step:
            raise ValueError(
                f"ego odometry of step {odometry.step} after step {self._last_step}: "
                "steps must increase"
            )
        if self._reference is not None and odometry.reference_step != self._reference:
            self._anchor = self._place_reference(odometry.reference_step)
        pose = compose(self._anchor.pose, odometry.pose)
        self._chain[odometry.step] = ChainPose(pose, self._anchor.guessed)
        self._reference, self._last_step = odometry.reference_step, odometry.step

    def _place_reference(self, reference_step: int) -> ChainPose:
        """The ego's pose at `reference_step`, in the chain."""
        known = self._chain.get(reference_step)
        if known is not None:
            return known
        last = self._chain[self._last_step]
        previous = self._chain.get(self._last_step - 1)
        twist = None
        if previous is not None:
            twist = Twist.of(
                *self.increment(self._last_step - 1, self._last_step), self.conf.step_seconds
            )
        seconds = (reference_step - self._last_step) * self.conf.step_seconds
        motion, tangent = guessed_motion(twist, seconds, self.conf)
        guess = np.array([motion.x(), motion.y(), motion.theta()])
        in_chain = rotate_covariance(component_covariance(tangent, guess[2]), -float(last.pose[2]))
        return ChainPose(compose(last.pose, guess), symmetric(last.guessed + in_chain))

    def pose(self, step: int) -> gtsam.Pose2:
        """The ego's dead-reckoned pose at `step` in the chain's frame."""
        return to_pose2(self._chain[step].pose)

    def increment(self, start: int, end: int) -> tuple[gtsam.Pose2, np.ndarray]:
        """The ego's motion from `start` to a later `end`, and its tangent covariance."""
        first, last = self._chain[start], self._chain[end]
        motion = between(first.pose, last.pose)
        seconds = (end - start) * self.conf.step_seconds
        c = self.conf
        covariance = odometry_covariance(motion, seconds, c.odometry_noise, c.bias_horizon_s)
        if last.guessed is not first.guessed:
            stitched = rotate_covariance(last.guessed - first.guessed, float(first.pose[2]))
            covariance = symmetric(covariance + stitched)
        return to_pose2(motion), tangent_covariance(covariance, float(motion[2]))

    def forget_before(self, step: int) -> None:
        """Drop the readings older than `step` (the newest is always kept)."""
        for old in [s for s in self._chain if s < step and s != self._last_step]:
            del self._chain[old]
