"""The team layer (nope.team): chains through teammates, the cycle check, leaving, budget."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from nope.graph import ObservationGraph
from nope.odometry import Odometry, between, compose, pose_from_se2
from nope.team import (
    DIRECT,
    RELAYED,
    Edge,
    PairSchedule,
    TeamConfig,
    TeamEgo,
    check_cycles,
    direct_edges,
    solve,
)
from nope.team.cycles import loop_chi2
from nope.team.schedule import all_pairs
from nope.tracking.decisions import TrackedDecisions, TrackedEgo

EGO, A, B, C = 0, 1, 2, 3
# Where every member is, in a world frame nobody knows: ego, A, B, C.
WORLD = {
    EGO: np.array([0.0, 0.0, 0.0]),
    A: np.array([60.0, 30.0, 0.4]),
    B: np.array([25.0, 8.0, -0.2]),
    C: np.array([10.0, -20.0, 1.2]),
}
EDGE_COVARIANCE = np.diag([0.04, 0.04, 1e-4])


def edge(a: int, b: int, source: str = RELAYED, offset=(0.0, 0.0, 0.0), support=20) -> Edge:
    truth = between(WORLD[a], WORLD[b])
    return Edge(a, b, truth + np.asarray(offset), EDGE_COVARIANCE, source, support)


def test_a_chain_of_two_edges_gives_the_far_teammate_its_pose_through_the_middle_one():
    poses = solve(EGO, [edge(EGO, B, DIRECT), edge(B, A)], robust_threshold=2.8)
    assert set(poses) == {EGO, B, A}
    np.testing.assert_allclose(poses[A].pose, WORLD[A], atol=1e-6)
    assert poses[A].path == (EGO, B, A) and poses[A].via == B and not poses[A].direct
    assert poses[B].direct and poses[B].path == (EGO, B)
    # Reached through B, A is less certain than B
    assert poses[A].position_sigma_m > poses[B].position_sigma_m


def test_a_member_no_edge_joins_to_the_ego_gets_no_pose():
    poses = solve(EGO, [edge(EGO, B, DIRECT), edge(A, C)], robust_threshold=2.8)
    assert set(poses) == {EGO, B}


@pytest.mark.parametrize("wrong", [(A, B), (EGO, A)])
def test_a_planted_wrong_edge_in_a_4_cycle_is_found_and_removed(wrong):
    # Ego, A, B and C all see one another: loops of 3 and 4, one edge 10 m off.
    edges = []
    for a, b in all_pairs([EGO, A, B, C]):
        source = DIRECT if a == EGO else RELAYED
        offset = (10.0, 0.0, 0.0) if (a, b) == wrong else (0.0, 0.0, 0.0)
        edges.append(edge(a, b, source, offset))
    check = check_cycles(edges, [EGO], chi2_bound=TeamConfig().cycle_chi2)
    assert [(e.a, e.b) for e in check.removed] == [wrong]
    assert check.loops == 3 and check.inconsistent >= 1
    poses = solve(EGO, check.kept, robust_threshold=2.8)
    for member in (A, B, C):
        np.testing.assert_allclose(poses[member].pose, WORLD[member], atol=1e-6)


def test_on_a_lone_loop_the_tie_goes_against_the_teammate_edge_with_fewer_fixes():
    edges = [
        edge(EGO, A, DIRECT),
        edge(A, B, offset=(0.0, 8.0, 0.0), support=6),
        edge(B, C, support=30),
        edge(EGO, C, DIRECT),
    ]
    check = check_cycles(edges, [EGO], chi2_bound=TeamConfig().cycle_chi2)
    assert [(e.a, e.b) for e in check.removed] == [(A, B)]


def test_a_consistent_noisy_loop_is_chi_square_with_3_degrees_of_freedom():
    rng = np.random.default_rng(3)
    path = [(EGO, A), (A, B), (B, C), (C, EGO)]
    cov = np.diag([0.09, 0.04, 4e-4])
    values = []
    for _ in range(400):
        walk = []
        for a, b in path:
            noise = rng.multivariate_normal(np.zeros(3), cov)
            # a right perturbation of the true motion, in its own frame
            walk.append(Edge(a, b, compose(between(WORLD[a], WORLD[b]), noise), cov, RELAYED, 9))
        values.append(loop_chi2(EGO, walk))
    assert 2.6 < np.mean(values) < 3.4
    assert np.mean(np.array(values) > TeamConfig().cycle_chi2) < 0.03


# TeamEgo end to end, on synthetic views: every member sees a few landmarks.

LANDMARKS = {  # which landmarks each member sees: ego and B share, B and A share
    EGO: [0, 1, 2, 3, 4, 5],
    B: [3, 4, 5, 6, 7, 8],
    A: [6, 7, 8, 9, 10, 11],
}
POINTS = np.random.default_rng(0).uniform(-40, 90, size=(12, 2))


def view(member: int) -> ObservationGraph:
    frame = WORLD[member]
    c, s = np.cos(frame[2]), np.sin(frame[2])
    local = (POINTS[LANDMARKS[member]] - frame[:2]) @ np.array([[c, -s], [s, c]])
    positions = np.column_stack([local, np.ones(len(local))]).astype(np.float32)
    n = len(positions)
    return ObservationGraph(
        positions, np.ones((n, 8), np.float32), np.zeros(n, np.int64), np.ones(n, np.float32)
    )


def prediction(a: int, b: int):
    """What a perfect matcher says of (a's graph, b's graph)."""
    shared = [k for k in LANDMARKS[a] if k in LANDMARKS[b]]
    matches = np.array([[LANDMARKS[a].index(k), LANDMARKS[b].index(k)] for k in shared])
    pose = pose_from_se2(between(WORLD[a], WORLD[b]))
    return SimpleNamespace(
        overlap=bool(shared),
        geometric_success=bool(shared),
        matches=matches.reshape(-1, 2).astype(np.int64),
        pose=pose,
        num_inliers=len(shared),
        match_probs=None,
    )


def still(step: int) -> Odometry:
    """A vehicle that stands still, with a well-known odometry."""
    return Odometry(0, step, np.zeros(3), np.eye(3) * 1e-8)


def run_frames(team: TeamEgo, own: TrackedEgo, steps, members=(A, B), pair=(A, B)):
    frame = None
    for step in steps:
        own.ego_odometry(still(step))
        for m in members:
            team.teammate_odometry(m, still(step))
            own.decide(m, step, view(EGO), view(m), prediction(EGO, m), still(step))
        chosen = team.pairs(step, list(members))
        for a, b in chosen:
            if (a, b) == pair:
                team.decide_pair((a, b), step, view(a), view(b), prediction(a, b), still(step))
        own.tracker.frame(step)
        frame = team.frame(step, direct_edges(EGO, own.tracker, step), set(chosen))
    return frame


def test_the_team_ego_gives_a_teammate_that_never_overlaps_it_a_pose_through_another():
    team, own = TeamEgo(EGO, TeamConfig(min_edge_fixes=5)), TrackedEgo()
    frame = run_frames(team, own, range(10))
    assert prediction(EGO, A).overlap is False  # the ego never sees what A sees
    assert set(frame.poses) == {A, B}
    np.testing.assert_allclose(frame.poses[A].pose, WORLD[A], atol=0.05)
    assert frame.poses[A].via == B and not frame.poses[A].direct
    assert frame.poses[B].direct


def test_a_teammate_that_leaves_is_dropped_from_the_graph():
    team, own = TeamEgo(EGO, TeamConfig(min_edge_fixes=5)), TrackedEgo()
    run_frames(team, own, range(10))
    team.leave(B)
    own.leave(B)
    frame = run_frames(team, own, range(10, 12), members=(A,))
    assert B not in team.members
    assert frame.poses == {}  # A was reached only through B
    assert all(B not in (e.a, e.b) for e in frame.edges)


def test_the_schedule_keeps_to_its_budget_and_tries_every_pair_in_turn():
    conf = TeamConfig(pairs_per_frame=8, exploration_share=0.25)
    schedule = PairSchedule(conf)
    members = list(range(1, 17))  # 15 teammates... and one more: 120 pairs
    pairs = all_pairs(members)
    tried: set = set()
    tracked = [(1, 2), (3, 4)]
    frames = 0
    while len(tried) < len(pairs):
        chosen = schedule.choose(frames, members, tracked, positions={})
        assert len(chosen) <= conf.pairs_per_frame
        assert set(tracked) <= set(chosen)  # live tracks are fed first
        assert len(set(chosen)) == len(chosen)
        tried.update(chosen)
        frames += 1
        assert frames < 100
    # 2 tracked pairs take 2 slots, exploration the other 6: 118 pairs in 20 frames
    assert frames == 20


def test_the_schedule_prefers_pairs_the_team_poses_predict_to_overlap():
    schedule = PairSchedule(TeamConfig(pairs_per_frame=4, exploration_share=0.25))
    positions = {1: np.array([0.0, 0.0]), 2: np.array([30.0, 0.0]), 3: np.array([500.0, 0.0])}
    chosen = schedule.choose(0, [1, 2, 3, 4, 5, 6], [], positions)
    assert chosen[0] == (1, 2)  # 30 m apart; (1, 3) and (2, 3) are out of range
    assert len(chosen) == 4


def test_the_team_config_refuses_what_cannot_work():
    with pytest.raises(ValueError, match="exploration_share"):
        TeamConfig(exploration_share=1.5).validate()
    with pytest.raises(ValueError, match="pairs_per_frame"):
        TeamConfig(pairs_per_frame=-1).validate()


def line_graph(xs) -> ObservationGraph:
    """Objects straight ahead of a vehicle, at ranges `xs`."""
    positions = np.array([[x, 0.0, 1.0] for x in xs], np.float32)
    n = len(positions)
    return ObservationGraph(
        positions, np.ones((n, 8), np.float32), np.zeros(n, np.int64), np.ones(n, np.float32)
    )


def look_alike(overlap: bool, ahead_m: float):
    """A's objects at 30, 40, 50 m taken for B's at 10, 20, 30 m: B `ahead_m` ahead of A."""
    matches = np.array([[2, 0], [3, 1], [4, 2]]) if overlap else np.zeros((0, 2), np.int64)
    return SimpleNamespace(
        overlap=overlap,
        geometric_success=overlap,
        matches=matches,
        pose=pose_from_se2(np.array([ahead_m, 0.0, 0.0])),
        num_inliers=len(matches),
        match_probs=None,
    )


@pytest.mark.parametrize("guided", [False, True])
@pytest.mark.parametrize("ahead_m", [20.0, 200.0])
def test_a_track_the_views_keep_contradicting_is_ended(ahead_m, guided):
    conf = TeamConfig(min_edge_fixes=1, contradiction_frames=10)
    # With guided fixes the look-alike's own prediction keeps finding A's objects where it
    # puts B's, every frame: fixes it fuses, which must not clear it.
    team = TeamEgo(EGO, conf, decisions=TrackedDecisions(guided_fixes=guided))
    probabilities = np.ones((7, 5))
    graph_a = line_graph([10, 20, 30, 40, 50, 60, 70])
    graph_b = line_graph([10, 20, 30, 40, 50])
    guided_fixes = 0
    # 20 m ahead, each view would see the other's objects: no match says the track is
    # wrong. 200 m ahead, neither would: no match is what the track expects.
    for step in range(40):
        for member in (A, B):
            team.teammate_odometry(member, still(step))
        fix = step < 6  # six look-alike fixes confirm the track, then nothing matches
        prediction = look_alike(fix, ahead_m)
        prediction.match_probs = probabilities
        decision = team.decide_pair((A, B), step, graph_a, graph_b, prediction, still(step))
        guided_fixes = guided_fixes + (decision.guided and decision.outcome.value == "accepted")
        frame = team.frame(step, [], {(A, B)})
        if step == 6:
            assert [(e.a, e.b) for e in frame.edges] == [(A, B)]
    assert [(e.a, e.b) for e in frame.edges] == ([] if ahead_m < 80 else [(A, B)])
    assert (guided_fixes > 0) == (guided and ahead_m < 80)


def test_a_doubtful_edge_needs_trusted_ones_to_vouch_for_it_not_another_doubtful_one():
    from nope.team.cycles import vouched

    bound = TeamConfig().cycle_chi2
    strong = edge(EGO, B, DIRECT, support=40)
    # A look-alike of C that the ego and B both see: their two edges agree with each other
    # around the loop ego - B - C, 30 m off the truth.
    ghost_c = WORLD[C] + np.array([30.0, 0.0, 0.0])  # the ego's frame is the world's
    ghost = [
        Edge(EGO, C, between(WORLD[EGO], ghost_c), EDGE_COVARIANCE, DIRECT, 5),
        Edge(B, C, between(WORLD[B], ghost_c), EDGE_COVARIANCE, RELAYED, 5),
    ]
    assert check_cycles([strong, *ghost], [EGO], bound).removed == []  # the loop agrees
    assert not any(vouched(e, [strong], bound) for e in ghost)
    # The same doubtful edge, right: the trusted path ego - B vouches for B - C's partner
    assert vouched(edge(EGO, C, DIRECT, support=5), [strong, edge(B, C, support=40)], bound)
    assert not vouched(edge(A, C, support=5), [strong], bound)  # nothing trusted reaches A


def test_the_team_ego_keeps_a_correlated_look_alike_out_of_the_graph():
    team = TeamEgo(EGO, TeamConfig(min_edge_fixes=10))
    strong = edge(EGO, B, DIRECT, support=40)
    ghost_direct = edge(EGO, C, DIRECT, (30.0, 0.0, 0.0), 5)
    frame = team.frame(0, [strong, ghost_direct])
    assert set(frame.poses) == {B}  # C's only edge has 5 fixes and nothing vouches for it
