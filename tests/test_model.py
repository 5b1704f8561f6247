"""NOPE model, batching and losses: shapes, masks, padding, equivariance, empty graphs, overfit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nope import predict
from nope.batch import canonical_order, canonicalize, collate, collate_graphs
from nope.checkpoint import checkpoint_state, model_from_checkpoint
from nope.dataset import PairRecord
from nope.graph import ObservationGraph
from nope.losses import NOPELoss, balanced_bce, chordal_loss, dustbin_nll
from nope.model import NOPE
from nope.pose import quaternion_from_yaw

D = 384
# the paper's architecture, narrower: keeps the tests fast (the sigmoid head, which these
# tests were written for; the default is the shipped model's dustbin head)
SMALL = {"dim": 64, "pose_layers": 1, "head": "sigmoid"}


def unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_graph(rng: np.random.Generator, n: int) -> ObservationGraph:
    positions = np.c_[rng.uniform(2, 40, n), rng.uniform(-15, 15, n), rng.normal(0, 0.3, n)]
    return ObservationGraph(positions, unit(rng.normal(size=(n, D))), np.zeros(n), np.ones(n))


def synthetic_pair(rng: np.random.Generator, n: int, overlap: bool = True) -> PairRecord:
    """The mate sees a rigidly moved, noisy subset of the ego's objects plus its own extras."""
    ego = random_graph(rng, n)
    yaw = rng.uniform(-np.pi, np.pi)
    t = np.r_[rng.uniform(-15, 15, 2), 0.0]
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    shared = rng.choice(n, rng.integers(3, n + 1), replace=False) if overlap else np.zeros(0, int)
    extra = rng.integers(0, 5) + (0 if overlap else 3)
    seen = (ego.positions[shared] - t) @ r + rng.normal(0, 0.2, (len(shared), 3))  # R^T (p - t)
    own = random_graph(rng, extra)
    features = unit(ego.features[shared] + rng.normal(0, 0.05, (len(shared), D)))
    positions = np.r_[seen, own.positions]
    features = np.r_[features, own.features]
    ids = np.r_[shared, 1000 + np.arange(extra)]
    perm = rng.permutation(len(ids))
    k = len(ids)
    mate = ObservationGraph(positions[perm], features[perm], np.zeros(k), np.ones(k))
    pose = np.r_[t, quaternion_from_yaw(yaw)].astype(np.float32)
    return PairRecord(ego, mate, np.arange(n), ids[perm], pose, overlap)


def take(data: dict[str, torch.Tensor], k: int) -> dict[str, torch.Tensor]:
    return {key: value[k : k + 1] for key, value in data.items()}


# ---------------------------------------------------------------- batching


def test_collate_shapes_masks_and_ground_truth():
    rng = np.random.default_rng(0)
    pairs = [synthetic_pair(rng, 7), synthetic_pair(rng, 12, overlap=False)]
    data = collate(pairs)
    n = max(p.ego.num_nodes for p in pairs)
    m = max(p.mate.num_nodes for p in pairs)
    assert data["ego_features"].shape == (2, n, D)
    assert data["mate_positions"].shape == (2, m, 3)
    assert data["ego_adjacency"].shape == (2, n, n)
    assert data["gt_assignment"].shape == (2, n, m)
    assert data["relative_pose"].shape == (2, 7)
    assert data["overlap"].tolist() == [True, False]
    assert data["ego_num_nodes"].tolist() == [7, 12]
    assert data["ego_mask"][0].sum() == 7 and not data["ego_mask"][0, 7:].any()
    for k, p in enumerate(pairs):
        gt = np.zeros((n, m), np.float32)
        corr = p.correspondences()
        gt[corr[:, 0], corr[:, 1]] = 1
        np.testing.assert_array_equal(data["gt_assignment"][k].numpy(), gt)
        a = p.ego.adjacency()
        e = p.ego.num_nodes
        np.testing.assert_allclose(data["ego_adjacency"][k, :e, :e].numpy(), a)
        edges = data["ego_edge_mask"][k].numpy()
        expected = (a > 0) | np.eye(e, dtype=bool)
        np.testing.assert_array_equal(edges[:e, :e], expected)
        assert not edges[e:].any() and not edges[:, e:].any()  # padding attends to nothing
    assert (data["ego_features"][0, 7:] == 0).all()
    assert not data["gt_assignment"][1].any()  # a non-overlapping pair has no positives


