"""What the ego decides at one frame of one teammate, with the tracker's memory.

The single-frame method (nope.predict) decides from the pair alone. With a track:

- the matcher's pose, with the covariance its inliers give (`matcher_fix`), goes to the
  tracker; a fix the tracker accepts is an overlap;
- without a fix, or with one that a confident track rejects (a look-alike alignment, which
  says nothing of the true objects the views may still share), prior-guided matching:
  under the predicted pose and covariance of a
  confident track, or of a tentative one with `guided_min_fixes` consistent fixes,
  a correspondence the prior allows (`gate_correspondences`) with a match probability of
  at least `guided_min_probability` confirms overlap, so that a single shared object can,
  while look-alikes far from the prediction are refused by the gate;
- the pose is the track's, at every frame of a confident (confirmed or coasting) track,
  overlap or not. A tentative track gives none: its few fixes may still be a
  look-alike's, so the ego does not yet stand behind it (on the 300 training tracks of
  tracks8080, giving a tentative track's fix as the pose too, with the earlier rules,
  made pose availability 0.723 instead of 0.980: a look-alike's early fix started the
  count, and its poses were wrong).

`TrackedEgo.decide` is the one place this happens, for `v2x evaluate --sequences` and for
the emulator's ego alike.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from nope import geometry
from nope.geometry import PointNoise
from nope.graph import ObservationGraph
from nope.odometry import Odometry, pose_from_se2, se2_from_pose
from nope.sensor_noise import with_noise
from nope.tracking.config import TrackerConfig
from nope.tracking.fixes import Fix, fix_covariance
from nope.tracking.gating import gate_correspondences, guided_fix
from nope.tracking.pooled import PooledMatcher
from nope.tracking.pooled import default_conf as pooled_conf
from nope.tracking.track import CONFIDENT, PacketOutcome, TrackEstimate, TrackState
from nope.tracking.tracker import Tracker

ACCEPTED = (PacketOutcome.STARTED, PacketOutcome.ACCEPTED, PacketOutcome.REPLACED)


@dataclass(frozen=True)
class TrackedDecisions:
    """How the tracked method decides; chosen on training towns, never on the test split."""

    # A gated correspondence this likely confirms overlap. On 100 training tracks of
    # tracks8080 (seed 8080): tracked overlap accuracy 0.773 without prior-guided matching,
    # 0.871 at 0.3, 0.880 at 0.2, 0.891 at 0.05, the same NDA (0.981 to 0.983). Since a
    # rejected fix falls back on the prior too, on its 300 training tracks and the
    # validation set of seed 4242 (train / validation): 0.877 / 0.889 at 0.05, 0.880 /
    # 0.891 at 0.02 and 0.881 / 0.892 at 0.01, NDA 0.978 / 0.979 to 0.978 / 0.978.
    guided_min_probability: float = 0.01
    # A tentative track with this many consistent fixes gates correspondences too, though
    # it gives no pose yet. 3, chosen with the confirmation of TrackerConfig on the 300
    # training tracks of tracks8080 and the validation set of seed 4242: overlap accuracy
    # 0.865 / 0.879 (train / validation) against 0.856 / 0.874 with confident tracks only,
    # NDA 0.978 / 0.979 against 0.981 / 0.983; at 2, 0.883 and 0.976 on validation.
    guided_min_fixes: int = 3
    # Guided fixes: a confident track without a matcher's fix takes the correspondences its
    # prediction allows as a fix of their own (nope.tracking.gating.guided_fix), so that
    # one or two shared objects hold a coasting track. They are fused, but are no evidence
    # for or against the track: they do not add to its fix count, which confirms tracks
    # and makes team edges, nor clear the team's contradiction count (when they counted,
    # `v2x bench team`'s false-pose rate rose from 0 and 0.03 % to 29 % and 27 % at 8 and
    # 16 vehicles: a look-alike track kept confirming itself). On the 300 training tracks
    # of tracks8080 and the validation set of seed 4242: pose availability 0.990 / 0.979
    # instead of 0.989 / 0.974, false-track rate 0.02 / 0.21 % instead of 0.04 / 0.21 %;
    # on the team's development towns (`v2x bench team --seed 5100`, `--seed 3100`), team
    # availability 0.608 / 0.847 at 8 vehicles and 0.503 / 0.738 at 16 instead of 0.608 /
    # 0.848 and 0.503 / 0.749, false poses 0 / 10.1 % and 0.6 / 0.08 % instead of 0 / 9.1 %
    # and 1.7 / 0 %.
    guided_fixes: bool = True
    # Multi-frame matching (nope.tracking.pooled): a teammate without a confident track and
    # without a matcher's fix gets a fix from the candidates of its last frames together.
    pooled_fixes: bool = False
    pooled: dict | None = None  # nope.tracking.pooled.default_conf overrides
    # TrackerConfig overrides for the tracks these decisions keep, for instance
    # {"estimate_drift": false}: any of its settings that is a number, a flag or a name.
    tracker: dict | None = None

    def __post_init__(self) -> None:
        unknown = sorted(set(self.pooled or {}) - set(pooled_conf))
        if unknown:
            raise ValueError(f"unknown multi-frame matching setting {unknown[0]!r}")
        if self.tracker is not None and not isinstance(self.tracker, dict):
            raise ValueError("tracker must be an object of TrackerConfig settings")
        settable = tracker_settings()
        for name, value in (self.tracker or {}).items():
            if name not in settable:
                raise ValueError(f"unknown tracker setting {name!r}")
            kind = settable[name]
            accepted = (int, float) if kind is float else kind
            if isinstance(value, bool) is not (kind is bool) or not isinstance(value, accepted):
                raise ValueError(f"tracker setting {name!r} must be a {kind.__name__}")
        self.tracker_config()  # TrackerConfig's own checks of the values

    def tracker_config(self, base: TrackerConfig | None = None) -> TrackerConfig:
        """`base` (by default TrackerConfig()) with these decisions' tracker overrides."""
        return replace(base or TrackerConfig(), **(self.tracker or {}))


