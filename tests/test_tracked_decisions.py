"""The ego's tracked decision at a frame (nope.tracking.decisions.TrackedEgo)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from nope.graph import ObservationGraph
from nope.odometry import Odometry, compose, pose_from_se2
from nope.tracking import Fix, PacketOutcome, Tracker, TrackerConfig, TrackState
from nope.tracking.decisions import TrackedEgo

MATE = "mate"
MATE_POSE = np.array([20.0, 3.0, 0.2])  # the teammate in the ego frame; both stand still
OBJECTS = np.array([[30.0, 5.0], [35.0, -4.0], [28.0, 12.0], [40.0, 2.0], [33.0, 9.0]])


def graph(points: np.ndarray) -> ObservationGraph:
    n = len(points)
    positions = np.column_stack([points, np.ones(n)]).astype(np.float32)
    return ObservationGraph(
        positions, np.ones((n, 8), np.float32), np.zeros(n, np.int64), np.ones(n, np.float32)
    )


def seen_from_mate(points: np.ndarray) -> np.ndarray:
    c, s = np.cos(MATE_POSE[2]), np.sin(MATE_POSE[2])
    return (points - MATE_POSE[:2]) @ np.array([[c, -s], [s, c]])


def prediction(pose: np.ndarray | None, matches: np.ndarray, probs: np.ndarray):
    """What the matcher said: a geometric pose from `matches` (None: no overlap found)."""
    return SimpleNamespace(
        overlap=pose is not None,
        geometric_success=pose is not None,
        matches=matches.reshape(-1, 2).astype(np.int64),
        pose=pose_from_se2(pose) if pose is not None else np.full(7, np.nan),
        num_inliers=len(matches),
        match_probs=probs,
    )


def still(step: int) -> Odometry:
    return Odometry(0, step, np.zeros(3), np.eye(3) * 1e-8)


def confident_ego() -> tuple[TrackedEgo, int]:
    """A TrackedEgo whose track of the teammate is confirmed by five perfect fixes."""
    ego = TrackedEgo()
    both = graph(OBJECTS), graph(seen_from_mate(OBJECTS))
    every = np.array([[k, k] for k in range(len(OBJECTS))])
    probs = np.eye(len(OBJECTS))
    for step in range(5):
        ego.ego_odometry(still(step))
        ego.decide(MATE, step, *both, prediction(MATE_POSE, every, probs), still(step))
    assert ego.tracker.state(MATE) is TrackState.CONFIRMED
    return ego, 5


def test_a_rejected_look_alike_fix_leaves_the_overlap_to_the_prior():
    ego, step = confident_ego()
    # The views share one object (the first); the teammate also sees two look-alikes 10 m
    # to its left, and the matcher aligned those: a fix 10 m off, which the track rejects.
    shared = OBJECTS[:1]
    look_alikes = OBJECTS[1:3] + np.array([0.0, 10.0])
    ego_view = graph(np.vstack([shared, OBJECTS[1:3]]))
    mate_view = graph(seen_from_mate(np.vstack([shared, look_alikes])))
    wrong = compose(MATE_POSE, np.array([0.0, -10.0, 0.0]))
    probs = np.array([[0.3, 0.0, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 0.9]])
    said = prediction(wrong, np.array([[1, 1], [2, 2]]), probs)
    ego.ego_odometry(still(step))
    decision = ego.decide(MATE, step, ego_view, mate_view, said, still(step))
    assert decision.outcome is PacketOutcome.REJECTED
    assert decision.overlap and decision.guided  # the shared object passes the prior's gate
    np.testing.assert_allclose(decision.pose[:2], MATE_POSE[:2], atol=0.05)

    # The same wrong fix with no shared object: no overlap.
    mate_view = graph(seen_from_mate(np.vstack([OBJECTS[3:4] + [0.0, 30.0], look_alikes])))
    ego.ego_odometry(still(step + 1))
    decision = ego.decide(MATE, step + 1, ego_view, mate_view, said, still(step + 1))
    assert decision.outcome is PacketOutcome.REJECTED and not decision.overlap


def test_a_tentative_track_outlives_an_uncertain_first_fix():
    """Fixes of 4 m sigma: a tentative track takes them and fuses them; a confirmed one may
    not be that uncertain."""
    covariance = np.diag([4.0**2, 4.0**2, np.radians(2.0) ** 2])
    rng = np.random.default_rng(0)

    def states(conf: TrackerConfig) -> list:
        tracker, out = Tracker(conf), []
        for step in range(8):
            tracker.ego_odometry(still(step))
            noisy = MATE_POSE + rng.normal(0.0, [1.0, 1.0, 0.01])
            tracker.receive(MATE, step, still(step), Fix(noisy, covariance, num_inliers=3))
            out.extend(e.state for e in tracker.frame(step))
        return out

    kept = states(TrackerConfig(tentative_max_position_sigma_m=6.0))
    # fused, five fixes know the pose to about 4 / sqrt(5) m: the fifth confirms the track
    assert kept == [TrackState.TENTATIVE] * 4 + [TrackState.CONFIRMED] * 4
    strict = states(TrackerConfig(tentative_max_position_sigma_m=3.0))
    assert strict[0] is TrackState.DROPPED


def test_tracker_settings_come_with_the_decisions_and_are_checked():
    import pytest

    from nope.tracking.decisions import TrackedDecisions

    given = TrackedDecisions(tracker={"estimate_drift": False, "window_s": 4})
    ego = TrackedEgo(TrackerConfig(gate_chi2=9.0), given)
    conf = ego.tracker.conf
    assert not conf.estimate_drift and conf.window_s == 4 and conf.gate_chi2 == 9.0
    assert TrackedEgo().tracker.conf == TrackerConfig()
    for wrong, message in [
        ({"nope": 1}, "unknown tracker setting 'nope'"),
        ({"odometry_noise": {}}, "unknown tracker setting"),  # not a number, flag or name
        ({"estimate_drift": 1}, "must be a bool"),
        ({"window_s": True}, "must be a float"),
        ({"window_s": -1.0}, "window_s must be > 0"),
        ({"robust_loss": "l2"}, "robust_loss must be one of"),
    ]:
        with pytest.raises(ValueError, match=message):
            TrackedDecisions(tracker=wrong)
