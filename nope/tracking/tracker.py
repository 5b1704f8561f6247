"""The ego's tracker: every teammate's track, and the ego's own dead reckoning they share.

Pure logic: no clock and no I/O. Time is the step every call names (the world's 10 Hz
capture step; `TrackerConfig.step_seconds` turns settings in seconds into steps). A frame
of the ego at step s is, in order:

1. `ego_odometry(reading)`: the ego's own odometry of step s (steps increase);
2. for every packet that arrived: `predict(teammate, packet_step, odometry)` for the
   prior-guided matcher (nope.tracking.gating), then `receive(teammate, packet_step,
   odometry, fix)` with the matcher's fix, or None when it found no overlap;
3. `frame(s)`: every track at step s, after the rules that make it coast or end it
   (nope.tracking.track); a track that ends is reported once, as dropped.

A packet may name any step the ego has odometry of: a late one (older than the teammate's
newest) is inserted at its own step.
"""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np

from nope.odometry import Odometry
from nope.tracking.config import TrackerConfig
from nope.tracking.ego import EgoDeadReckoning
from nope.tracking.fixes import Fix
from nope.tracking.motion import Twist, measured_motion
from nope.tracking.track import CONFIDENT, PacketOutcome, Track, TrackEstimate, TrackState


class Tracker:
    """Tracks of the ego's teammates."""

    def __init__(self, conf: TrackerConfig | None = None) -> None:
        self.conf = conf or TrackerConfig()
        self.ego = EgoDeadReckoning(self.conf)
        self._tracks: dict[Hashable, Track] = {}
        # A tentative track beside a confident one, from the fixes that one rejects
        self._challengers: dict[Hashable, Track] = {}
        self._readings: dict[Hashable, Odometry] = {}  # every teammate's newest odometry

    @property
    def teammates(self) -> list[Hashable]:
        """The teammates with a track."""
        return list(self._tracks)

    def state(self, teammate: Hashable) -> TrackState | None:
        track = self._tracks.get(teammate)
        return None if track is None else track.state

    def accepted_fixes(self, teammate: Hashable) -> int:
        """Fixes fused into the teammate's track since it started (0 without a track)."""
        track = self._tracks.get(teammate)
        return 0 if track is None else track.accepted_fixes

    def ego_odometry(self, odometry: Odometry) -> None:
        """The ego's own odometry reading of step odometry.step."""
        if odometry.step < 0:
            raise ValueError(f"steps must be >= 0, got {odometry.step}")
        self.ego.add(odometry)

    def receive(
        self,
        teammate: Hashable,
        step: int,
        odometry: Odometry | None = None,
        fix: Fix | None = None,
    ) -> PacketOutcome:
        """A packet of `teammate` captured at `step`: its odometry (None when it has none)
        and the matcher's fix (None when the views did not overlap)."""
        if odometry is not None and odometry.step != step:
            raise ValueError(f"a packet of step {step} carries odometry of step {odometry.step}")
        if not self.ego.has(step):
            oldest = self.ego.oldest_step
            too_old = oldest is not None and step < oldest
            return PacketOutcome.TOO_LATE if too_old else PacketOutcome.NO_EGO_ODOMETRY
        track = self._tracks.get(teammate)
        if track is not None and track.left:
            return PacketOutcome.NO_TRACK
        before = self._readings.get(teammate)
        if odometry is not None and (before is None or before.step < step):
            self._readings[teammate] = odometry
        if track is None:
            if fix is None:
                return PacketOutcome.NO_TRACK
            twist = self._twist(before, odometry)
            self._tracks[teammate] = Track(
                teammate, self.conf, self.ego, step, odometry, fix, twist
            )
            return PacketOutcome.STARTED
        confident = track.state in CONFIDENT
        outcome = track.receive(step, odometry, fix)
        if confident and (outcome is PacketOutcome.REJECTED or teammate in self._challengers):
            # A guided fix the track rejects is the track's own guess gone wrong: no challenger
            real = outcome is PacketOutcome.REJECTED and not fix.guided  # rejected: a fix came
            rejected = fix if real else None
            return self._challenge(teammate, step, odometry, rejected) or outcome
        return outcome

    def _challenge(
        self, teammate: Hashable, step: int, odometry: Odometry | None, fix: Fix | None
    ) -> PacketOutcome | None:
        """The packet for the challenger of a confident track, with the fix that track
        rejected (or None); REPLACED when the challenger takes its place: confirmed, or
        after the track rejected fixes in a row."""
        challenger = self._challengers.get(teammate)
        if challenger is None:
            if fix is None:
                return None
            twist = self._tracks[teammate].twist  # the teammate's, whatever the track
            challenger = Track(teammate, self.conf, self.ego, step, odometry, fix, twist)
            self._challengers[teammate] = challenger
        else:
            challenger.receive(step, odometry, fix)
        if challenger.state is not TrackState.CONFIRMED and not self._tracks[teammate].contradicted:
            return None
        self._tracks[teammate] = self._challengers.pop(teammate)
        return PacketOutcome.REPLACED

    def _twist(self, before: Odometry | None, now: Odometry | None) -> Twist | None:
        """The teammate's twist from its packet before the one that starts its track, so that
        a new track is carried forward by the teammate's speed, not by an unknown one."""
        if before is None or now is None or before.reference_step != now.reference_step:
            return None
        if not 0 < now.step - before.step <= self.conf.steps(1.0):
            return None
        motion, covariance = measured_motion(before, now, self.conf)
        return Twist.of(motion, covariance, (now.step - before.step) * self.conf.step_seconds)

    def predict(
        self, teammate: Hashable, step: int, odometry: Odometry | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The teammate's predicted pose in the ego frame at `step` [3] and its covariance
        [3 x 3] (component form), for prior-guided matching; None without a track, or when
        `step` is before the track or has no ego odometry. The teammate's `odometry` of
        that step, when given, carries the prediction instead of a guess."""
        track = self._tracks.get(teammate)
        return None if track is None else track.relative(step, odometry)

    def leave(self, teammate: Hashable) -> None:
        """The teammate left: its track ends at the next frame."""
        track = self._tracks.get(teammate)
        if track is not None:
            track.left = True
        self._challengers.pop(teammate, None)
        self._readings.pop(teammate, None)

    def end(self, teammate: Hashable) -> None:
        """End the teammate's track at the next frame (its packets may start a new one)."""
        track = self._tracks.get(teammate)
        if track is not None:
            track.ended = True
        self._challengers.pop(teammate, None)

    def estimate(self, teammate: Hashable, step: int) -> TrackEstimate | None:
        """One teammate's track at frame `step` (which must have ego odometry), after the
        rules that end it or make it coast; a track that ends is forgotten. None without a
        track, or when the track has no variable at or before `step`."""
        if not self.ego.has(step):
            raise ValueError(f"no ego odometry of step {step}")
        track = self._tracks.get(teammate)
        estimate = None if track is None else track.report(step)
        challenger = self._challengers.pop(teammate, None)
        if challenger is not None:
            challenger.report(step)  # its own end rules
            if challenger.state is TrackState.DROPPED:
                challenger = None
        if estimate is not None and estimate.state is TrackState.DROPPED:
            del self._tracks[teammate]
            if challenger is not None:  # it takes the place of the track that ended
                self._tracks[teammate] = challenger
        elif challenger is not None and track is not None:
            self._challengers[teammate] = challenger
        return estimate

    def frame(self, step: int) -> list[TrackEstimate]:
        """Every track at frame `step`, which must have ego odometry; the ego's odometry
        older than every track's window is then forgotten."""
        if not self.ego.has(step):
            raise ValueError(f"no ego odometry of step {step}")
        found = [self.estimate(teammate, step) for teammate in list(self._tracks)]
        estimates = [e for e in found if e is not None]
        tracks = [*self._tracks.values(), *self._challengers.values()]
        oldest = [track.graph.steps[0] for track in tracks]
        self.ego.forget_before(min([step - self.conf.window_steps, *oldest]))
        return estimates