def tracker_settings() -> dict[str, type]:
    """The TrackerConfig settings a `tracker` override may set, and their types."""
    plain = (bool, int, float, str)
    return {f.name: type(f.default) for f in fields(TrackerConfig) if type(f.default) in plain}


@dataclass(frozen=True)
class FrameDecision:
    """The tracked method's decision on one teammate at one frame."""

    overlap: bool
    pose: np.ndarray | None  # [7] the teammate in the ego frame, None without one
    confident: bool  # the pose comes from a confirmed or coasting track
    outcome: PacketOutcome  # what the tracker made of the packet
    guided: bool  # the overlap was confirmed by prior-guided matching
    estimate: TrackEstimate | None  # the track after this frame


def gives_pose(state: TrackState) -> bool:
    """Does the tracked method give a pose at this frame? Only a confirmed or coasting
    track does."""
    return state in CONFIDENT


def matcher_fix(
    ego: ObservationGraph, mate: ObservationGraph, prediction: Any, noise_conf: dict
) -> Fix | None:
    """The matcher's pose (a nope.predict.PairPrediction) as a tracker fix, with the
    covariance its inliers give; None without a geometric pose of two matches or more."""
    if not (prediction.overlap and prediction.geometric_success) or len(prediction.matches) < 2:
        return None
    ego_points = ego.positions[prediction.matches[:, 0]]
    mate_points = mate.positions[prediction.matches[:, 1]]
    covariance = fix_covariance(
        ego_points,
        mate_points,
        se2_from_pose(prediction.pose),
        PointNoise.of(ego_points, with_noise(noise_conf, ego.noise)),
        PointNoise.of(mate_points, with_noise(noise_conf, mate.noise)),
    )
    return Fix.from_pose(prediction.pose, covariance, prediction.num_inliers)


def graph_noise(
    ego: ObservationGraph, mate: ObservationGraph, noise_conf: dict
) -> tuple[PointNoise, PointNoise]:
    """Each graph's objects under its own sensor's declared noise."""
    return (
        PointNoise.of(ego.positions, with_noise(noise_conf, ego.noise)),
        PointNoise.of(mate.positions, with_noise(noise_conf, mate.noise)),
    )


def guided_overlap(
    ego: ObservationGraph,
    mate: ObservationGraph,
    match_probs: np.ndarray | None,
    prior: tuple[np.ndarray, np.ndarray],
    noise_conf: dict,
    min_probability: float,
) -> bool:
    """Does a correspondence the prior allows have a match probability of min_probability?"""
    if match_probs is None or not match_probs.size:
        return False
    likely = match_probs >= min_probability
    if not likely.any():  # no pair is likely enough, wherever the gate would put it
        return False
    allowed = gate_correspondences(
        ego.positions, mate.positions, prior[0], prior[1], *graph_noise(ego, mate, noise_conf)
    )
    return bool(np.any(allowed & likely))


