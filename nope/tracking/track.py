"""One teammate's track: its factor graph, and the rules that start, confirm, coast and end it.

Rules (the thresholds are TrackerConfig's):

- **Start.** A fix for a teammate without a track starts a *tentative* track.
- **Gate.** Every later fix is compared with the track's prediction at the fix's step
  (the newest variable before that step, carried by both vehicles' odometry). It is
  *consistent* when the squared Mahalanobis distance of the innovation, under the sum of
  the prediction's and the fix's covariances, is below `gate_chi2`. A consistent fix is
  fused (under the robust loss); an inconsistent one is *rejected* and not fused.
- **Confirm.** A tentative track is confirmed by `confirm_fixes` consistent fixes (the
  first included), or at once by a fix with `confirm_inliers` inliers or more.
- **Restart.** A fix inconsistent with a tentative track that has a single fix replaces it
  (one fix against one fix: the newer one wins). `max_rejections_in_row` rejected fixes in
  a row (none accepted between, none more than `rejection_window_s` after the one before)
  end a tentative track, and the latest starts a new one.
- **Challenge.** A fix that a confident (confirmed or coasting) track rejects starts a
  *challenger*, a tentative track kept beside it under the same rules, which the later
  rejected fixes feed. The challenger takes the confident track's place when those fixes
  confirm it, when they come `max_rejections_in_row` in a row, or when the track ends
  otherwise. Look-alike fixes that trickle in while the views do not overlap, and do not
  agree with one another, therefore never end a confident track.
- **Coast.** A confirmed track without an accepted fix for `coast_after_s` is *coasting*:
  the packets' odometry still carries it, its covariance grows, and a consistent fix makes
  it confirmed again. Once a coast has lasted `drift_after_s`, the odometers' constant
  errors, as the track's own confirmed fixes show them (nope.tracking.drift), correct the
  teammate's measured motions until a fix is accepted again.
- **End.** At a frame, a track ends (*dropped*) when its teammate left (`Tracker.leave`)
  or its keeper ended it (`Tracker.end`),
  when no packet came for `max_packet_gap_s` (silent), when its position sigma exceeds
  `max_position_sigma_m` (`tentative_max_position_sigma_m` while tentative) or its yaw
  sigma `max_yaw_sigma_deg` at its newest packet (uncertain), or when it is
  still tentative `tentative_timeout_s` after its last fix (unconfirmed).
- **Packets.** A packet of a step between two variables (late) is inserted at its own
  step. A packet older than the window, or than the track's first variable, is too late
  and ignored; so is one of a step of which the ego has no odometry.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable
from dataclasses import dataclass
from enum import Enum

import gtsam
import numpy as np

from nope.odometry import Odometry
from nope.tracking.config import TrackerConfig
from nope.tracking.drift import Drift, FixRecord, estimate_drift
from nope.tracking.ego import EgoDeadReckoning
from nope.tracking.fixes import Fix
from nope.tracking.graph import TeammateGraph
from nope.tracking.motion import Twist, guessed_motion, measured_motion
from nope.tracking.se2 import (
    component_covariance,
    from_pose2,
    symmetric,
    tangent_covariance,
    to_pose2,
    transport,
)


def largest_eigenvalue_2x2(matrix: np.ndarray) -> float:
    """The larger eigenvalue of a symmetric [2 x 2] matrix, in closed form (numpy's general
    solver costs more than the rest of a frame's rules)."""
    a, b, d = float(matrix[0, 0]), float(matrix[0, 1]), float(matrix[1, 1])
    return 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)


class TrackState(str, Enum):
    TENTATIVE = "tentative"  # started by a fix, not yet confirmed
    CONFIRMED = "confirmed"  # confirmed, with a recent accepted fix
    COASTING = "coasting"  # confirmed, no accepted fix lately: odometry carries it
    DROPPED = "dropped"  # ended at this frame; reported once, then forgotten


CONFIDENT = (TrackState.CONFIRMED, TrackState.COASTING)  # a pose to act on


