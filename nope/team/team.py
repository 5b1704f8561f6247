"""The ego over its whole team: pairwise tracks between every member, one pose graph.

The ego tracks each teammate in its own frame (nope.tracking, through TrackedEgo). It also
receives every teammate's graph, so it can match teammate a's graph with teammate b's and
track b in a's frame the same way: a TrackedEgo anchored at a, driven by the odometry in
a's packets as its "ego" odometry. Every frame, each confident track is an edge (b's pose in
a's frame, with its covariance: nope.team.edges); the cycle check (nope.team.cycles)
removes edges that disagree around loops, and the pose graph (nope.team.pose_graph) gives
every teammate the edges connect to the ego a pose in the ego frame, fused over every path.

A frame of the ego at step s, in order:

1. `teammate_odometry` for every teammate's packet of s;
2. the ego's own tracker decides its pair with each teammate (TrackedEgo, as without a
   team), `vet_direct` weighs each decision as evidence on the ego's track
   (nope.team.contradiction), and `direct_edges` reads its confident tracks at s;
3. `pairs(s, present)`: the teammate pairs to decide, under the compute budget
   (nope.team.schedule), then `decide_pair` on each with NOPE's prediction on the pair;
4. `frame(s, direct, decided)`: the team's poses. A live track between teammates whose
   pair was not decided coasts on their packets' odometry, and tracks end by their own
   rules.

Approximations, beyond the tracker's (nope.tracking): the edges of one frame are taken as
independent, although tracks that share a member share its odometry noise; and the pose
graph is solved afresh every frame from the tracks, which carry the memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nope import geomatch
from nope.graph import ObservationGraph
from nope.odometry import Odometry
from nope.team.config import TeamConfig
from nope.team.contradiction import covisible
from nope.team.cycles import check_cycles, vouched
from nope.team.edges import DIRECT, RELAYED, Edge
from nope.team.pose_graph import TeamPose, solve
from nope.team.schedule import Pair, PairSchedule
from nope.tracking import Tracker, TrackerConfig
from nope.tracking.decisions import ACCEPTED, FrameDecision, TrackedDecisions, TrackedEgo
from nope.tracking.track import CONFIDENT, TrackEstimate


@dataclass(frozen=True)
class TeamFrame:
    """What the ego knows of its team at one frame."""

    step: int
    poses: dict[int, TeamPose]  # every teammate with a pose (the ego is not in it)
    edges: list[Edge]  # the confident tracks' edges the cycle check kept
    removed: list[Edge]  # ... and those it removed
    loops: int  # loops checked
    inconsistent: int  # of them, inconsistent before any removal


class TeamEgo:
    """The ego's decisions over its team: the rules above."""

    def __init__(
        self,
        ego: int,
        conf: TeamConfig | None = None,
        tracker_conf: TrackerConfig | None = None,
        decisions: TrackedDecisions | None = None,
        noise_conf: dict | None = None,
    ) -> None:
        self.ego = ego
        self.conf = conf or TeamConfig()
        self.conf.validate()
        self._track_args = (tracker_conf, decisions, noise_conf)
        self._anchored: dict[int, TrackedEgo] = {}
        self._odometry: dict[int, Odometry] = {}  # each teammate's newest packet odometry
        self._positions: dict[int, np.ndarray] = {}  # the last frame's team positions
        # (a, b) -> decisions in a row that contradict the track of b in a's frame
        self._strikes: dict[Pair, int] = {}
        self._view = (
            geomatch.default_conf["view_half_angle_deg"],
            geomatch.default_conf["view_range_m"],
        )
        self.schedule = PairSchedule(self.conf)

    @property
    def members(self) -> list[int]:
        """Teammates the ego has heard from (and not seen leave)."""
        return sorted(self._anchored)

    def teammate_odometry(self, member: int, odometry: Odometry) -> None:
        """A packet of `member` with its odometry: the odometry of its own tracks."""
        if member == self.ego:
            raise ValueError("the ego's own odometry goes to its own tracker")
        anchored = self._anchored.get(member)
        if anchored is None:
            anchored = self._anchored[member] = TrackedEgo(*self._track_args)
        newest = anchored.tracker.ego.newest_step
        if newest is None or odometry.step > newest:  # a late packet cannot join the chain
            anchored.ego_odometry(odometry)
        before = self._odometry.get(member)
        if before is None or odometry.step > before.step:
            self._odometry[member] = odometry

    def pairs(self, step: int, present: list[int], budget: int | None = None) -> list[Pair]:
        """The teammate pairs to decide at `step`, of the teammates with a packet of it;
        `budget` may lower the conf's pairs_per_frame for this frame."""
        ready = [m for m in present if m in self._anchored and self._has_odometry(m, step)]
        tracked = [
            (a, b) for a, anchored in self._anchored.items() for b in anchored.tracker.teammates
        ]
        return self.schedule.choose(step, ready, tracked, self._positions, budget)

    def decide_pair(
        self,
        pair: Pair,
        step: int,
        graph_a: ObservationGraph,
        graph_b: ObservationGraph,
        prediction,
        odometry_b: Odometry | None,
    ) -> FrameDecision | None:
        """Teammates a < b: b tracked in a's frame with NOPE's prediction on (a's graph,
        b's graph). None when a's odometry of `step` is missing."""
        a, b = pair
        if not self._has_odometry(a, step):
            return None
        anchored = self._anchored[a]
        decision = anchored.decide(b, step, graph_a, graph_b, prediction, odometry_b)
        if self._contradicts(pair, graph_a, graph_b, decision):
            anchored.tracker.end(b)  # its packets may start a new track
            self._strikes.pop(pair, None)
        return decision

    def vet_direct(
        self,
        member: int,
        ego_graph: ObservationGraph,
        mate_graph: ObservationGraph,
        decision: FrameDecision,
    ) -> None:
        """The ego's own decision on its pair with `member`: evidence for or against the
        ego's own track of it, which is an edge only while its views do not contradict it."""
        self._contradicts((self.ego, member), ego_graph, mate_graph, decision)

    def _contradicts(
        self,
        pair: Pair,
        graph_a: ObservationGraph,
        graph_b: ObservationGraph,
        decision: FrameDecision,
    ) -> bool:
        """Count the decision for or against the pair's track; True when it is contradicted
        (nope.team.contradiction)."""
        estimate = decision.estimate
        # Only a matcher's fix the track accepted clears it: an overlap, or a guided fix,
        # that prior-guided matching found is what a look-alike's own prior lets through.
        cleared = decision.outcome in ACCEPTED and not decision.guided
        if cleared or estimate is None or not estimate.confident:
            self._strikes.pop(pair, None)
            return False
        expected = covisible(estimate.pose, graph_a.positions, graph_b.positions, *self._view)
        if expected >= self.conf.contradiction_min_covisible:
            self._strikes[pair] = self._strikes.get(pair, 0) + 1
        return self._strikes.get(pair, 0) >= self.conf.contradiction_frames

    def _has_odometry(self, member: int, step: int) -> bool:
        anchored = self._anchored.get(member)
        return anchored is not None and anchored.tracker.ego.has(step)

    def leave(self, member: int) -> None:
        """A teammate left: its tracks end, and nothing of it stays in the graph (the
        ego's own track of it is its own tracker's to end)."""
        for anchored in self._anchored.values():
            anchored.leave(member)
        self._anchored.pop(member, None)
        self._odometry.pop(member, None)
        self._positions.pop(member, None)
        self._strikes = {p: n for p, n in self._strikes.items() if member not in p}
        self.schedule.forget(member)

    def frame(
        self, step: int, direct: list[Edge], decided: set[Pair] | frozenset = frozenset()
    ) -> TeamFrame:
        """The team at `step`: `direct` holds the ego's own confident tracks at `step`
        (`direct_edges`), `decided` the teammate pairs decided for this step; the other
        pairs' live tracks coast."""
        limit = self.conf.contradiction_frames
        edges = [e for e in direct if self._strikes.get((e.a, e.b), 0) < limit]
        for a, anchored in sorted(self._anchored.items()):
            if not anchored.tracker.ego.has(step):
                continue
            for b in anchored.tracker.teammates:
                packet = self._odometry.get(b)
                if (a, b) not in decided and packet is not None and packet.step == step:
                    anchored.tracker.receive(b, step, odometry=packet, fix=None)
            for estimate in anchored.tracker.frame(step):
                if estimate.confident:
                    edges.append(self._edge(a, estimate, RELAYED))
        check = check_cycles(edges, [self.ego], self.conf.cycle_chi2)
        # A track with few fixes is an edge only where tracks with enough already join its
        # ends, and agree with it.
        strong = [e for e in check.kept if e.support >= self.conf.min_edge_fixes]
        weak = [e for e in check.kept if e.support < self.conf.min_edge_fixes]
        kept = strong + [e for e in weak if vouched(e, strong, self.conf.cycle_chi2)]
        solved = solve(self.ego, kept, self.conf.robust_threshold)
        poses = {m: p for m, p in solved.items() if m != self.ego and self._certain(p)}
        self._positions = {m: p.pose[:2] for m, p in poses.items()}
        return TeamFrame(step, poses, kept, check.removed, check.loops, check.inconsistent)

    def _certain(self, pose: TeamPose) -> bool:
        return (
            pose.position_sigma_m <= self.conf.max_position_sigma_m
            and pose.yaw_sigma_deg <= self.conf.max_yaw_sigma_deg
        )

    @staticmethod
    def _edge(a: int, estimate: TrackEstimate, source: str) -> Edge:
        return Edge(
            a,
            int(estimate.teammate),
            np.asarray(estimate.pose, np.float64),
            np.asarray(estimate.covariance, np.float64),
            source,
            int(estimate.accepted_fixes),
        )


def direct_edges(ego: int, tracker: Tracker, step: int) -> list[Edge]:
    """The ego's own confident tracks at `step`, as edges, read without changing them (the
    ego's tracker applies its own rules at its own frames)."""
    edges = []
    for teammate in tracker.teammates:
        if tracker.state(teammate) not in CONFIDENT:
            continue
        found = tracker.predict(teammate, step)
        if found is not None:
            pose, covariance = found
            fixes = tracker.accepted_fixes(teammate)
            edges.append(Edge(ego, int(teammate), pose, covariance, DIRECT, fixes))
    return edges
