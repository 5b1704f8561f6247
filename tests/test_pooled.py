"""Multi-frame matching (nope.tracking.pooled): objects shared one or two at a time add up."""

from __future__ import annotations

import numpy as np

from nope.odometry import Odometry, between, compose
from nope.tracking.pooled import PooledMatcher, distinct_objects

EGO_SPEED, MATE_SPEED = 1.0, 0.8  # m per step, both straight ahead
MATE_START = np.array([30.0, 6.0, 0.4])  # the teammate in the ego frame at step 0
COVARIANCE = np.eye(3) * 0.05**2


def frame_at(step: int, landmarks: np.ndarray):
    """Both vehicles' views of `landmarks` (world = the ego's frame at step 0) at `step`."""
    ego = np.array([EGO_SPEED * step, 0.0, 0.0])
    mate = compose(MATE_START, [MATE_SPEED * step, 0.0, 0.0])

    def seen_from(pose):
        c, s = np.cos(pose[2]), np.sin(pose[2])
        d = landmarks[:, :2] - pose[:2]
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                                np.ones(len(d))])  # fmt: skip

    return ego, mate, seen_from(ego), seen_from(mate)


def test_objects_shared_one_per_frame_give_the_pose_that_no_single_frame_can():
    rng = np.random.default_rng(0)
    # Five landmarks, each seen by both vehicles in two frames only; every frame also has
    # two objects of each vehicle's own that the other never sees.
    landmarks = np.array([[40.0, 10, 0], [55, -4, 0], [48, 20, 0], [70, 8, 0], [62, -12, 0]])
    matcher = PooledMatcher({"min_objects": 4, "window_steps": 10})
    start_mate = None
    for step in range(10):
        ego, mate, ego_view, mate_view = frame_at(step, landmarks)
        shared = step // 2  # the landmark both see at this step
        own_e, own_m = rng.uniform(10, 60, (2, 3)), rng.uniform(10, 60, (2, 3))
        e = np.vstack([ego_view[shared : shared + 1], own_e])
        m = np.vstack([mate_view[shared : shared + 1], own_m])
        probs = np.full((3, 3), 0.01)
        probs[0, 0] = 0.9  # the network believes the true match
        probs[1, 2] = 0.3  # and one look-alike of the frame
        start_mate = start_mate if start_mate is not None else mate
        odometry = Odometry(0, step, between(start_mate, mate), np.zeros((3, 3)))
        matcher.add("m", step, e, m, np.repeat(COVARIANCE[None], 3, 0),
                    np.repeat(COVARIANCE[None], 3, 0), probs, odometry)  # fmt: skip
    ego_poses = {s: np.array([EGO_SPEED * s, 0.0, 0.0]) for s in range(10)}
    found = matcher.fix("m", 9, ego_poses.get)
    assert found is not None and found.objects == 5 and found.frames == 10
    truth = between(*frame_at(9, landmarks)[:2])
    np.testing.assert_allclose(found.pose, truth, atol=0.05)
    # Each frame alone shares one object: a window of one frame gives nothing.
    alone = PooledMatcher({"window_steps": 1})
    alone.add("m", 9, e, m, np.repeat(COVARIANCE[None], 3, 0), np.repeat(COVARIANCE[None], 3, 0),
              probs, odometry)  # fmt: skip
    assert alone.fix("m", 9, ego_poses.get) is None


def test_one_object_seen_in_many_frames_counts_once():
    sightings = np.array([[20.0, 1.0], [20.8, 1.3], [21.5, 0.9], [50.0, 3.0]])
    assert distinct_objects(sightings, sightings + 2.0, 2.5) == 2
    assert distinct_objects(sightings, sightings, 0.1) == 4


def test_an_unknown_setting_is_refused():
    import pytest

    with pytest.raises(ValueError, match="unknown multi-frame matching setting 'window'"):
        PooledMatcher({"window": 5})
