"""Datasets of tracks (format version 2): consecutive steps of (ego, teammate) couples."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import v2x

from nope.dataset import SEQUENCE_FORMAT_VERSION, Dataset, DatasetError, load_shard, read_meta


def test_tracks_are_consecutive_steps_of_one_couple_crossing_overlap(tracks_dataset):
    meta = read_meta(tracks_dataset)
    assert meta["version"] == SEQUENCE_FORMAT_VERSION and meta["sequences"]["track_steps"] == 30
    tracks = [t for split in ("train", "test") for t in Dataset(tracks_dataset, split).tracks()]
    assert len(tracks) == 6
    for track in tracks:
        assert len(track.pairs) == 30
        assert np.array_equal(np.diff(track.steps), np.ones(29))
        assert track.ego_vehicle != track.mate_vehicle
        overlap = [p.overlap for p in track.pairs]
        assert 0 < sum(overlap) < len(overlap)  # it crosses overlap and non-overlap
        for pair, step, ego, mate in zip(
            track.pairs, track.steps, track.ego_odometry, track.mate_odometry
        ):
            assert ego.step == mate.step == step and ego.reference_step == 0
            assert pair.overlap == (len(pair.correspondences()) > 0)
            assert np.all(np.linalg.eigvalsh(ego.covariance) >= -1e-12)


def test_the_odometry_follows_the_true_motion(tracks_dataset):
    """Between the first and last step of a track, the odometry's motion and the true motion
    agree within a few sigma of the odometry's own covariance."""
    from nope.odometry import between, se2_from_pose

    track = next(Dataset(tracks_dataset, "train").tracks())
    shard = Dataset(tracks_dataset, "train").shard(0)
    views = shard.arrays["pair_views"][: len(track.pairs), 0]
    true_first, true_last = (se2_from_pose(shard.arrays["view_pose"][v]) for v in views[[0, -1]])
    true_motion = between(true_first, true_last)
    motion, covariance = track.ego_odometry[0].increment(track.ego_odometry[-1])
    error = motion - true_motion
    error[2] = (error[2] + np.pi) % (2 * np.pi) - np.pi
    sigma = np.sqrt(np.diag(covariance)) + 1e-9
    assert np.all(np.abs(error) <= 5 * sigma + 1e-6)


def test_a_dataset_of_pairs_has_no_tracks(small_dataset):
    with pytest.raises(DatasetError, match="holds pairs, not tracks"):
        next(Dataset(small_dataset, "test").tracks())


def test_readers_refuse_what_they_cannot_read(tracks_dataset, tmp_path):
    meta = json.loads((tracks_dataset / "meta.json").read_text())
    (tmp_path / "future").mkdir()
    (tmp_path / "future" / "meta.json").write_text(json.dumps({**meta, "version": 3}))
    with pytest.raises(DatasetError, match="format version 3 is not supported"):
        read_meta(tmp_path / "future")
    entry = meta["splits"]["train"]["shards"][0]["file"]
    with np.load(tracks_dataset / entry) as data:
        arrays = {key: data[key] for key in data.files}
    arrays["track_offsets"] = arrays["track_offsets"][:-1]  # the last track's end is lost
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DatasetError, match="track_offsets"):
        load_shard(tmp_path / "bad.npz", meta["feature_dim"], SEQUENCE_FORMAT_VERSION)


def test_the_command(tmp_path):
    out = tmp_path / "cmd"
    result = v2x(
        *("dataset", "--out", out, "--sequences", "--tracks", 2, "--track-steps", 20),
        *("--seed", 4, "--quiet", "--workers", 1),
    )
    assert result.returncode == 0, result.stderr
    assert "wrote 2 tracks of 20 steps" in result.stdout
    both = v2x("dataset", "--out", tmp_path / "x", "--pairs", 5, "--sequences", "--tracks", 2)
    assert both.returncode == 2 and "either --pairs N, or --sequences" in both.stderr
