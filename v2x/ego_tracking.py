"""The ego's memory in the emulator: one TrackedEgo over all its teammates, and its events.

nope.tracking.decisions.TrackedEgo makes every tracked decision; this module feeds it from
the ego process (v2x.ego) and turns what it knows into the "track" events of the log:

- every ego step s (`frame`): the ego's own odometry of s (from its world copy, which
  steps in lockstep), then one "track" event per teammate with a track: its pose at s in
  the ego frame (the tracker's prediction to the present, from the packets decided so
  far), covariance, state, the overlap decision on its packets decided since the previous
  frame (None when none was), whether a fix was accepted, and the errors against the
  truth at s; and one "track_frame" event with the tracker's time since the previous one;
- every scored pair (`decide`): TrackedEgo.decide with the packet's odometry and the
  inference worker's prediction; a pair captured before the teammate's newest is
  inserted at its own step (the tracker handles that); the tracked decision's fields go
  into the pair's "pair" event;
- a teammate whose liveliness token goes away (`leave`) ends its track; its packets still
  on their way are not tracked, until its token is back (`join`).

A packet's capture step always has the ego's odometry before it is decided: the ego pairs
a packet only with a step it has observed (v2x.ego.Ego.submit), and it feeds the odometry
of each step as it observes it. TrackedEgo.decide runs the tracker's frame at the pair's
own step, which may drop other teammates' tracks too; a Tracker that keeps what every
frame dropped (`_RecordingTracker`) lets the next frame report those drops.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from nope.graph import ObservationGraph
from nope.odometry import Odometry, pose_from_se2
from nope.sequence_metrics import pose_errors
from nope.tracking import Tracker, TrackerConfig, TrackEstimate, TrackState
from nope.tracking.decisions import (
    ACCEPTED,
    FrameDecision,
    TrackedDecisions,
    TrackedEgo,
    gives_pose,
)
from nope.tracking.track import PacketOutcome

POSE_DECIMALS = 4  # 0.1 mm, 1e-4 rad in the log
COVARIANCE_DIGITS = 6  # significant digits of a covariance entry in the log


class _RecordingTracker(Tracker):
    """A Tracker that keeps every track any frame dropped, for the next track events."""

    def __init__(self, conf: TrackerConfig | None = None) -> None:
        super().__init__(conf)
        self.dropped: list[TrackEstimate] = []

    def frame(self, step: int) -> list[TrackEstimate]:
        estimates = super().frame(step)
        self.dropped.extend(e for e in estimates if e.state is TrackState.DROPPED)
        return estimates


@dataclass
class Decided:
    """A teammate's packets decided since the previous frame."""

    packet_step: int  # capture step of the newest of them
    overlap: bool  # the tracked overlap decision on that newest one
    fix_accepted: bool | None  # a fix fused or starting a track; False: all rejected


def rounded(values: np.ndarray, digits: int) -> list[float]:
    """Values as plain floats of `digits` significant digits, for the log."""
    return [float(f"{v:.{digits}g}") for v in np.asarray(values, np.float64).ravel()]


def warm_up() -> None:
    """Every path of a decision once, on a throwaway tracker: the first call of the
    geometry kernels (a point's noise) takes about 0.2 s, which the ego's loop must not
    spend at its first fix during the run."""
    tracked = TrackedEgo()
    positions = np.array([[10.0, 0, 0], [12, 3, 0], [15, -2, 1], [20, 4, 0]])
    graph = ObservationGraph(
        positions, np.zeros((4, 8)), np.zeros(4), np.ones(4), edges=np.zeros((0, 2))
    )
    pose = np.array([0.0, 0, 0, 1, 0, 0, 0])
    matches = np.array([[k, k] for k in range(4)])
    for step, fix in enumerate((True, False)):
        odometry = Odometry(0, step, np.zeros(3), np.zeros((3, 3)))
        tracked.ego_odometry(odometry)
        prediction = SimpleNamespace(
            overlap=fix,
            geometric_success=fix,
            matches=matches if fix else matches[:0],
            pose=pose,
            num_inliers=8 if fix else 0,  # 8: confirmed at once, so the next one is guided
            match_probs=np.eye(4, dtype=np.float16),
        )
        tracked.decide("warm-up", step, graph, graph, prediction, odometry)