class PacketOutcome(str, Enum):
    STARTED = "started"  # its fix started a new tentative track
    # its fix made the challenger take the place of the confident track it contradicted
    REPLACED = "replaced"
    ACCEPTED = "accepted"  # its fix was consistent and fused
    REJECTED = "rejected"  # its fix was inconsistent with the prediction: not fused
    NO_FIX = "no_fix"  # no fix: its odometry carried the track
    NO_TRACK = "no_track"  # no fix and no track (or the teammate left): nothing to do
    TOO_LATE = "too_late"  # older than the window or than the track: ignored
    NO_EGO_ODOMETRY = "no_ego_odometry"  # the ego has no odometry of its step: ignored


class DropReason(str, Enum):
    LEFT = "left"  # the teammate left (Tracker.leave)
    SILENT = "silent"  # no packet for max_packet_gap_s
    UNCERTAIN = "uncertain"  # covariance beyond max_position_sigma_m or max_yaw_sigma_deg
    UNCONFIRMED = "unconfirmed"  # still tentative tentative_timeout_s after its last fix
    ENDED = "ended"  # ended by whoever keeps the tracker (Tracker.end): e.g. nope.team


@dataclass(frozen=True)
class TrackEstimate:
    """One tracked teammate at one frame."""

    teammate: Hashable
    step: int
    pose: np.ndarray  # [3] x, y (m), yaw (rad) of the teammate in the ego frame at `step`
    covariance: np.ndarray  # [3 x 3] of (x, y, yaw), in the ego frame (component form)
    state: TrackState
    # Of the fixes received since the previous frame: True when one was fused (or started
    # the track), False when all were rejected, None when none came.
    fix_accepted: bool | None
    accepted_fixes: int  # fixes fused since the track started, the first included
    rejected_fixes: int  # fixes rejected since the track started
    last_fix_step: int  # capture step of the newest accepted fix
    last_packet_step: int  # capture step of the newest packet
    drop_reason: DropReason | None = None  # set when state is DROPPED

    @property
    def confident(self) -> bool:
        """Confirmed or coasting: a pose to act on."""
        return self.state in CONFIDENT


