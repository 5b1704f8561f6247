"""Pairs as the ego receives them: the teammate's graph goes through the codec, the ego's
own graph stays local. Used for training with quantization noise in the loop and for
evaluating at a given quantizer or budget.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace

import numpy as np

import codec
from nope.dataset import PairRecord, true_correspondences
from nope.odometry import Odometry

# Training draws budgets log-uniformly from this range (bytes): from a handful of sign-coded
# nodes to float32 for every node, so the model sees every quantizer and node dropping.
TRAIN_BUDGETS = (256, 65536)
PCA_CODEBOOK_ID = 1
PCA_DIM = 64
PQ_CODEBOOK_ID = 2  # the product-quantization codebook stored with the model
PQ_SUBVECTORS = 48  # one byte per 8 dims: the rate of sign, with about 2/3 of its error
# where a checkpoint keeps each kind of codebook
CODEBOOK_KEYS = {"pca": "codebook", "pq": "pq_codebook"}


def training_features(pairs: Iterable[PairRecord], max_rows: int = 50_000) -> np.ndarray:
    """Teammate features of the first pairs, about `max_rows` of them: [R x D]."""
    rows, count = [], 0
    for pair in pairs:
        rows.append(pair.mate.features)
        count += len(pair.mate.features)
        if count >= max_rows:
            break
    return np.concatenate(rows)


def fit_codebook(pairs: Iterable[PairRecord], max_rows: int = 50_000) -> codec.Codebook:
    """PCA codebook of the training features (stored with the model, named in packets)."""
    return codec.fit_pca_codebook(training_features(pairs, max_rows), PCA_DIM, PCA_CODEBOOK_ID)


def fit_pq(
    pairs: Iterable[PairRecord], subvectors: int = PQ_SUBVECTORS, max_rows: int = 50_000
) -> codec.PQCodebook:
    """Product-quantization codebook of the training features."""
    features = training_features(pairs, max_rows)
    return codec.fit_pq_codebook(features, subvectors, PQ_CODEBOOK_ID)


def as_registry(book) -> dict[int, codec.Codebook | codec.PQCodebook] | None:
    """{id: codebook} for decode, from None, one codebook or a sequence of them."""
    if book is None:
        return None
    books = [book] if isinstance(book, codec.Codebook | codec.PQCodebook) else list(book)
    return {b.id: b for b in books}


def codebook_to_state(book: codec.Codebook | codec.PQCodebook) -> dict:
    """A codebook as plain arrays, for a checkpoint (either kind)."""
    if isinstance(book, codec.PQCodebook):
        return {"id": int(book.id), "centroids": book.centroids}
    return {"id": int(book.id), "mean": book.mean, "basis": book.basis, "inner": book.inner}


def codebook_from_state(state: dict) -> codec.Codebook | codec.PQCodebook:
    """Inverse of `codebook_to_state`."""
    if "centroids" in state:
        return codec.PQCodebook(int(state["id"]), np.asarray(state["centroids"]))
    return codec.Codebook(
        int(state["id"]), np.asarray(state["mean"]), np.asarray(state["basis"]), str(state["inner"])
    )


def checkpoint_codebooks(state: dict) -> dict[str, codec.Codebook | codec.PQCodebook]:
    """The codebooks a checkpoint carries, by the quantizer that uses them ("pca", "pq")."""
    return {q: codebook_from_state(state[key]) for q, key in CODEBOOK_KEYS.items() if key in state}


def codebook_extras(pairs: Sequence[PairRecord]) -> dict[str, dict]:
    """Both codebooks fitted on the training pairs, as checkpoint entries."""
    books = {"pca": fit_codebook(pairs), "pq": fit_pq(pairs)}
    return {CODEBOOK_KEYS[q]: codebook_to_state(book) for q, book in books.items()}


def received(
    pair: PairRecord,
    budget: int | None = None,
    quantizer: str | None = None,
    book: codec.Codebook | codec.PQCodebook | Sequence | None = None,
) -> tuple[PairRecord, int]:
    """The pair after the teammate's graph crossed the codec, and the packet's size.

    Nodes the codec dropped leave the graph with their object ids, and the overlap label
    is recomputed from what actually arrived."""
    arrived, _, size = received_packet(pair, budget, quantizer, book)
    return arrived, size


def received_packet(
    pair: PairRecord,
    budget: int | None = None,
    quantizer: str | None = None,
    book: codec.Codebook | codec.PQCodebook | Sequence | None = None,
    odometry: Odometry | None = None,
) -> tuple[PairRecord, codec.Packet, int]:
    """`received`, with the teammate's odometry in the packet and the decoded packet too."""
    packet = codec.encode(
        pair.mate, budget=budget, quantizer=quantizer, codebook=book, odometry=odometry
    )
    decoded = codec.decode(packet, codebooks=as_registry(book))
    mate_ids = np.asarray(pair.mate_object_ids)[decoded.node_index]
    overlap = bool(len(true_correspondences(pair.ego_object_ids, mate_ids)))
    arrived = replace(
        pair,
        mate=decoded.graph,
        mate_object_ids=mate_ids,
        overlap=overlap,
        hard_negative=pair.hard_negative and not overlap,
    )
    return arrived, decoded, len(packet)


