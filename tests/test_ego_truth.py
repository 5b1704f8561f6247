"""The ego's ground truth (v2x.ego_truth): frozen snapshots, true matches and poses, scores."""

from __future__ import annotations

import numpy as np
import pytest

import codec
from v2x.ego_truth import Snapshot, Truth, ground_truth, score
from v2x.world import World

SEED = 2  # in this town vehicles 0, 1 and 2 see common objects nearly all the time


def test_snapshot_detects_like_a_fresh_world():
    world = World(None, SEED)
    world.step(20)
    frozen = Snapshot(world)
    world.step(7)  # the original moves on; the snapshot must not
    fresh = World(None, SEED)
    fresh.step(20)
    assert frozen.step_index == 20
    for vehicle in range(5):
        a, b = frozen.detect(vehicle), fresh.detect(vehicle)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(frozen.vehicle_pose(vehicle), fresh.vehicle_pose(vehicle))


def test_ground_truth_follows_the_nodes_the_codec_kept():
    world = World(None, SEED)
    world.step(10)
    own, mate = world.observe(0), world.observe(1)
    data = codec.encode(mate.graph, budget=1200, sender_id=1, timestamp_ns=10 * 10**8)
    packet = codec.decode(data)
    assert packet.dropped  # the budget forces the codec to drop nodes
    truth = ground_truth(Snapshot(world), own, 1, packet, max_nodes=128)
    assert truth is not None
    kept_ids = mate.object_ids[packet.node_index]
    for i, j in truth.matches:
        assert own.object_ids[i] == kept_ids[j] >= 0
    expected = {(i, j) for i in range(len(own.object_ids)) for j in range(len(kept_ids))}
    expected = {(i, j) for i, j in expected if own.object_ids[i] == kept_ids[j] >= 0}
    assert {tuple(m) for m in truth.matches.tolist()} == expected
    assert truth.overlap == bool(expected)
    # A packet of another world (node count differs) is refused, not scored wrongly.
    other = codec.decode(codec.encode(mate.graph.subgraph(np.arange(2)), sender_id=1))
    assert ground_truth(Snapshot(world), own, 1, other, max_nodes=128) is None


def test_score_counts_matches_and_gives_pose_errors_only_where_both_overlap():
    pose = np.array([1.0, 2.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    truth = Truth(np.array([[0, 0], [1, 2]]), True, pose)
    scored = score(truth, np.array([[0, 0], [2, 1]]), True, pose + [0.0, 3.0, 0, 0, 0, 0, 0])
    assert (scored.counts.tp, scored.counts.fp, scored.counts.fn) == (1, 1, 1)
    assert scored.pe_m == pytest.approx(3.0) and scored.re_deg == pytest.approx(0.0)
    assert score(truth, np.zeros((0, 2), np.int64), False, pose).pe_m is None
    assert score(truth, truth.matches, True, np.full(7, np.nan)).re_deg is None
    nothing = Truth(np.zeros((0, 2), np.int64), False, pose)
    assert score(nothing, np.array([[0, 0]]), True, pose).pe_m is None