def test_collate_graphs_and_truncation():
    rng = np.random.default_rng(1)
    pair = synthetic_pair(rng, 10)
    data = collate_graphs([pair.ego, ObservationGraph.empty()], [pair.mate, pair.mate])
    assert "gt_assignment" not in data
    assert data["ego_mask"].sum(1).tolist() == [10, 0]
    cut = collate([pair], max_nodes=4)
    assert cut["ego_mask"].shape[1] == 4 and cut["mate_mask"].shape[1] <= 4
    ids_e, ids_m = pair.ego_object_ids[:4], pair.mate_object_ids[:4]
    same = (ids_e[:, None] == ids_m[None, :]) & (ids_e[:, None] >= 0)
    np.testing.assert_array_equal(cut["gt_assignment"][0].numpy()[:, : same.shape[1]], same)
    assert bool(cut["overlap"][0]) == bool(same.any())
    with pytest.raises(ValueError):
        collate([])


def test_canonical_order_sorts_by_range_and_canonicalize_keeps_truth():
    rng = np.random.default_rng(2)
    pair = synthetic_pair(rng, 9)
    order = canonical_order(pair.mate)
    ranges = np.linalg.norm(pair.mate.positions[order], axis=1)
    assert np.all(np.diff(ranges) >= 0)
    canon = canonicalize(pair)
    assert np.all(np.diff(np.linalg.norm(canon.mate.positions, axis=1)) >= 0)

    # The same objects are matched, only the node indices moved.
    def matched_ids(p: PairRecord) -> set[tuple[int, int]]:
        return {(p.ego_object_ids[i], p.mate_object_ids[j]) for i, j in p.correspondences()}

    assert matched_ids(canon) == matched_ids(pair) and len(matched_ids(pair)) > 0
    np.testing.assert_array_equal(canon.mate.features, pair.mate.features[order])


# ---------------------------------------------------------------- model


@pytest.mark.parametrize(
    "conf",
    [{"head": "sigmoid"}, {"head": "dustbin"}, {"head": "dustbin", "sinkhorn_iters": 10}],
    ids=["sigmoid", "dual-softmax", "sinkhorn"],
)
def test_output_shapes_and_padding_never_changes_a_result(conf):
    torch.manual_seed(0)
    rng = np.random.default_rng(3)
    small, big = synthetic_pair(rng, 5), synthetic_pair(rng, 14)
    model = NOPE(conf).eval()
    with torch.no_grad():
        alone = model(collate([small]))
        batch = model(collate([small, big]))
    n, m = small.ego.num_nodes, small.mate.num_nodes
    b_n, b_m = collate([small, big])["gt_assignment"].shape[1:]
    assert batch["scores"].shape == (2, b_n, b_m)
    assert batch["match_probs"].shape == (2, b_n, b_m)
    assert batch["pose_t"].shape == (2, 3) and batch["pose_q"].shape == (2, 4)
    torch.testing.assert_close(batch["pose_q"].norm(dim=-1), torch.ones(2))
    for key in ("scores", "initial_scores", "match_probs"):
        torch.testing.assert_close(batch[key][0, :n, :m], alone[key][0], atol=1e-5, rtol=0)
        assert (batch["match_probs"][0, n:] == 0).all() and (
            batch["match_probs"][0, :, m:] == 0
        ).all()
    for key in ("pose_t", "pose_q"):
        torch.testing.assert_close(batch[key][0], alone[key][0], atol=1e-5, rtol=0)
    if conf.get("head") == "dustbin":
        la, lb = alone["assignment_logits"][0], batch["assignment_logits"][0]
        assert lb.shape == (b_n + 1, b_m + 1)
        torch.testing.assert_close(lb[:n, :m], la[:n, :m], atol=1e-5, rtol=0)
        torch.testing.assert_close(lb[:n, b_m], la[:n, m], atol=1e-5, rtol=0)  # ego dustbin
        torch.testing.assert_close(lb[b_n, :m], la[n, :m], atol=1e-5, rtol=0)  # mate dustbin
        p = la.exp()
        if conf.get("sinkhorn_iters", 0) == 0:
            # Dual softmax: a match probability never exceeds its row-softmax term, so each
            # real ego node's matches plus dustbin sum to at most one.
            assert (p[:n, : m + 1].sum(-1) <= 1 + 1e-5).all()
        else:
            # Sinkhorn ends on a column update: every real mate node's column sums to one.
            torch.testing.assert_close(p[: n + 1, :m].sum(0), torch.ones(m), atol=1e-4, rtol=0)


