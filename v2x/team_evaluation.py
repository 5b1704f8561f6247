"""The ego over team scenes: pairwise against team, on the same frames.

Every step of a scene (v2x.team_scenes) goes as it would in the ego: the ego's own odometry
and every teammate's packet odometry, NOPE on the ego's pair with each teammate and on the
teammate pairs the schedule chooses (one batch per frame), then nope.team.TeamEgo. The
pairwise method is the ego's own tracks alone (a TrackedEgo, as in
`v2x evaluate --sequences`), the team method the pose graph over those and the teammates'
tracks; both come from the same run, so they see the same packets and predictions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nope.odometry import pose_from_se2, se2_from_pose
from nope.pose import relative_pose
from nope.sequence_metrics import FALSE_TRACK_M, pose_errors
from nope.team import TeamConfig, TeamEgo, direct_edges
from nope.team.metrics import MemberFrame
from nope.tracking import TrackerConfig
from nope.tracking.decisions import TrackedDecisions, TrackedEgo
from v2x.ego_truth import joined_members
from v2x.team_scenes import EGO, TeamScene


@dataclass
class SceneRun:
    """One scene through NOPE and the team ego."""

    pairwise: list[MemberFrame] = field(default_factory=list)
    team: list[MemberFrame] = field(default_factory=list)
    wrong_edges: int = 0  # edges (confident tracks) more than 5 m off, frame by frame
    wrong_caught: int = 0  # ... of them removed by the cycle check
    right_removed: int = 0  # right edges the cycle check removed
    edges: int = 0
    loops: int = 0
    inconsistent_loops: int = 0
    pairs_per_frame: list[int] = field(default_factory=list)  # pairs NOPE decided
    network_s: list[float] = field(default_factory=list)  # per frame
    pairwise_s: list[float] = field(default_factory=list)  # the ego's own tracks, per frame
    team_s: list[float] = field(default_factory=list)  # the team layer on top, per frame


def _predict(model: Any, pairs: list[tuple[Any, Any]]) -> list[Any]:
    import torch

    from nope.batch import collate_graphs
    from nope.predict import predict

    if not pairs:
        return []
    with torch.inference_mode():
        data = collate_graphs([p[0] for p in pairs], [p[1] for p in pairs], model.conf.max_nodes)
        return predict(model, data)


def _truth(scene_step, a: int, b: int) -> np.ndarray:
    """Member b's true pose in member a's frame [7]."""
    return relative_pose(scene_step.members[a].pose, scene_step.members[b].pose)


def run_scene(
    model: Any,
    scene: TeamScene,
    index: int,
    conf: TeamConfig | None = None,
    tracker_conf: TrackerConfig | None = None,
    decisions: TrackedDecisions | None = None,
) -> SceneRun:
    """Both methods over one scene."""
    ego = TeamEgo(EGO, conf, tracker_conf, decisions)
    own = TrackedEgo(tracker_conf, decisions)  # the ego's own tracks: the pairwise method
    run = SceneRun()
    mates = list(range(1, scene.vehicles))
    for now in scene.steps:
        step, views = now.step, now.members
        began = time.perf_counter()
        own.ego_odometry(views[EGO].odometry)
        for m in mates:
            ego.teammate_odometry(m, views[m].odometry)
        chosen = ego.pairs(step, mates)
        planned = time.perf_counter()
        jobs = [(views[EGO].graph, views[m].graph) for m in mates]
        jobs += [(views[a].graph, views[b].graph) for a, b in chosen]
        predictions = _predict(model, jobs)
        predicted = time.perf_counter()
        pairwise_pose = {}
        for m, prediction in zip(mates, predictions):
            decision = own.decide(
                m, step, views[EGO].graph, views[m].graph, prediction, views[m].odometry
            )
            pairwise_pose[m] = decision.pose
            ego.vet_direct(m, views[EGO].graph, views[m].graph, decision)
        own.tracker.frame(step)
        direct_done = time.perf_counter()
        for (a, b), prediction in zip(chosen, predictions[len(mates) :]):
            ego.decide_pair(
                (a, b), step, views[a].graph, views[b].graph, prediction, views[b].odometry
            )
        frame = ego.frame(step, direct_edges(EGO, own.tracker, step), set(chosen))
        done = time.perf_counter()
        run.network_s.append(predicted - planned)
        run.pairwise_s.append(direct_done - predicted)
        run.team_s.append((planned - began) + (done - direct_done))
        run.pairs_per_frame.append(len(jobs))
        _judge_edges(run, now, frame)
        joined = joined_members(EGO, {m: view.object_ids for m, view in enumerate(views)})
        for m in mates:
            truth = _truth(now, EGO, m)
            pe, re = pose_errors(pairwise_pose[m], truth)
            run.pairwise.append(MemberFrame(index, m, step, m in joined, pe, re, True))
            team_pose = frame.poses.get(m)
            pose = None if team_pose is None else pose_from_se2(team_pose.pose)
            pe, re = pose_errors(pose, truth)
            direct = team_pose is not None and team_pose.direct
            run.team.append(MemberFrame(index, m, step, m in joined, pe, re, direct))
    return run


def _judge_edges(run: SceneRun, now, frame) -> None:
    """Count the frame's wrong edges, and which the cycle check caught."""
    run.loops += frame.loops
    run.inconsistent_loops += frame.inconsistent
    for edges, removed in ((frame.edges, False), (frame.removed, True)):
        for edge in edges:
            truth = se2_from_pose(_truth(now, edge.a, edge.b))
            wrong = float(np.linalg.norm(edge.pose[:2] - truth[:2])) > FALSE_TRACK_M
            run.edges += 1
            run.wrong_edges += wrong
            run.wrong_caught += wrong and removed
            run.right_removed += removed and not wrong
