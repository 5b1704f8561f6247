"""The team layer in the emulator's ego (`v2x emulate --team`): nope.team.TeamEgo, and its
"team" events.

The ego tracks each teammate itself (v2x.ego_tracking). With the team layer it also keeps
every teammate's packets of the last steps, and runs one team frame per step, LAG_STEPS
behind its own observation so that the packets of that step have arrived:

- at the ego's tick of step s, the frame of step t = s - LAG_STEPS - 1, planned one tick
  earlier, is finished: the teammate pairs decided since then, the ego's own confident
  tracks at t (nope.team.direct_edges), the cycle check and the pose graph; one "team"
  event gives every teammate's pose (or none) with its covariance, path, true pose and
  errors against the truth, and which teammates a path of truly overlapping views joined to the
  ego at t;
- then step t + 1 is planned: the schedule (nope.team.schedule) picks teammate pairs
  among the teammates whose packet of that step came, and they wait for the inference
  worker, which takes them after the ego's own pairs, in the room its batch has left
  (v2x.ego.Ego.submit). A pair whose answer comes back after its frame was finished is
  still decided, for the frames after it (`pairs_decided_late`). A planned pair the worker
  had no room for by the end of its frame waits one more frame, after that frame's own
  pairs (`CARRY_FRAMES`): the room the ego's own pairs leave varies from step to step, and
  the pair's answer still serves its track. One not handed to the worker by then is
  unscored. How many pairs a frame plans follows what the worker answered
  (`next_budget`): as many as it answered during the previous frame, or one more when it
  answered as many as were queued, at most `pairs_per_frame`, less the pairs carried
  over. A machine too busy for the whole budget spends it on the pairs the schedule ranks
  first (live tracks), not on a queue that goes stale.

Every packet's odometry feeds its sender's own tracks (TeamEgo.teammate_odometry), and
every decision on the ego's own pairs is evidence for or against the ego's track
(TeamEgo.vet_direct). The truth (v2x.ego_truth.team_truth) comes from the ego's snapshot
of the world at t: each teammate's detections, mapped through the nodes its packet kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from codec import Packet
from nope.graph import ObservationGraph
from nope.odometry import pose_from_se2, se2_from_pose
from nope.sequence_metrics import pose_errors
from nope.team import TeamConfig, TeamEgo, direct_edges
from nope.team.schedule import Pair
from nope.tracking import Tracker
from nope.tracking.decisions import FrameDecision, TrackedDecisions
from v2x.ego_tracking import COVARIANCE_DIGITS, POSE_DECIMALS, rounded

LAG_STEPS = 3  # the team frame runs 300 ms behind the ego's observation
ADAPT_STEP = 1  # after a frame whose queued pairs were all answered, plan this many more
# A planned pair not yet taken by the worker when its frame finishes waits this many more
# frames before it counts as unscored. One: it absorbs a step of little room, and a longer
# queue would carry answers too stale to help their frames.
CARRY_FRAMES = 1


@dataclass(frozen=True)
class TeamJob:
    """One teammate pair waiting for the inference worker."""

    step: int
    pair: Pair
    graph_a: ObservationGraph
    graph_b: ObservationGraph


@dataclass
class TeamStats:
    frames: int = 0
    pairs_planned: int = 0
    pairs_decided: int = 0  # in time for their frame
    pairs_decided_late: int = 0  # after their frame was finished: only later frames see them
    pairs_unscored: int = 0  # planned, never decided
    team_s: float = 0.0  # the team layer's wall time in the ego process

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Planned:
    step: int
    jobs: list[TeamJob]  # not yet handed to the worker
    decided: set[Pair] = field(default_factory=set)
    out: int = 0  # jobs handed to the worker and not back yet


def next_budget(cap: int, queued: int, answered: int) -> int:
    """Teammate pairs to queue for the next frame: ADAPT_STEP more when the worker answered
    as many pairs during this one as were queued (it may have more room), else as many as
    it answered. Answers, not pairs handed over: a pair handed over may still be waiting."""
    return min(cap, queued + ADAPT_STEP) if answered >= queued else answered


class EgoTeam:
    """TeamEgo fed from the ego process, and the packets it needs."""

    def __init__(
        self,
        emit: Callable[..., None],
        ego: int,
        conf: TeamConfig,
        keep_steps: int,
        decisions: TrackedDecisions | None = None,
    ) -> None:
        self.emit = emit
        self.ego_id = ego
        self.team = TeamEgo(ego, conf, decisions=decisions)
        self.keep_steps = keep_steps
        self.packets: dict[int, dict[int, Packet]] = {}  # step -> teammate -> packet
        self.planned: _Planned | None = None
        # Jobs of finished frames not yet taken, each with the frames it may still wait
        self.carried: list[tuple[TeamJob, int]] = []
        self.carry_frames = CARRY_FRAMES
        self.queued = 0  # jobs queued for the worker at the last plan: planned and carried
        self.answered = 0  # jobs the worker answered since the last plan, late or not
        self.budget = conf.pairs_per_frame  # this frame's: follows what the worker answered
        self.late_since_frame = 0  # pairs of finished frames decided since the last frame
        self.stats = TeamStats()
        self.errors = 0

    # -- from the ego's arrivals and decisions

    def packet(self, mate: int, step: int, packet: Packet) -> None:
        self.packets.setdefault(step, {})[mate] = packet
        if packet.odometry is not None and packet.odometry.step == step:
            self.team.teammate_odometry(mate, packet.odometry)

    def leave(self, mate: int) -> None:
        self.team.leave(mate)
        for arrived in self.packets.values():
            arrived.pop(mate, None)

    def vet_direct(
        self, mate: int, ego_graph: ObservationGraph, mate_graph: ObservationGraph, decision
    ) -> None:
        if isinstance(decision, FrameDecision):
            self.team.vet_direct(mate, ego_graph, mate_graph, decision)

    # -- the inference worker's share

    @property
    def waiting(self) -> int:
        """Jobs not yet handed to the worker: the planned frame's and those carried over."""
        return (0 if self.planned is None else len(self.planned.jobs)) + len(self.carried)

    def take(self, count: int) -> list[TeamJob]:
        """Up to `count` jobs for the worker's next batch: the planned frame's first (the
        schedule ranked them), then those carried over from the frame before."""
        jobs: list[TeamJob] = []
        if self.planned is not None and count > 0:
            jobs, self.planned.jobs = self.planned.jobs[:count], self.planned.jobs[count:]
            self.planned.out += len(jobs)
        more = max(0, count - len(jobs))
        jobs += [job for job, _ in self.carried[:more]]
        self.carried = self.carried[more:]
        return jobs

    def lost(self, jobs: list[TeamJob]) -> None:
        """Jobs the worker will never answer (it failed): unscored."""
        self.stats.pairs_unscored += len(jobs)
        if self.planned is not None:
            self.planned.out -= sum(job.step == self.planned.step for job in jobs)

    def result(self, job: TeamJob, prediction: Any) -> None:
        """The worker's prediction on a job: decided. One that comes back after its frame
        was finished still goes to the pair's track, at its own step (the tracker takes
        late packets), so that the frames after it have it."""
        started = time.perf_counter()
        self.answered += 1
        planned = self.planned
        in_time = planned is not None and job.step == planned.step
        if in_time:
            planned.out -= 1
        odometry = self.packets.get(job.step, {}).get(job.pair[1])
        odometry = None if odometry is None else odometry.odometry
        try:
            self.team.decide_pair(
                job.pair, job.step, job.graph_a, job.graph_b, prediction, odometry
            )
            if in_time:
                planned.decided.add(job.pair)
                self.stats.pairs_decided += 1
            else:
                self.stats.pairs_decided_late += 1
                self.late_since_frame += 1
        except Exception as error:  # noqa: BLE001 - the team layer must not end the run
            self.stats.pairs_unscored += not in_time
            self._error("decide_pair", job.step, error)
        self.stats.team_s += time.perf_counter() - started

    # -- every tick of the ego

    def tick(
        self,
        step: int,
        tracker: Tracker,
        truth: Callable[[int, dict[int, Packet]], tuple[dict[int, np.ndarray], set[int]]],
    ) -> None:
        """The ego observed `step`: finish the planned frame, plan the next one.
        truth(t, packets) gives the teammates' true poses in the ego frame at t and the
        members a path of overlapping views joins to the ego."""
        started = time.perf_counter()
        if self.planned is not None:
            self._finish(self.planned, tracker, truth)
            cap = self.team.conf.pairs_per_frame
            self.budget = next_budget(cap, self.queued, self.answered)
            self.planned = None
        self.answered = 0
        t = step - LAG_STEPS
        for old in [s for s in self.packets if s < t - self.keep_steps]:
            del self.packets[old]
        arrived = self.packets.get(t, {})
        if arrived and tracker.ego.has(t):
            try:
                room = max(0, self.budget - len(self.carried))
                chosen = self.team.pairs(t, sorted(arrived), room)
            except Exception as error:  # noqa: BLE001
                self._error("pairs", t, error)
                chosen = []
            jobs = [TeamJob(t, p, arrived[p[0]].graph, arrived[p[1]].graph) for p in chosen]
            self.planned = _Planned(t, jobs)
            self.stats.pairs_planned += len(jobs)
        self.queued = self.waiting
        self.stats.team_s += time.perf_counter() - started

    def _finish(self, planned: _Planned, tracker: Tracker, truth) -> None:
        t = planned.step
        # Carried jobs out of frames to wait never reach the worker; the frame's own wait on
        expired = sum(left == 0 for _, left in self.carried)
        self.carried = [(job, left - 1) for job, left in self.carried if left > 0]
        if self.carry_frames > 0:
            self.carried += [(job, self.carry_frames - 1) for job in planned.jobs]
        else:
            expired += len(planned.jobs)
        self.stats.pairs_unscored += expired
        late, self.late_since_frame = self.late_since_frame, 0
        began = time.perf_counter()
        try:
            direct = direct_edges(self.ego_id, tracker, t)
            frame = self.team.frame(t, direct, planned.decided)
        except Exception as error:  # noqa: BLE001
            self._error("frame", t, error)
            return
        spent = time.perf_counter() - began
        self.stats.frames += 1
        poses, joined = truth(t, self.packets.get(t, {}))
        teammates = []
        for member, truth_pose in sorted(poses.items()):
            found = frame.poses.get(member)
            pose = None if found is None else pose_from_se2(found.pose)
            pe, re = pose_errors(pose, truth_pose)
            teammates.append(
                {
                    "teammate": member,
                    "joined": member in joined,
                    "pose": None
                    if found is None
                    else [round(float(v), POSE_DECIMALS) for v in found.pose],
                    "covariance": None
                    if found is None
                    else rounded(found.covariance, COVARIANCE_DIGITS),
                    "direct": bool(found is not None and found.direct),
                    "path": None if found is None else list(found.path),
                    "pe_m": pe,
                    "re_deg": re,
                    "truth": [round(float(v), POSE_DECIMALS) for v in se2_from_pose(truth_pose)],
                }
            )
        self.emit(
            "team",
            ego=self.ego_id,
            step=t,
            teammates=teammates,
            edges=[[e.a, e.b, e.source] for e in frame.edges],
            removed=[[e.a, e.b, e.source] for e in frame.removed],
            loops=frame.loops,
            inconsistent=frame.inconsistent,
            pairs_planned=len(planned.decided) + len(planned.jobs) + planned.out,
            pairs_decided=len(planned.decided),
            pairs_decided_late=late,  # of earlier frames, decided since the last one
            team_ms=spent * 1e3,
        )

    def _error(self, where: str, step: int, error: Exception) -> None:
        self.errors += 1
        self.emit(
            "team_error",
            ego=self.ego_id,
            where=where,
            step=step,
            error=f"{type(error).__name__}: {error}",
        )
