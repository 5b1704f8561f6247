import hashlib
import json

import numpy as np
import pytest

from nope.dataset import Dataset, DatasetError, DatasetWriter, read_meta
from nope.stats import summarize
from v2x.pairs import generate, plan, town_seed
from v2x.world import ConfigError, DatasetConfig


def digest(path):
    return {
        str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in sorted(path.rglob("*"))
        if f.is_file()
    }


def test_same_seed_gives_a_byte_identical_dataset(tmp_path):
    config = DatasetConfig()
    config.sampling.pairs_per_town = 60
    one = generate(config, tmp_path / "one", 150, seed=3, workers=1)
    two = generate(config, tmp_path / "two", 150, seed=3, workers=2)  # worker count is free
    other = generate(config, tmp_path / "other", 150, seed=4, workers=1)
    assert digest(one) == digest(two)
    assert digest(one) != digest(other)


def test_splits_never_share_a_town(small_dataset):
    meta = read_meta(small_dataset)
    seeds = {s: {e["town_seed"] for e in meta["splits"][s]["shards"]} for s in ("train", "test")}
    assert seeds["train"] and seeds["test"]
    assert not seeds["train"] & seeds["test"]
    jobs = plan(DatasetConfig(), 100_000, seed=0)
    train = {j.seed for j in jobs if j.split == "train"}
    test = {j.seed for j in jobs if j.split == "test"}
    assert len(train) + len(test) == len(jobs) and not train & test
    assert town_seed(0, "train", 0) != town_seed(0, "test", 0)


def test_pairs_carry_consistent_ground_truth(small_dataset):
    dataset = Dataset(small_dataset, "train")
    stats = summarize(dataset)
    assert stats["pairs"] == len(dataset) == 300
    assert stats["overlap_fraction"] == pytest.approx(0.5, abs=0.02)
    assert stats["hard_negative_fraction"] > 0.5
    assert 0.2 < stats["non_covisible_fraction"] < 0.95
    for pair in dataset:
        k = len(pair.correspondences())
        assert pair.overlap == (k > 0)  # the paper's rule: one shared true object
        assert np.linalg.norm(pair.relative_pose[3:]) == pytest.approx(1.0)
        if pair.hard_negative:
            assert not pair.overlap
        assert np.all(np.diff(np.linalg.norm(pair.ego.positions, axis=1)) >= 0)  # range order


def test_stats_report_every_field(small_dataset):
    stats = summarize(Dataset(small_dataset, "test"))
    for key in (
        "pairs",
        "overlap_fraction",
        "objects_per_view",
        "non_covisible_fraction",
        "correspondences_per_overlapping_pair",
        "hard_negative_fraction",
    ):
        assert key in stats
    assert set(stats["objects_per_view"]) == {"mean", "p5", "p95"}
    assert (
        stats["objects_per_view"]["p5"]
        <= stats["objects_per_view"]["mean"]
        <= stats["objects_per_view"]["p95"]
    )


def test_existing_output_is_never_overwritten(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="already exists"):
        generate(DatasetConfig(), out, 10, seed=0)
    assert (out / "keep.txt").read_text() == "mine"


def test_overwrite_replaces_only_a_dataset(tmp_path):
    config = DatasetConfig()
    config.sampling.pairs_per_town = 20
    out = generate(config, tmp_path / "d", 20, seed=0)
    generate(config, out, 30, seed=1, overwrite=True)
    assert len(Dataset(out, "train")) + len(Dataset(out, "test")) == 30
    other = tmp_path / "notes"
    other.mkdir()
    (other / "a.txt").write_text("keep")
    with pytest.raises(DatasetError, match="meta.json is missing"):
        generate(config, other, 20, seed=0, overwrite=True)
    assert (other / "a.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "notes"]


def test_interrupted_generation_leaves_nothing_behind(tmp_path):
    config = DatasetConfig()
    config.sampling.pairs_per_town = 20

    def interrupt(_):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(config, tmp_path / "data", 60, seed=0, progress=interrupt)
    assert list(tmp_path.iterdir()) == []


def test_corrupt_datasets_are_named(small_dataset, tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        Dataset(tmp_path / "missing")
    half = tmp_path / "half"
    half.mkdir()
    with pytest.raises(DatasetError, match="meta.json is missing"):
        Dataset(half)
    (half / "meta.json").write_text("{not json")
    with pytest.raises(DatasetError, match="corrupt"):
        Dataset(half)
    # a truncated shard
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(small_dataset, copy)
    shard = copy / read_meta(copy)["splits"]["train"]["shards"][0]["file"]
    shard.write_bytes(shard.read_bytes()[:1000])
    with pytest.raises(DatasetError, match="shard-00000.npz"):
        Dataset(copy, "train")[0]
    meta = json.loads((copy / "meta.json").read_text())
    meta["version"] = 99
    (copy / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="version 99"):
        Dataset(copy)


def test_writer_validates_shapes(tmp_path):
    writer = DatasetWriter(tmp_path / "d", 4, {})
    bad = {
        "view_offsets": [0, 2],
        "view_pose": np.zeros((1, 7)),
        "view_vehicle": [0],
        "view_step": [0],
        "positions": np.zeros((3, 3)),
        "features": np.zeros((3, 4)),
        "class_ids": [0, 0, 0],
        "confidences": [1, 1, 1],
        "object_ids": [1, 2, 3],
        "true_positions": np.zeros((3, 3)),
        "pair_views": [[0, 0]],
        "pair_pose": np.zeros((1, 7)),
        "pair_overlap": [True],
        "pair_hard_negative": [False],
    }
    with pytest.raises(DatasetError, match="view_offsets"):
        writer.add_shard("train", bad)
    writer.abort()


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="unknown configuration key 'world.hfov'"):
        DatasetConfig.from_dict({"world": {"hfov": 90}})
    with pytest.raises(ConfigError, match="'sampling.pairs_per_twn'.*pairs_per_town"):
        DatasetConfig.from_dict({"sampling": {"pairs_per_twn": 9}})
    with pytest.raises(ConfigError, match="'hfov_deg'"):
        DatasetConfig.from_dict({"world": {"hfov_deg": -3}})
    with pytest.raises(ConfigError, match="expected int"):
        DatasetConfig.from_dict({"world": {"blocks_x": "four"}})
    config = DatasetConfig.from_dict({"world": {"hfov_deg": 100}, "sampling": {}})
    assert config.world.hfov_deg == 100.0