def test_encoder_is_permutation_equivariant():
    torch.manual_seed(0)
    rng = np.random.default_rng(4)
    pair = synthetic_pair(rng, 11)
    model = NOPE().eval()
    data = collate([pair])
    perm = torch.from_numpy(rng.permutation(pair.ego.num_nodes))
    permuted = dict(data)
    for key in ("ego_features", "ego_positions", "ego_mask"):
        permuted[key] = data[key][:, perm]
    for key in ("ego_adjacency", "ego_edge_mask"):
        permuted[key] = data[key][:, perm][:, :, perm]
    with torch.no_grad():
        g, gp = model.stack(data), model.stack(permuted)
        h, hp = model.encode(g), model.encode(gp)
        s = model.assign(h, g, 11, data["mate_mask"].shape[1])["initial_scores"]
        sp = model.assign(hp, gp, 11, data["mate_mask"].shape[1])["initial_scores"]
    torch.testing.assert_close(hp[0, :11], h[0, perm], atol=1e-5, rtol=0)
    torch.testing.assert_close(hp[1], h[1], atol=1e-5, rtol=0)  # the mate is untouched
    torch.testing.assert_close(sp[0], s[0, perm], atol=1e-5, rtol=0)


def test_eval_is_deterministic_and_training_resamples_indicators():
    torch.manual_seed(0)
    data = collate([synthetic_pair(np.random.default_rng(5), 8)])
    model = NOPE({**SMALL, "attention_dropout": 0.0, "mlp_dropout": 0.0})
    model.eval()
    with torch.no_grad():
        a, b = model(data)["scores"], model(data)["scores"]
        model.train()
        c = model(data)["scores"]
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert not torch.allclose(a, c)  # fresh random indicator functions in training


@pytest.mark.parametrize("head", ["sigmoid", "dustbin"])
def test_empty_and_single_node_graphs_never_crash(head):
    torch.manual_seed(0)
    rng = np.random.default_rng(6)
    empty, one, five = ObservationGraph.empty(), random_graph(rng, 1), random_graph(rng, 5)
    egos = [empty, empty, five, one, one]
    mates = [empty, five, empty, empty, one]
    model = NOPE({"head": head}).eval()
    data = collate_graphs(egos, mates)
    out = model(data)
    for key, value in out.items():
        assert torch.isfinite(value).all(), key
    result = predict.predict(model, data)
    assert [pair.overlap for pair in result[:4]] == [False] * 4
    assert result[4].num_matches <= 1
    assert all(pair.pose_source == "none" for pair in result[:4])
    alone = model(collate_graphs([empty], [empty]))
    assert alone["scores"].shape == (1, 0, 0) and alone["pose_q"].shape == (1, 4)
    # The losses stay finite, with finite gradients, on a batch holding empty graphs.
    pairs = [
        PairRecord(
            e,
            m,
            np.arange(e.num_nodes),
            np.arange(m.num_nodes),
            np.r_[0, 0, 0, 1, 0, 0, 0.0],
            False,
        )
        for e, m in zip(egos, mates)
    ]
    batch = collate(pairs)
    model.train()
    losses = NOPELoss()(model(batch), batch)
    losses["total"].backward()
    assert all(torch.isfinite(v) for v in losses.values())
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_rejects_unknown_conf_and_oversized_graphs():
    with pytest.raises(ValueError):
        NOPE({"dimension": 3})
    with pytest.raises(ValueError, match="geomatch"):  # checked when a checkpoint is loaded
        model_from_checkpoint(checkpoint_state(NOPE({**SMALL, "geomatch": {"alternative": 2}})))
    model = NOPE({**SMALL, "max_nodes": 4}).eval()
    with pytest.raises(ValueError, match="geomatch"):
        predict.update_geomatch(model, {"alternative": 2})
    settings = predict.update_geomatch(model, {"alternatives": 3})
    assert model.conf.geomatch == {"alternatives": 3}
    assert settings["alternatives"] == 3 and settings["min_inliers"] >= 2  # defaults filled
    with pytest.raises(ValueError):
        model(collate([synthetic_pair(np.random.default_rng(7), 6)]))


# ---------------------------------------------------------------- losses


