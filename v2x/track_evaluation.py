"""`v2x evaluate --sequences`: the ego over tracks, single-frame and tracked, side by side.

Every step of every track goes as it would in the emulator: the teammate's graph and its
odometry cross the codec, NOPE decides on the pair (the single-frame method), and the
tracker (nope.tracking) takes the ego's own odometry, the teammate's packet and the
matcher's fix. The tracked method then decides with what it remembers:

- a fix the tracker accepts is an overlap; a fix it rejects as inconsistent with a
  confident track is a look-alike, so no overlap;
- without a fix, prior-guided matching: under the track's predicted pose and covariance,
  a correspondence the prior allows (nope.tracking.gate_correspondences) with a match
  probability of at least `guided_min_probability` confirms overlap, so a single shared
  object can; look-alikes far from the prediction are refused by the gate;
- its pose is the track's, at every frame of a confident track (overlap or not), and the
  fix's own at a frame whose fix started or refreshed a tentative track.

Both methods are judged on the same frames by nope.sequence_metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

import codec
from nope.dataset import PairRecord, Track, true_correspondences
from nope.geometry import PointNoise, rotation_error_deg, translation_error
from nope.odometry import pose_from_se2, se2_from_pose
from nope.sequence_metrics import Frame, sequence_metrics
from nope.tracking import (
    Fix,
    PacketOutcome,
    Tracker,
    TrackerConfig,
    TrackState,
    gate_correspondences,
)
from nope.tracking import fix_covariance as planar_fix_covariance

MATE = "teammate"  # the tracker's name for the one teammate of a track
BATCH = 32  # pairs per network call
ACCEPTED = (PacketOutcome.STARTED, PacketOutcome.ACCEPTED)
CONFIDENT = (TrackState.CONFIRMED, TrackState.COASTING)


@dataclass(frozen=True)
class TrackedDecisions:
    """How the tracked method decides; chosen on training towns, never on the test split."""

    guided_min_probability: float = 0.2  # a gated correspondence this likely confirms overlap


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


def matcher_fix(pair: PairRecord, prediction: Any, noise_conf: dict) -> Fix | None:
    """The matcher's pose as a tracker fix, with the covariance its inliers give."""
    if not (prediction.overlap and prediction.geometric_success) or len(prediction.matches) < 2:
        return None
    ego = pair.ego.positions[prediction.matches[:, 0]]
    mate = pair.mate.positions[prediction.matches[:, 1]]
    covariance = planar_fix_covariance(
        ego,
        mate,
        se2_from_pose(prediction.pose),
        PointNoise.of(ego, noise_conf),
        PointNoise.of(mate, noise_conf),
    )
    return Fix.from_pose(prediction.pose, covariance, prediction.num_inliers)


def guided_overlap(
    pair: PairRecord,
    prediction: Any,
    prior: tuple[np.ndarray, np.ndarray],
    noise_conf: dict,
    decisions: TrackedDecisions,
) -> bool:
    """Does a correspondence the prior allows have a match probability high enough?"""
    if prediction.match_probs is None or not prediction.match_probs.size:
        return False
    ego, mate = pair.ego.positions, pair.mate.positions
    allowed = gate_correspondences(
        ego,
        mate,
        prior[0],
        prior[1],
        PointNoise.of(ego, noise_conf),
        PointNoise.of(mate, noise_conf),
    )
    return bool(np.any(allowed & (prediction.match_probs >= decisions.guided_min_probability)))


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
    noise_conf: dict,
) -> tuple[list[Frame], list[Frame]]:
    """(single-frame, tracked) frames of one track."""
    tracker = Tracker(tracker_conf)
    single, tracked = [], []
    start = int(track.steps[0])
    for pair, odometry, ego_odometry, prediction, step in zip(
        pairs, mate_odometry, track.ego_odometry, predictions, track.steps.tolist()
    ):
        seconds = (step - start) / 10.0
        single_pose = prediction.pose if prediction.overlap else None
        single.append(
            Frame(
                index,
                seconds,
                pair.overlap,
                prediction.overlap,
                *errors(single_pose, pair.relative_pose),
            )
        )
        tracker.ego_odometry(ego_odometry)
        prior_state = tracker.state(MATE)
        confident_before = prior_state is not None and prior_state.value in (
            "confirmed",
            "coasting",
        )
        prior = tracker.predict(MATE, step, odometry) if confident_before else None
        fix = matcher_fix(pair, prediction, noise_conf)
        outcome = tracker.receive(MATE, step, odometry=odometry, fix=fix)
        if fix is not None:
            overlap = outcome in ACCEPTED or not confident_before
        else:
            overlap = prior is not None and guided_overlap(
                pair, prediction, prior, noise_conf, decisions
            )
        estimate = next((e for e in tracker.frame(step) if e.teammate == MATE), None)
        pose, confident = None, False
        if estimate is not None and (
            estimate.confident or (fix is not None and outcome in ACCEPTED)
        ):
            pose, confident = pose_from_se2(estimate.pose), estimate.confident
        tracked.append(
            Frame(
                index, seconds, pair.overlap, overlap, *errors(pose, pair.relative_pose), confident
            )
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
    from nope import geometry
    from nope.checkpoint import load_model
    from nope.dataset import Dataset
    from v2x.over_codec import checkpoint_codebooks

    model, state = load_model(checkpoint)
    model.compile()
    book = list(checkpoint_codebooks(state).values())
    noise_conf = {**geometry.default_conf}
    tracker_conf = tracker_conf or TrackerConfig()
    decisions = decisions or TrackedDecisions()
    single, tracked, sizes = [], [], []
    for index, track in enumerate(Dataset(data, split).tracks()):
        if max_tracks is not None and index >= max_tracks:
            break
        pairs, odometry, packet_sizes = received_track(track, budget, book)
        predictions = predict_track(model, pairs)
        one, many = run_track(
            index, track, pairs, odometry, predictions, tracker_conf, decisions, noise_conf
        )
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