def training_augment(book: codec.Codebook | None, share: float = 0.5):
    """An augmentation for nope.train: with probability `share`, send the teammate's graph
    at a log-uniform random budget (the codec picks the quantizer and may drop nodes)."""
    low, high = np.log(TRAIN_BUDGETS[0]), np.log(TRAIN_BUDGETS[1])

    def augment(pair: PairRecord, rng: np.random.Generator) -> PairRecord:
        if rng.random() >= share:
            return pair
        budget = int(np.exp(rng.uniform(low, high)))
        use_book = book if rng.random() < 0.5 else None
        try:
            return received(pair, budget=budget, book=use_book)[0]
        except ValueError:  # budget below the smallest packet: send as is
            return pair

    return augment


def receive_all(
    pairs: list[PairRecord],
    budget: int | None,
    quantizer: str | None,
    book: codec.Codebook | codec.PQCodebook | Sequence | None,
) -> tuple[list[PairRecord], list[int]]:
    """Every pair as received, and each teammate packet's size in bytes."""
    out, sizes = [], []
    for pair in pairs:
        arrived, size = received(pair, budget=budget, quantizer=quantizer, book=book)
        out.append(arrived)
        sizes.append(size)
    return out, sizes


def evaluate_checkpoint(
    data: str,
    checkpoint: str | None = None,
    split: str = "test",
    budget: int | None = None,
    quantizer: str | None = None,
    max_pairs: int | None = None,
    sweep: bool = True,
) -> dict:
    """`v2x evaluate`: packets through the codec first, then the model, then the metrics."""
    from nope.checkpoint import load_model
    from nope.dataset import Dataset
    from nope.evaluate import nope_decisions, score, threshold_sweep

    model, state = load_model(checkpoint)
    model.compile()  # the network runs on every pair, batched: traced is faster
    books = checkpoint_codebooks(state)
    if quantizer in CODEBOOK_KEYS and quantizer not in books:
        raise ValueError(
            f"this checkpoint carries no {quantizer} codebook; choose another --quantizer"
        )
    dataset = Dataset(data, split)
    count = len(dataset) if max_pairs is None else min(max_pairs, len(dataset))
    pairs, sizes = receive_all(
        [dataset[k] for k in range(count)], budget, quantizer, list(books.values())
    )
    decisions, seconds = nope_decisions(model, pairs)
    result = {
        **score(pairs, decisions),
        "packet_bytes_mean": float(np.mean(sizes)),
        "pairs_per_s": len(pairs) / seconds if seconds else float("nan"),
        "quantizer": quantizer or "auto",
        "budget": budget,
        "split": split,
        "threshold": model.conf.match_threshold,
        "checkpoint": str(checkpoint or "shipped default"),
    }
    if sweep:
        result["tau_sweep"] = threshold_sweep(model, pairs)
    return result