def test_chordal_loss_known_values_and_sign_invariance():
    q = torch.tensor([[1.0, 0, 0, 0], [0.3, -0.2, 0.5, 0.7]])
    q = q / q.norm(dim=-1, keepdim=True)
    zero = torch.zeros(2)
    torch.testing.assert_close(chordal_loss(q, q), zero, atol=1e-6, rtol=0)
    torch.testing.assert_close(chordal_loss(q, -q), zero, atol=1e-6, rtol=0)
    orthogonal = torch.tensor([[0.0, 1, 0, 0], [0.0, 0, 0, 1]])
    d2 = 2.0  # ||q - q*||^2 for orthogonal unit quaternions
    torch.testing.assert_close(
        chordal_loss(torch.eye(4)[:2], orthogonal), torch.full((2,), 2 * d2 * (4 - d2))
    )
    # Sign invariance on random pairs, and agreement with ||R - R*||_F^2 = 8 sin^2(theta / 2).
    a = torch.nn.functional.normalize(
        torch.randn(64, 4, generator=torch.Generator().manual_seed(0)), dim=-1
    )
    b = torch.nn.functional.normalize(
        torch.randn(64, 4, generator=torch.Generator().manual_seed(1)), dim=-1
    )
    base = chordal_loss(a, b)
    for sa, sb in ((-1, 1), (1, -1), (-1, -1)):
        torch.testing.assert_close(chordal_loss(sa * a, sb * b), base, atol=1e-5, rtol=0)
    theta = 2 * torch.arccos((a * b).sum(-1).abs().clamp(max=1))
    torch.testing.assert_close(base, 8 * torch.sin(theta / 2) ** 2, atol=1e-4, rtol=0)


def test_balanced_bce_weighs_positives_and_negatives_equally():
    target = torch.zeros(1, 3, 4)
    target[0, 0, 0] = 1
    mask = torch.ones(1, 3, 4, dtype=torch.bool)
    mask[0, 2] = False  # a padded row: whatever its logits, it must not count
    logits = torch.zeros(1, 3, 4)
    logits[0, 2] = 50.0
    loss = balanced_bce(logits, target, mask)
    torch.testing.assert_close(loss, torch.tensor(np.log(2.0), dtype=torch.float32))
    # Predicting "no match" everywhere is not rewarded despite 7 negatives per positive.
    all_negative = balanced_bce(torch.full((1, 3, 4), -5.0), target, mask)
    assert all_negative > 2.0
    perfect = balanced_bce((target * 2 - 1) * 20, target, mask)
    assert perfect < 1e-6


def test_dustbin_nll_masks_padding():
    target = torch.zeros(1, 2, 3)
    target[0, 0, 1] = 1
    mask0 = torch.tensor([[True, True]])
    mask1 = torch.tensor([[True, True, False]])
    la = torch.log_softmax(torch.randn(1, 3, 4), dim=-1)
    loss = dustbin_nll(la, target, mask0, mask1)
    changed = la.clone()
    changed[0, :, 2] = -1000.0  # the padded mate column
    assert torch.isfinite(loss)
    torch.testing.assert_close(dustbin_nll(changed, target, mask0, mask1), loss)
    expected = 0.5 * (-la[0, 0, 1] + (-la[0, 1, 3] - la[0, 2, 0]) / 2)  # ego 1, mate 0 unmatched
    torch.testing.assert_close(loss, expected)


def test_pose_loss_only_on_overlapping_pairs():
    rng = np.random.default_rng(8)
    pairs = [synthetic_pair(rng, 6), synthetic_pair(rng, 6, overlap=False)]
    data = collate(pairs)
    model = NOPE(SMALL).eval()
    pred = model(data)
    base = NOPELoss()(pred, data)
    moved = {**pred, "pose_t": pred["pose_t"].clone()}
    moved["pose_t"][1] += 100.0  # the non-overlapping pair's pose is not supervised
    torch.testing.assert_close(NOPELoss()(moved, data)["low"], base["low"])
    moved["pose_t"][0] = data["relative_pose"][0, :3]
    moved["pose_q"] = data["relative_pose"][:, 3:].clone()
    moved["pose_q"][1] = torch.tensor([0.0, 1.0, 0.0, 0.0])  # a 180 degree error, ignored
    exact = NOPELoss()(moved, data)
    assert exact["pos"] < 1e-10 and exact["rot"] < 1e-10
    moved["pose_t"][0] += 1.0
    torch.testing.assert_close(NOPELoss()(moved, data)["pos"], torch.tensor(3.0))


