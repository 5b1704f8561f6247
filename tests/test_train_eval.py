import json

import numpy as np
import pytest
import torch
from helpers import v2x

from nope.batch import collate
from nope.checkpoint import export, load_checkpoint, model_from_checkpoint, save_checkpoint
from nope.dataset import Dataset
from nope.evaluate import GEOMATCH_RULE, GEOMATCH_SEARCH, Decisions, score, tune_verifier
from nope.train import TrainConfig, train, tune_decisions
from v2x.over_codec import (
    PQ_SUBVECTORS,
    checkpoint_codebooks,
    codebook_extras,
    codebook_from_state,
    codebook_to_state,
    evaluate_checkpoint,
    fit_codebook,
    received,
)

TINY = {"dim": 32, "pose_layers": 1, "consensus_steps": 1, "head": "sigmoid"}  # was the default


@pytest.fixture(scope="module")
def checkpoint(small_dataset, tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    config = TrainConfig(epochs=1, batch_size=16, max_pairs=64, validation_pairs=16, model=TINY)
    train(small_dataset, path, config, log=lambda _: None, progress=False)
    return path, config


def test_training_checkpoints_logs_and_resumes(small_dataset, checkpoint):
    path, config = checkpoint
    state = load_checkpoint(path)
    assert state["epoch"] == 1 and len(state["history"]) == 1
    assert path.with_name(path.name + ".log.jsonl").read_text().count("\n") == 1
    config.epochs = 2
    resumed = train(small_dataset, path, config, log=lambda _: None, progress=False)
    assert resumed["epoch"] == 2 and [h["epoch"] for h in resumed["history"]] == [1, 2]
    with pytest.raises(ValueError, match="another configuration"):
        train(
            small_dataset,
            path,
            TrainConfig(epochs=3, model=TINY),
            log=lambda _: None,
            progress=False,
        )


def test_export_is_small_and_equivalent(small_dataset, checkpoint, tmp_path):
    state = load_checkpoint(checkpoint[0])
    size = export(state, tmp_path / "slim.pt")
    assert size < (checkpoint[0]).stat().st_size / 2
    full, slim = (
        model_from_checkpoint(state),
        model_from_checkpoint(load_checkpoint(tmp_path / "slim.pt")),
    )
    data = collate([Dataset(small_dataset, "test")[k] for k in range(4)])
    with torch.no_grad():
        a, b = full(data)["match_probs"], slim(data)["match_probs"]
    assert torch.allclose(a, b, atol=2e-2)


def test_decisions_are_tuned_on_held_out_training_towns(small_dataset, checkpoint):
    path, config = checkpoint
    state = load_checkpoint(path)
    best = tune_decisions(state, small_dataset, config)
    sweep, geo = state["validation_sweep"], state["validation_geomatch_sweep"]
    assert best["tau"]["f1"] == max(row["f1"] for row in sweep)
    objective = [row["f1"] + row["overlap_accuracy"] for row in geo]
    assert best["geomatch"]["f1"] + best["geomatch"]["overlap_accuracy"] == max(objective)
    sizes = [len(v) for v in (*GEOMATCH_SEARCH.values(), *GEOMATCH_RULE.values())]
    assert len(geo) == np.prod(sizes)
    conf = state["model_conf"]
    assert conf["match_threshold"] == best["tau"]["threshold"]
    assert set(conf["geomatch"]) == {
        *GEOMATCH_SEARCH, *GEOMATCH_RULE, "verifier", "accept_probability"
    }  # fmt: skip
    verified = state["validation_verifier"]
    assert conf["geomatch"]["verifier"] == verified["verifier"] == best["verifier"]["verifier"]
    if verified["verifier"] is not None:  # the cut is F1 / 2 of the held-out pairs
        assert verified["accept_probability"] == pytest.approx(verified["f1"] / 2, abs=2e-3)
    model = model_from_checkpoint(state)  # the tuned settings are valid model settings
    assert model.conf.geomatch == conf["geomatch"]


def test_codec_round_trip_keeps_ids_aligned(small_dataset):
    pairs = [Dataset(small_dataset, "train")[k] for k in range(40)]
    big = max(pairs, key=lambda p: p.mate.num_nodes)
    arrived, size = received(big, budget=400)
    assert size <= 400 and 0 < arrived.mate.num_nodes < big.mate.num_nodes
    for node, object_id in zip(arrived.mate.positions, arrived.mate_object_ids):
        original = np.flatnonzero(big.mate_object_ids == object_id)
        assert np.min(np.abs(big.mate.positions[original] - node).max(axis=1)) < 0.01
    assert arrived.overlap == bool(len(arrived.correspondences()))
    book = fit_codebook(pairs)
    assert codebook_from_state(codebook_to_state(book)).fingerprint == book.fingerprint
    arrived, _ = received(big, quantizer="pca", book=book)
    cosine = (arrived.mate.features * big.mate.features).sum(axis=1)
    assert cosine.mean() > 0.8


def test_scores_count_claims_on_non_overlapping_pairs(small_dataset):
    pairs = [p for p in Dataset(small_dataset, "test")][:20]
    perfect = [
        Decisions(
            p.correspondences(), p.overlap, np.asarray(p.relative_pose) if p.overlap else None
        )
        for p in pairs
    ]
    result = score(pairs, perfect)
    assert result["f1"] == 1.0 and result["overlap_accuracy"] == 1.0 and result["nda"] == 1.0
    assert result["pe_median_m"] < 1e-9 and result["pose_recall_2m_5deg"] == 1.0
    negative = next(k for k, p in enumerate(pairs) if not p.overlap)
    wrong = list(perfect)
    wrong[negative] = Decisions(np.array([[0, 0]]), True, None)
    worse = score(pairs, wrong)
    assert worse["precision"] < 1.0 and worse["nda"] < 1.0 and worse["recall"] == 1.0


def test_evaluate_command_writes_every_key(small_dataset, checkpoint, tmp_path):
    out = tmp_path / "metrics.json"
    result = v2x(
        "evaluate",
        "--data",
        small_dataset,
        "--checkpoint",
        checkpoint[0],
        "--budget",
        "3000",
        "--max-pairs",
        "20",
        "--json",
        out,
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads(out.read_text())
    for key in (
        "pairs",
        "precision",
        "recall",
        "f1",
        "overlap_accuracy",
        "nda",
        "pose_rate",
        "pe_median_m",
        "pe_mean_m",
        "re_median_deg",
        "re_mean_deg",
        "re_chordal_mean",
        "pose_recall_2m_5deg",
        "packet_bytes_mean",
        "pairs_per_s",
        "tau_sweep",
    ):
        assert key in metrics, key
    assert metrics["pairs"] == 20 and metrics["packet_bytes_mean"] <= 3000
    assert len(metrics["tau_sweep"]) > 10
    bad = v2x(
        "evaluate",
        "--data",
        small_dataset,
        "--checkpoint",
        tmp_path / "none.pt",
        "--json",
        out,
        timeout=120,
    )
    assert bad.returncode == 2 and "checkpoint not found" in bad.stderr
    # the tiny checkpoint was trained without codebooks: asking for one is a clear error
    bad = v2x(
        "evaluate", "--data", small_dataset, "--checkpoint", checkpoint[0],
        "--quantizer", "pq", "--json", out, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2 and "carries no pq codebook" in bad.stderr


def test_evaluate_sends_pq_packets_with_the_checkpoints_codebook(small_dataset, checkpoint):
    """Both codebooks stored by `v2x train` come back from the checkpoint, and a forced
    pq evaluation sends m = 48 one-byte codes per node with the stored one."""
    pairs = [Dataset(small_dataset, "train")[k] for k in range(40)]
    extras = codebook_extras(pairs)
    books = checkpoint_codebooks(extras)
    assert set(books) == {"pca", "pq"} and books["pq"].subvectors == PQ_SUBVECTORS
    for book in books.values():
        again = codebook_from_state(codebook_to_state(book))
        assert type(again) is type(book) and again.fingerprint == book.fingerprint
    state = {**load_checkpoint(checkpoint[0]), **extras}
    path = checkpoint[0].with_name("with-books.pt")
    save_checkpoint(path, state)
    test = [Dataset(small_dataset, "test")[k] for k in range(6)]
    result = evaluate_checkpoint(small_dataset, str(path), quantizer="pq", max_pairs=6, sweep=False)
    header = 34 + 4
    per_node = PQ_SUBVECTORS + 6 + 1 + 1  # codes, int16 cm positions, class id, confidence
    nodes = np.mean([p.mate.num_nodes for p in test])
    assert header + per_node * nodes < result["packet_bytes_mean"] < header + 200 + per_node * nodes
    assert result["quantizer"] == "pq" and result["pairs"] == 6


def test_tune_verifier_keeps_the_share_rule_when_nothing_can_be_learned(small_dataset, checkpoint):
    """Held-out pairs with no pose of min_inliers matches (here: an unreachable minimum)
    give no verifier rather than an error, so an export on a tiny dataset still works."""
    model = model_from_checkpoint(load_checkpoint(checkpoint[0]))
    pairs = [Dataset(small_dataset, "train")[k] for k in range(8)]
    setting = {"min_score": 0.05, "candidates_per_node": 2, "alternatives": 1}
    result = tune_verifier(model, pairs, {**setting, "min_inliers": 10**6})
    assert result["verifier"] is None
    # nothing overlaps then: no match is found, and only the non-overlapping pairs are right
    assert result["recall"] == 0.0
    assert result["overlap_accuracy"] == np.mean([not p.overlap for p in pairs])


def test_tuning_sees_undecided_outcomes(small_dataset, checkpoint):
    """The sweep and the verifier fit must see every pose found, before any overlap rule:
    an outcome that the default share rule would reject keeps its matches there."""
    from nope import geomatch
    from nope.evaluate import _undecided, match_probabilities

    model = model_from_checkpoint(load_checkpoint(checkpoint[0]))
    pairs = [Dataset(small_dataset, "train")[k] for k in range(24)]
    setting = {"min_score": 0.0, "candidates_per_node": 3, "alternatives": 1}
    found = _undecided(pairs, match_probabilities(model, pairs), setting)
    assert all(not f.overlap and len(f.matches) == f.num_inliers for f in found)
    rejected = [f for f in found if f.num_inliers and not geomatch.decide(f, setting).overlap]
    assert rejected, "the untrained model should find some poses that the share rule rejects"