class EgoTracking:
    """The ego's TrackedEgo, its bookkeeping between frames, and its track events."""

    def __init__(
        self,
        emit: Callable[..., None],
        ego: int,
        conf: TrackerConfig | None = None,
        decisions: TrackedDecisions | None = None,
    ) -> None:
        self.emit = emit  # EventLog.event
        self.ego_id = ego
        warm_up()
        self.tracked = TrackedEgo(conf, decisions)
        self.tracker = _RecordingTracker(self.tracked.tracker.conf)
        self.tracked.tracker = self.tracker
        self.decided: dict[int, Decided] = {}
        self.left: set[int] = set()  # teammates whose token went away (until they rejoin)
        self.last_decision: FrameDecision | None = None  # of the latest decide()
        self.busy_s = 0.0  # the tracker's wall time since the previous frame
        self.busy_cpu_s = 0.0  # ... and its CPU time (of the ego's loop thread)
        self.total_s = 0.0
        self.errors = 0

    def _error(self, where: str, mate: int | None, step: int, error: Exception) -> None:
        self.errors += 1
        self.emit(
            "tracking_error",
            ego=self.ego_id,
            where=where,
            mate=mate,
            step=step,
            error=f"{type(error).__name__}: {error}",
        )

    def _spent(self, started: tuple[float, float]) -> None:
        spent = time.perf_counter() - started[0]
        self.busy_s += spent
        self.total_s += spent
        self.busy_cpu_s += time.thread_time() - started[1]

    # -- calls from the ego

    def ego_odometry(self, odometry: Odometry) -> None:
        started = time.perf_counter(), time.thread_time()
        try:
            self.tracked.ego_odometry(odometry)
        except Exception as error:  # noqa: BLE001 - the tracker must not end the run
            self._error("ego_odometry", None, odometry.step, error)
        self._spent(started)

    def leave(self, mate: int) -> None:
        """The teammate's token went away: its track ends at the next frame, and its
        packets still on their way are not tracked (they would start a new track)."""
        self.tracked.leave(mate)
        self.decided.pop(mate, None)
        self.left.add(mate)

    def join(self, mate: int) -> None:
        self.left.discard(mate)

    def decide(
        self,
        mate: int,
        step: int,
        ego_graph: ObservationGraph,
        mate_graph: ObservationGraph,
        mate_odometry: Odometry | None,
        prediction: Any,
        truth_pose: np.ndarray,
    ) -> dict[str, Any]:
        """The tracked decision on one scored pair, as the fields of its "pair" event."""
        started = time.perf_counter(), time.thread_time()
        self.last_decision = None
        if mate_odometry is not None and mate_odometry.step != step:
            mate_odometry = None  # not the capture step's: unusable
        fields: dict[str, Any] = {
            "tracked_overlap": None,
            "tracked_pe_m": None,
            "tracked_re_deg": None,
            "tracked_confident": False,
            "track_outcome": None,
            "track_state": None,
            "guided": False,
        }
        if mate in self.left:
            fields["track_outcome"] = "left"
            self._spent(started)
            return fields
        if not self.tracker.ego.has(step):  # older than the ego's kept odometry
            oldest = self.tracker.ego.oldest_step
            late = oldest is not None and step < oldest
            outcome = PacketOutcome.TOO_LATE if late else PacketOutcome.NO_EGO_ODOMETRY
            fields["track_outcome"] = outcome.value
            self._spent(started)
            return fields
        try:
            decision: FrameDecision = self.tracked.decide(
                mate, step, ego_graph, mate_graph, prediction, mate_odometry
            )
        except Exception as error:  # noqa: BLE001 - the tracker must not end the run
            self._error("decide", mate, step, error)
            fields["track_outcome"] = "error"
            self._spent(started)
            return fields
        self.last_decision = decision
        pe, re = pose_errors(decision.pose, truth_pose)
        fields.update(
            tracked_overlap=bool(decision.overlap),
            tracked_pe_m=pe,
            tracked_re_deg=re,
            tracked_confident=bool(decision.confident),
            track_outcome=decision.outcome.value,
            track_state=None if decision.estimate is None else decision.estimate.state.value,
            guided=bool(decision.guided),
        )
        # Over the teammate's packets decided since the previous frame, as TrackEstimate's
        # fix_accepted: True if a fix was fused (or started a track), False if all were
        # rejected, None if none came.
        before = self.decided.get(mate)
        earlier = None if before is None else before.fix_accepted
        if decision.outcome in ACCEPTED or earlier is True:
            fix_accepted: bool | None = True
        elif decision.outcome is PacketOutcome.REJECTED or earlier is False:
            fix_accepted = False
        else:
            fix_accepted = None
        if before is None or step >= before.packet_step:
            self.decided[mate] = Decided(step, bool(decision.overlap), fix_accepted)
        else:  # a late packet: the newer one's overlap decision stands
            before.fix_accepted = fix_accepted
        self._spent(started)
        return fields

    def frame(self, step: int, truth_pose: Callable[[int], np.ndarray]) -> None:
        """Frame `step` (its ego odometry is in): a "track" event per teammate with a
        track, those dropped since the previous frame included, and a "track_frame"
        event. truth_pose(mate) is the teammate's true [7] pose in the ego frame at step."""
        started = time.perf_counter(), time.thread_time()
        try:
            live = [e for e in self.tracker.frame(step) if e.state is not TrackState.DROPPED]
        except Exception as error:  # noqa: BLE001 - the tracker must not end the run
            self._error("frame", None, step, error)
            live = []
        dropped, self.tracker.dropped = self.tracker.dropped, []
        events = []
        for estimate in dropped:
            decided = self.decided.get(estimate.teammate)
            events.append(
                {
                    "teammate": estimate.teammate,
                    "pose": None,
                    "covariance": None,
                    "state": TrackState.DROPPED.value,
                    "drop_reason": estimate.drop_reason.value if estimate.drop_reason else None,
                    "posed": False,
                    "overlap": None if decided is None else decided.overlap,
                    "packet_step": None if decided is None else decided.packet_step,
                    "fix_accepted": None if decided is None else decided.fix_accepted,
                    "pe_m": None,
                    "re_deg": None,
                }
            )
        for estimate in live:
            decided = self.decided.get(estimate.teammate)
            fix_accepted = None if decided is None else decided.fix_accepted
            pe, re = pose_errors(pose_from_se2(estimate.pose), truth_pose(int(estimate.teammate)))
            events.append(
                {
                    "teammate": estimate.teammate,
                    "pose": [round(float(v), POSE_DECIMALS) for v in estimate.pose],
                    "covariance": rounded(estimate.covariance, COVARIANCE_DIGITS),
                    "state": estimate.state.value,
                    "drop_reason": None,
                    "posed": gives_pose(estimate.state),
                    "overlap": None if decided is None else decided.overlap,
                    "packet_step": None if decided is None else decided.packet_step,
                    "fix_accepted": fix_accepted,
                    "pe_m": pe,
                    "re_deg": re,
                }
            )
        self.decided.clear()
        self._spent(started)
        for fields in events:
            self.emit("track", ego=self.ego_id, step=step, **fields)
        self.emit(
            "track_frame",
            ego=self.ego_id,
            step=step,
            tracks=len(live),
            tracker_ms=self.busy_s * 1e3,
            tracker_cpu_ms=self.busy_cpu_s * 1e3,
        )
        self.busy_s = self.busy_cpu_s = 0.0