def test_training_runs_the_pose_network_on_overlapping_pairs_only():
    rng = np.random.default_rng(9)
    pairs = [synthetic_pair(rng, 6, overlap=False), synthetic_pair(rng, 7), synthetic_pair(rng, 5)]
    data = collate(pairs)
    torch.manual_seed(0)
    # no dropout and no consensus (fresh random indicators when training): train = eval
    model = NOPE({**SMALL, "attention_dropout": 0.0, "mlp_dropout": 0.0, "consensus_steps": 0})
    full = model.eval()(data)
    trained = model.train()(data)
    torch.testing.assert_close(trained["pose_t"][1:], full["pose_t"][1:])
    torch.testing.assert_close(trained["pose_q"][1:], full["pose_q"][1:])
    assert (trained["pose_t"][0] == 0).all() and (trained["pose_q"][0] == 0).all()
    loss = NOPELoss()(trained, data)
    torch.testing.assert_close(loss["low"], NOPELoss()(full, data)["low"])
    loss["total"].backward()  # gradients reach the pose network through the kept rows
    assert model.pose.head[-1].weight.grad.abs().sum() > 0
    # a batch without one overlapping pair trains the matcher alone
    none = collate([synthetic_pair(rng, 6, overlap=False)])
    out = model(none)
    assert (out["pose_t"] == 0).all() and torch.isfinite(NOPELoss()(out, none)["total"])


# ---------------------------------------------------------------- end to end


def matching_f1(model: NOPE, data: dict[str, torch.Tensor]) -> float:
    model.eval()
    matches = [pair.matches for pair in predict.match(model, data)]
    model.train()
    gt = data["gt_assignment"].numpy() > 0.5
    tp = sum(int(gt[k][p[:, 0], p[:, 1]].sum()) for k, p in enumerate(matches))
    predicted = sum(len(p) for p in matches)
    return 2 * tp / max(predicted + int(gt.sum()), 1)


def test_overfits_a_tiny_synthetic_dataset():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pairs = [synthetic_pair(rng, int(rng.integers(6, 16)), overlap=k % 4 != 0) for k in range(16)]
    data = collate(pairs)
    # Dropout is a regularizer; this test checks that the model can fit, so it is off.
    model = NOPE({**SMALL, "attention_dropout": 0.0, "mlp_dropout": 0.0})
    loss_fn = NOPELoss()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    first = None
    f1 = matching_f1(model, data)
    assert f1 < 0.5  # untrained
    for step in range(300):
        losses = loss_fn(model(data), data)
        optimizer.zero_grad()
        losses["total"].backward()
        optimizer.step()
        first = first or {k: v.item() for k, v in losses.items()}
        if step % 25 == 24:
            f1 = matching_f1(model, data)
            if f1 >= 0.95 and step >= 99:
                break
    assert f1 >= 0.9
    assert losses["high"].item() < 0.3 * first["high"]
    assert losses["pos"].item() < 0.1 * first["pos"]
    assert losses["rot"].item() < 0.5 * first["rot"]
    model.eval()
    said = np.array([pair.overlap for pair in predict.predict(model, data)])
    overlap = data["overlap"].numpy()
    assert (said == overlap).mean() >= 0.9


# ---------------------------------------------------------------- the traced high level


def high_levels(model: NOPE, data: dict[str, torch.Tensor]):
    """high_level's (H, assign output) through the trace (compiled) and eagerly."""
    model.compile()
    _, h, pred = model.high_level(data)
    model.trace_inference = False
    _, h_eager, pred_eager = model.high_level(data)
    model.compile()
    return (h, pred), (h_eager, pred_eager)