class Track:
    """One teammate's track. Created by the fix that starts it."""

    def __init__(
        self,
        teammate: Hashable,
        conf: TrackerConfig,
        ego: EgoDeadReckoning,
        step: int,
        odometry: Odometry | None,
        fix: Fix,
        twist: Twist | None = None,
    ) -> None:
        self.teammate, self.conf, self.ego = teammate, conf, ego
        self.twist = twist  # the teammate's last measured twist, when known
        self._memo: tuple | None = None  # Track._carried's last result, with its inputs
        self.last_packet_step = step
        self.left = False
        self.ended = False  # Tracker.end: the track's keeper no longer believes it
        self._start(step, odometry, fix)

    # The state

    def _start(self, step: int, odometry: Odometry | None, fix: Fix) -> None:
        self.graph = TeammateGraph(self.conf)
        self.readings: dict[int, Odometry | None] = {step: odometry}
        factor = self._fix_factor(step, fix)
        self.graph.start(step, *factor)
        confirmed = fix.num_inliers >= self.conf.confirm_inliers
        self.state = TrackState.CONFIRMED if confirmed else TrackState.TENTATIVE
        self.accepted_fixes, self.rejected_fixes, self.rejections_in_row = 1, 0, 0
        self.last_rejection_step = step
        self.contradicted = False  # a confident track that rejected fixes in a row
        self.last_fix_step = step
        self.frame_fix: bool | None = True
        self.fix_history: deque[FixRecord] = deque()  # accepted matcher fixes, for the drift
        self.drift: Drift | None = None  # set while the track coasts (nope.tracking.drift)
        self.drift_estimated = False  # in this coast
        self._remember_fix(step, odometry, fix, factor)

    def _fix_factor(self, step: int, fix: Fix) -> tuple[gtsam.Pose2, np.ndarray]:
        """The fix as a prior on X(step): D(step) z (D: the ego's dead reckoning), and z's
        tangent covariance."""
        covariance = fix.covariance * self.conf.fix_covariance_scale
        mean = self.ego.pose(step).compose(to_pose2(fix.pose))
        return mean, tangent_covariance(covariance, float(fix.pose[2]))

    # Motion between steps

    def _teammate_motion(
        self, start: int, end: int, start_reading: Odometry | None, end_reading: Odometry | None
    ) -> tuple[gtsam.Pose2, np.ndarray, bool]:
        """The teammate's motion from `start` to `end` and its tangent covariance, from its
        odometry when both readings share a reference, else guessed; and whether measured."""
        if (
            start_reading is not None
            and end_reading is not None
            and start_reading.reference_step == end_reading.reference_step
        ):
            motion, covariance = measured_motion(start_reading, end_reading, self.conf)
            if self.drift is not None:
                seconds = (end - start) * self.conf.step_seconds
                motion = motion.compose(self.drift.motion(seconds))
            return motion, covariance, True
        seconds = (end - start) * self.conf.step_seconds
        return (*guessed_motion(self.twist, seconds, self.conf), False)

    def _carry(
        self, start: int, pose: gtsam.Pose2, covariance: np.ndarray, end: int, end_reading
    ) -> tuple[gtsam.Pose2, np.ndarray, gtsam.Pose2, np.ndarray, np.ndarray | None]:
        """X(start) = (pose, tangent covariance) carried to `end`: (X(end), its covariance,
        the teammate's motion, the link's noise, and the teammate's own share of it when
        its odometry measured the motion, else None). The link's noise is the teammate's
        odometry noise plus the ego's over the same steps, seen from the predicted relative
        pose P = D(end)^-1 X(end): the ego's true motion A exp(xi) moves the relative pose
        by exp(-Ad(P^-1) xi)."""
        motion, own, measured = self._teammate_motion(
            start, end, self.readings.get(start), end_reading
        )
        carried = pose.compose(motion)
        noise = self._with_ego_noise(own, start, end, self.ego.pose(end).between(carried))
        carried_covariance = symmetric(transport(covariance, motion) + noise)
        return carried, carried_covariance, motion, noise, own if measured else None

    def _carried(self, start: int, end: int, end_reading: Odometry | None) -> tuple:
        """The variable X(start) carried to `end` (`_carry`). The ego predicts a packet's
        step before it receives the packet, and both carry the same variable to the same
        step: the second time reuses the first, unless the graph, the teammate's twist or a
        reading or the drift changed in between."""
        key = (start, end, self.graph.updates)
        inputs = (self.graph, end_reading, self.readings.get(start), self.twist, self.drift)
        if self._memo is not None and self._memo[0] == key:
            if all(now is then for now, then in zip(inputs, self._memo[1])):
                return self._memo[2]
        pose, covariance = self.graph.estimate(start), self.graph.covariance(start)
        carried = self._carry(start, pose, covariance, end, end_reading)
        self._memo = (key, inputs, carried)
        return carried

    def _with_ego_noise(
        self, noise: np.ndarray, start: int, end: int, relative: gtsam.Pose2
    ) -> np.ndarray:
        """A link's teammate noise plus the ego's odometry noise from `start` to `end`, at
        the relative pose `relative` of `end`."""
        _, ego_noise = self.ego.increment(start, end)
        adjoint = relative.inverse().AdjointMap()
        return symmetric(noise + adjoint @ ego_noise @ adjoint.T)

    def predict(
        self, step: int, odometry: Odometry | None = None
    ) -> tuple[gtsam.Pose2, np.ndarray] | None:
        """X(step) and its tangent covariance: the variable itself, or the newest one before
        `step` carried forward (by `odometry` of the teammate at `step` when given)."""
        if self.graph.has(step):
            return self.graph.estimate(step), self.graph.covariance(step)
        start = self.graph.previous(step)
        if start is None or not self.ego.has(step) or not self.ego.has(start):
            return None
        carried, carried_covariance, *_ = self._carried(start, step, odometry)
        return carried, carried_covariance

    def relative(
        self, step: int, odometry: Odometry | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The teammate's pose in the ego frame at `step` [3] and its component covariance."""
        found = self.predict(step, odometry) if self.ego.has(step) else None
        if found is None:
            return None
        relative = self.ego.pose(step).between(found[0])
        return from_pose2(relative), component_covariance(found[1], relative.theta())

    # Packets

    def receive(self, step: int, odometry: Odometry | None, fix: Fix | None) -> PacketOutcome:
        """A packet captured at `step`, with the teammate's odometry and the matcher's fix."""
        self.last_packet_step = max(self.last_packet_step, step)
        if self.graph.has(step):
            if self.readings.get(step) is None:
                self.readings[step] = odometry
            if fix is None:
                return PacketOutcome.NO_FIX
            prediction = self.graph.estimate(step), self.graph.covariance(step)
            outcome, factor = self._judge(step, prediction, fix, odometry)
            if factor is not None:
                self.graph.add_fix(step, *factor)
            return outcome
        newest = self.graph.steps[-1]
        start = self.graph.previous(step)
        if start is None or step <= newest - self.conf.window_steps:
            return PacketOutcome.TOO_LATE
        carried, carried_covariance, motion, noise, own = self._carried(start, step, odometry)
        outcome, factor = PacketOutcome.NO_FIX, None
        if fix is not None:
            outcome, factor = self._judge(step, (carried, carried_covariance), fix, odometry)
            if outcome is PacketOutcome.STARTED:
                return outcome
        links = [(start, step, motion, noise)]
        end = self.graph.following(step)
        if end is not None:  # a late packet: the link start -> end is split at `step`
            end_reading = self.readings.get(end)
            out_motion, out_noise, _ = self._teammate_motion(step, end, odometry, end_reading)
            relative = self.ego.pose(end).between(self.graph.estimate(end))
            links.append(
                (step, end, out_motion, self._with_ego_noise(out_noise, step, end, relative))
            )
        self.readings[step] = odometry
        self.graph.extend(step, links, carried, factor)
        if own is not None and end is None and step - start <= self.conf.steps(1.0):
            self.twist = Twist.of(motion, own, (step - start) * self.conf.step_seconds)
        self.readings = {s: r for s, r in self.readings.items() if s >= self.graph.steps[0]}
        return outcome

    def _judge(
        self,
        step: int,
        prediction: tuple[gtsam.Pose2, np.ndarray],
        fix: Fix,
        odometry: Odometry | None,
    ) -> tuple[PacketOutcome, tuple[gtsam.Pose2, np.ndarray] | None]:
        """Gate a fix against the prediction at its step; apply the rules. Returns the
        outcome, and the fix's factor (mean, covariance) when it is to be fused."""
        mean, covariance = self._fix_factor(step, fix)
        innovation = gtsam.Pose2.Logmap(prediction[0].between(mean))
        chi2 = float(innovation @ np.linalg.solve(prediction[1] + covariance, innovation))
        agrees = chi2 <= self.conf.gate_chi2
        if fix.guided:  # fused if it agrees, never evidence for or against the track
            if agrees:
                return PacketOutcome.ACCEPTED, (mean, covariance)
            return PacketOutcome.REJECTED, None
        if agrees:
            self.accepted_fixes += 1
            self.rejections_in_row = 0
            self.last_fix_step = max(self.last_fix_step, step)
            self.frame_fix = True
            confirmed = (
                self.accepted_fixes >= self.conf.confirm_fixes
                or fix.num_inliers >= self.conf.confirm_inliers
            )
            if self.state is TrackState.TENTATIVE and confirmed:
                self.state = TrackState.CONFIRMED
            elif self.state is TrackState.COASTING:
                self.state = TrackState.CONFIRMED
            self._remember_fix(step, odometry, fix, (mean, covariance))
            return PacketOutcome.ACCEPTED, (mean, covariance)
        self.rejected_fixes += 1
        if step - self.last_rejection_step > self.conf.steps(self.conf.rejection_window_s):
            self.rejections_in_row = 0  # rejections that far apart are not in a row
        self.rejections_in_row += 1
        self.last_rejection_step = step
        # A tentative track gives way to the fixes that contradict it; a confident one to
        # its challenger (Tracker), which they confirm or which takes its place when they
        # come in a row.
        tentative = self.state is TrackState.TENTATIVE
        single = tentative and self.accepted_fixes == 1
        in_row = self.rejections_in_row >= self.conf.max_rejections_in_row
        if in_row and not tentative:
            self.contradicted = True
        elif single or in_row:
            self._start(step, odometry, fix)
            return PacketOutcome.STARTED, None
        if self.frame_fix is None:
            self.frame_fix = False
        return PacketOutcome.REJECTED, None

    # Drift

    def _remember_fix(
        self,
        step: int,
        odometry: Odometry | None,
        fix: Fix,
        factor: tuple[gtsam.Pose2, np.ndarray],
    ) -> None:
        """An accepted matcher fix of a confirmed track joins the drift's history (with
        odometry only): a tentative track's fixes may still be look-alikes."""
        if not self.conf.estimate_drift or odometry is None or fix.guided:
            return
        if self.state is not TrackState.CONFIRMED:
            return
        mean, covariance = factor  # the fix's factor, as the graph has it
        distance = float(np.hypot(fix.pose[0], fix.pose[1]))
        self.fix_history.append(FixRecord(step, mean, covariance, odometry, distance))
        oldest = step - self.conf.steps(self.conf.drift_window_s)
        while self.fix_history[0].step < oldest:  # fixes come about in order: the oldest first
            self.fix_history.popleft()

    def _estimate_drift(self) -> Drift | None:
        c = self.conf
        history = sorted(self.fix_history, key=lambda f: f.step)
        return estimate_drift(
            history,
            c.odometry_noise,
            c.drift_min_fixes,
            c.steps(c.drift_min_span_s),
            c.drift_outlier_sigmas,
            c.step_seconds,
            c.drift_prior_floor_m_s,
        )

    # Frames

    def _known_sigmas(self, step: int) -> tuple[float, float]:
        """The position sigma (m, largest axis) and yaw sigma (deg) of the newest variable
        at or before `step`: what the graph knows, without the guess beyond its newest
        packet (the silence rule covers packets that stop coming)."""
        newest = step if self.graph.has(step) else self.graph.previous(step)
        covariance = self.graph.covariance(newest)  # tangent: same eigenvalues in x, y
        position = math.sqrt(largest_eigenvalue_2x2(covariance[:2, :2]))
        return position, math.degrees(math.sqrt(covariance[2, 2]))

    def _too_uncertain(self, position_sigma: float, yaw_sigma_deg: float) -> bool:
        c = self.conf
        tentative = self.state is TrackState.TENTATIVE
        bound = c.tentative_max_position_sigma_m if tentative else c.max_position_sigma_m
        return position_sigma > bound or yaw_sigma_deg > c.max_yaw_sigma_deg

    def report(self, step: int) -> TrackEstimate | None:
        """The track at frame `step`, after the rules that end it or make it coast; None
        when the track has no variable at or before `step`."""
        found = self.relative(step)
        if found is None:
            return None
        pose, covariance = found
        c, reason = self.conf, None
        position_sigma, yaw_sigma_deg = self._known_sigmas(step)
        if self.left:
            reason = DropReason.LEFT
        elif self.ended:
            reason = DropReason.ENDED
        elif step - self.last_packet_step > c.steps(c.max_packet_gap_s):
            reason = DropReason.SILENT
        elif self._too_uncertain(position_sigma, yaw_sigma_deg):
            reason = DropReason.UNCERTAIN
        elif self.state is TrackState.TENTATIVE and step - self.last_fix_step > c.steps(
            c.tentative_timeout_s
        ):
            reason = DropReason.UNCONFIRMED
        if reason is not None:
            self.state = TrackState.DROPPED
        elif self.state is not TrackState.TENTATIVE:
            coasting = step - self.last_fix_step > c.steps(c.coast_after_s)
            self.state = TrackState.COASTING if coasting else TrackState.CONFIRMED
        if self.state is not TrackState.COASTING:
            self.drift, self.drift_estimated = None, False
        elif c.estimate_drift and not self.drift_estimated:
            # once per coast, when it has lasted: a packet's latency also makes a track
            # coast for a few frames, and links must not depend on the order packets came in
            if step - self.last_fix_step > c.steps(c.drift_after_s):
                self.drift, self.drift_estimated = self._estimate_drift(), True
        estimate = TrackEstimate(
            teammate=self.teammate,
            step=step,
            pose=pose,
            covariance=covariance,
            state=self.state,
            fix_accepted=self.frame_fix,
            accepted_fixes=self.accepted_fixes,
            rejected_fixes=self.rejected_fixes,
            last_fix_step=self.last_fix_step,
            last_packet_step=self.last_packet_step,
            drop_reason=reason,
        )
        self.frame_fix = None
        return estimate