class TrackedEgo:
    """The ego's tracked decisions over its teammates: a Tracker and the rules above."""

    def __init__(
        self,
        conf: TrackerConfig | None = None,
        decisions: TrackedDecisions | None = None,
        noise_conf: dict | None = None,
    ) -> None:
        self.decisions = decisions or TrackedDecisions()
        self.tracker = Tracker(self.decisions.tracker_config(conf))
        self.noise_conf = {**geometry.default_conf, **(noise_conf or {})}
        self.pooled = PooledMatcher(self.decisions.pooled)

    def ego_odometry(self, odometry: Odometry) -> None:
        self.tracker.ego_odometry(odometry)

    def decide(
        self,
        teammate: Hashable,
        step: int,
        ego: ObservationGraph,
        mate: ObservationGraph,
        prediction: Any,
        mate_odometry: Odometry | None,
    ) -> FrameDecision:
        """One frame: the pair's graphs as received, NOPE's prediction on them, and the
        teammate's odometry from its packet. The ego's odometry of `step` must be in."""
        state = self.tracker.state(teammate)
        confident_before = state in CONFIDENT
        gating = confident_before or (
            state is TrackState.TENTATIVE
            and self.tracker.accepted_fixes(teammate) >= self.decisions.guided_min_fixes
        )
        prior = self.tracker.predict(teammate, step, mate_odometry) if gating else None
        fix = matcher_fix(ego, mate, prediction, self.noise_conf)
        guided, gated = False, None  # gated: did the prior's gate allow a likely pair?
        if fix is None and confident_before and prior is not None and self.decisions.guided_fixes:
            fix = self._guided_fix(ego, mate, prediction.match_probs, prior)
            guided = gated = fix is not None
        if self.decisions.pooled_fixes:
            self._pool(teammate, step, ego, mate, prediction.match_probs, mate_odometry)
            if fix is None and not confident_before:
                fix = self._pooled_fix(teammate, step)
        outcome = self.tracker.receive(teammate, step, odometry=mate_odometry, fix=fix)
        if fix is not None and (outcome in ACCEPTED or not confident_before):
            overlap = True
        elif gated is not None:  # a guided fix was sought under this very gate
            overlap = guided = gated
        else:  # no fix, or one a confident track rejected: what does the prior allow?
            guided = prior is not None and guided_overlap(
                ego,
                mate,
                prediction.match_probs,
                prior,
                self.noise_conf,
                self.decisions.guided_min_probability,
            )
            overlap = guided
        estimate = self.tracker.estimate(teammate, step)
        pose, confident = None, False
        if estimate is not None and gives_pose(estimate.state):
            pose, confident = pose_from_se2(estimate.pose), estimate.confident
        return FrameDecision(overlap, pose, confident, outcome, guided, estimate)

    def _guided_fix(
        self,
        ego: ObservationGraph,
        mate: ObservationGraph,
        match_probs: np.ndarray | None,
        prior: tuple[np.ndarray, np.ndarray],
    ) -> Fix | None:
        found = guided_fix(
            ego.positions,
            mate.positions,
            prior[0],
            prior[1],
            *graph_noise(ego, mate, self.noise_conf),
            match_probs,
            self.decisions.guided_min_probability,
        )
        return None if found is None else Fix(*found, guided=True)

    def _pool(
        self,
        teammate: Hashable,
        step: int,
        ego: ObservationGraph,
        mate: ObservationGraph,
        match_probs: np.ndarray | None,
        mate_odometry: Odometry | None,
    ) -> None:
        """Every frame joins the teammate's multi-frame window."""
        ego_noise, mate_noise = graph_noise(ego, mate, self.noise_conf)
        self.pooled.add(
            teammate,
            step,
            ego.positions,
            mate.positions,
            ego_noise.covariance(),
            mate_noise.covariance(),
            match_probs,
            mate_odometry,
        )

    def _pooled_fix(self, teammate: Hashable, step: int) -> Fix | None:
        def ego_pose(s: int) -> np.ndarray | None:
            if not self.tracker.ego.has(s):
                return None
            pose = self.tracker.ego.pose(s)
            return np.array([pose.x(), pose.y(), pose.theta()])

        found = self.pooled.fix(teammate, step, ego_pose)
        return None if found is None else Fix(found.pose, found.covariance, found.objects)

    def leave(self, teammate: Hashable) -> None:
        self.pooled.forget(teammate)
        self.tracker.leave(teammate)