@pytest.mark.parametrize(
    "conf",
    [{"head": "dustbin"}, {"head": "sigmoid", "encoder_positions": True}, {"consensus_steps": 0}],
)
def test_the_traced_high_level_equals_the_eager_one_bit_for_bit(conf):
    """One trace serves every batch and graph size, empty and single-node graphs too."""
    torch.manual_seed(0)
    model = NOPE({**SMALL, **conf}).eval()
    rng = np.random.default_rng(1)
    batches = [
        collate([synthetic_pair(rng, 9)]),
        collate([synthetic_pair(rng, n, overlap=n % 2 == 0) for n in (4, 13, 7)]),
        collate_graphs([random_graph(rng, 0)], [random_graph(rng, 5)]),
        collate_graphs([random_graph(rng, 1)], [random_graph(rng, 0)]),
        collate_graphs([random_graph(rng, 0)], [random_graph(rng, 0)]),
    ]
    for data in batches:
        (h, pred), (h_eager, pred_eager) = high_levels(model, data)
        assert torch.equal(h, h_eager)
        for key in pred_eager:
            assert torch.equal(pred[key], pred_eager[key]), key
    traced = predict.predict(model, batches[1])
    model.trace_inference = False
    eager = predict.predict(model, batches[1])
    for a, b in zip(traced, eager, strict=True):
        np.testing.assert_array_equal(a.matches, b.matches)
        np.testing.assert_array_equal(a.pose, b.pose)


def test_the_trace_is_opt_in_follows_the_parameters_and_stays_out_of_the_state_dict():
    torch.manual_seed(0)
    model = NOPE(SMALL).eval()
    keys = set(model.state_dict())
    data = collate([synthetic_pair(np.random.default_rng(2), 8)])
    model.high_level(data)
    assert model._traced() is None  # eager until compile() opts in
    model.compile().high_level(data)  # traces
    assert set(model.state_dict()) == keys
    other = NOPE(SMALL).state_dict()  # other weights, copied in place
    model.load_state_dict(other)
    (h, _), (h_eager, _) = high_levels(model, data)
    assert torch.equal(h, h_eager)
    with torch.no_grad():  # an in-place update, as an optimizer step makes
        model.encoder.input_proj.weight.mul_(1.5)
    (h, _), (h_eager, _) = high_levels(model, data)
    assert torch.equal(h, h_eager)
    model.double()  # new parameter tensors: traced again, in float64
    data64 = {k: v.double() if v.is_floating_point() else v for k, v in data.items()}
    (h, _), (h_eager, _) = high_levels(model, data64)
    assert h.dtype == torch.float64 and torch.equal(h, h_eager)
    model.train()  # training never uses the trace
    assert model._traced() is None


def test_the_learned_pose_overfits_a_tiny_dataset_with_varied_yaws(small_dataset):
    """The pose network can represent varied relative poses: on 6 overlapping pairs, half
    of them turned by more than 30 degrees, it fits every yaw to within 5 degrees. (That
    it does not generalize beyond what it memorized is measured in docs/model.md.)"""
    import math

    from nope.dataset import Dataset

    def yaw(pair) -> float:
        return abs(math.degrees(2 * math.atan2(pair.relative_pose[6], pair.relative_pose[3])))

    overlapping = [p for p in Dataset(small_dataset, "train") if p.overlap]
    turned = [p for p in overlapping if 30 < yaw(p) < 150][:3]
    straight = [p for p in overlapping if yaw(p) < 10][:3]
    assert len(turned) == len(straight) == 3
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small matrices: one thread is 15x faster beside other work
    try:
        errors = _fit_learned_pose(turned + straight)
    finally:
        torch.set_num_threads(threads)
    assert errors.max() < 5.0, errors


def _fit_learned_pose(pairs) -> np.ndarray:
    """Rotation errors (deg) of the pose network after fitting it to `pairs` alone."""
    from nope.batch import collate
    from nope.geometry import rotation_error_deg
    from nope.losses import position_loss

    torch.manual_seed(0)
    model = NOPE()
    data = collate(pairs, model.conf.max_nodes)
    with torch.no_grad():  # L_low never reaches the encoder (detach_pose_input)
        g = model.stack(data)
        h = model.encode(g)
    criterion = NOPELoss({"pos_weight": 0.01})  # metres^2 / 100: the rotation term counts
    optimizer = torch.optim.Adam(model.pose.parameters(), lr=1e-3)
    truth = data["relative_pose"]
    for _ in range(200):
        pose = model.regress_pose(h, g)
        position = criterion.conf.pos_weight * position_loss(pose["pose_t"], truth[:, :3])
        loss = (position + chordal_loss(pose["pose_q"], truth[:, 3:])).mean()
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.pose.parameters(), 5.0)
        optimizer.step()
    model.eval()
    with torch.no_grad():
        q = model.regress_pose(h, g)["pose_q"]
    return rotation_error_deg(q.numpy(), truth[:, 3:].numpy())
