"""`v2x evaluate --sequences`: the ego over tracks, single-frame and tracked, side by side.

Every step of every track goes as it would in the emulator: the teammate's graph and its
odometry cross the codec, NOPE decides on the pair (the single-frame method), and the
tracked method (nope.tracking.decisions.TrackedEgo) takes the ego's own odometry, the
teammate's packet and NOPE's prediction and decides with what it remembers. Both methods
are judged on the same frames by nope.sequence_metrics.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

import codec
from nope.dataset import PairRecord, Track, true_correspondences
from nope.geometry import rotation_error_deg, translation_error
from nope.sequence_metrics import Frame, sequence_metrics
from nope.tracking import TrackerConfig
from nope.tracking.decisions import TrackedDecisions, TrackedEgo

MATE = "teammate"  # the tracker's name for the one teammate of a track
BATCH = 32  # pairs per network call


def received_track(
    track: Track, budget: int | None, book: Any
) -> tuple[list[PairRecord], list[Any], list[int]]:
    """The track's pairs after the teammate's graph and odometry crossed the codec, the
    decoded odometry of each packet, and the packet sizes."""
    pairs, odometry, sizes = [], [], []
    for pair, mate_odometry in zip(track.pairs, track.mate_odometry):
        packet = codec.encode(pair.mate, budget=budget, codebook=book, odometry=mate_odometry)
        decoded = codec.decode(packet, codebooks=codec_registry(book))
        mate_ids = np.asarray(pair.mate_object_ids)[decoded.node_index]
        overlap = bool(len(true_correspondences(pair.ego_object_ids, mate_ids)))
        pairs.append(replace(pair, mate=decoded.graph, mate_object_ids=mate_ids, overlap=overlap))
        odometry.append(decoded.odometry)
        sizes.append(len(packet))
    return pairs, odometry, sizes


def codec_registry(book: Any) -> dict | None:
    from v2x.over_codec import as_registry

    return as_registry(book)


def predict_track(model: Any, pairs: list[PairRecord]) -> list[Any]:
    """NOPE's prediction on every pair of a track, in batches."""
    import torch

    from nope.batch import collate_graphs
    from nope.predict import predict

    out = []
    with torch.inference_mode():
        for start in range(0, len(pairs), BATCH):
            chunk = pairs[start : start + BATCH]
            data = collate_graphs(
                [p.ego for p in chunk], [p.mate for p in chunk], model.conf.max_nodes
            )
            out.extend(predict(model, data))
    return out


def errors(pose7: np.ndarray | None, truth7: np.ndarray) -> tuple[float | None, float | None]:
    if pose7 is None or not np.all(np.isfinite(pose7)):
        return None, None
    return float(translation_error(pose7, truth7)), float(rotation_error_deg(pose7, truth7))


def run_track(
    index: int,
    track: Track,
    pairs: list[PairRecord],
    mate_odometry: list[Any],
    predictions: list[Any],
    tracker_conf: TrackerConfig,
    decisions: TrackedDecisions,
) -> tuple[list[Frame], list[Frame]]:
    """(single-frame, tracked) frames of one track."""
    ego = TrackedEgo(tracker_conf, decisions)
    single, tracked = [], []
    start = int(track.steps[0])
    for pair, odometry, ego_odometry, prediction, step in zip(
        pairs, mate_odometry, track.ego_odometry, predictions, track.steps.tolist()
    ):
        seconds = (step - start) / 10.0
        truth = pair.relative_pose
        single_pose = prediction.pose if prediction.overlap else None
        single.append(
            Frame(index, seconds, pair.overlap, prediction.overlap, *errors(single_pose, truth))
        )
        ego.ego_odometry(ego_odometry)
        decision = ego.decide(MATE, step, pair.ego, pair.mate, prediction, odometry)
        pe, re = errors(decision.pose, truth)
        tracked.append(
            Frame(index, seconds, pair.overlap, decision.overlap, pe, re, decision.confident)
        )
    return single, tracked


def evaluate_tracks(
    data: str,
    checkpoint: str | None = None,
    split: str = "test",
    budget: int | None = None,
    max_tracks: int | None = None,
    tracker_conf: TrackerConfig | None = None,
    decisions: TrackedDecisions | None = None,
    progress: Any = None,
) -> dict[str, Any]:
    """`v2x evaluate --sequences`: {"single_frame": ..., "tracked": ...} with the same keys."""
    from nope.checkpoint import load_model
    from nope.dataset import Dataset
    from v2x.over_codec import checkpoint_codebooks

    model, state = load_model(checkpoint)
    model.compile()
    book = list(checkpoint_codebooks(state).values())
    tracker_conf = tracker_conf or TrackerConfig()
    decisions = decisions or TrackedDecisions()
    single, tracked, sizes = [], [], []
    for index, track in enumerate(Dataset(data, split).tracks()):
        if max_tracks is not None and index >= max_tracks:
            break
        pairs, odometry, packet_sizes = received_track(track, budget, book)
        predictions = predict_track(model, pairs)
        one, many = run_track(index, track, pairs, odometry, predictions, tracker_conf, decisions)
        single.extend(one)
        tracked.extend(many)
        sizes.extend(packet_sizes)
        if progress is not None:
            progress(1)
    if not single:
        raise ValueError(f"{data} has no {split} tracks to evaluate")
    return {
        "single_frame": sequence_metrics(single),
        "tracked": sequence_metrics(tracked),
        "packet_bytes_mean": float(np.mean(sizes)),
        "decisions": {"guided_min_probability": decisions.guided_min_probability},
    }
