"""`v2x evaluate --sequences`: the ego over tracks, single-frame and tracked, side by side.

Every step of every track goes as it would in the emulator: the teammate's graph and its
odometry cross the codec, NOPE decides on the pair (the single-frame method), and the
tracked method (nope.tracking.decisions.TrackedEgo) takes the ego's own odometry, the
teammate's packet and NOPE's prediction and decides with what it remembers. Both methods
are judged on the same frames by nope.sequence_metrics.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nope.dataset import PairRecord, Track
from nope.sequence_metrics import Frame, pose_errors, sequence_metrics
from nope.tracking import TrackerConfig
from nope.tracking.decisions import FrameDecision, TrackedDecisions, TrackedEgo
from v2x.over_codec import received_packet

MATE = "teammate"  # the tracker's name for the one teammate of a track
BATCH = 32  # pairs per network call


def received_track(
    track: Track, budget: int | None, book: Any
) -> tuple[list[PairRecord], list[Any], list[int]]:
    """The track's pairs after the teammate's graph and odometry crossed the codec, the
    decoded odometry of each packet, and the packet sizes."""
    pairs, odometry, sizes = [], [], []
    for pair, mate_odometry in zip(track.pairs, track.mate_odometry):
        arrived, packet, size = received_packet(pair, budget, book=book, odometry=mate_odometry)
        pairs.append(arrived)
        odometry.append(packet.odometry)
        sizes.append(size)
    return pairs, odometry, sizes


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


@dataclass(frozen=True)
class TrackStep:
    """One frame of a track as both methods saw it."""

    step: int  # world step
    seconds: float  # since the track's first step
    pair: PairRecord  # as received (the teammate's graph after the codec)
    prediction: Any  # NOPE's nope.predict.PairPrediction: the single-frame method
    decision: FrameDecision  # the tracked method's
    decide_s: float  # wall time of TrackedEgo.decide (the network is not in it)
    ego_odometry_s: float  # wall time of TrackedEgo.ego_odometry

    @property
    def single_pose(self) -> np.ndarray | None:
        """The single-frame method's pose [7], None when it declared no overlap."""
        return self.prediction.pose if self.prediction.overlap else None


@dataclass(frozen=True)
class TrackRun:
    """One track through the codec, NOPE and the tracked method."""

    index: int  # within the split
    track: Track
    steps: list[TrackStep]
    packet_sizes: list[int]
    network_s: float  # wall time of NOPE's predictions on the whole track


def decide_track(
    track: Track,
    pairs: list[PairRecord],
    mate_odometry: list[Any],
    predictions: list[Any],
    tracker_conf: TrackerConfig,
    decisions: TrackedDecisions,
) -> list[TrackStep]:
    """The tracked method over one track, frame by frame, timed."""
    ego = TrackedEgo(tracker_conf, decisions)
    out = []
    start = int(track.steps[0])
    for pair, odometry, ego_odometry, prediction, step in zip(
        pairs, mate_odometry, track.ego_odometry, predictions, track.steps.tolist()
    ):
        began = time.perf_counter()
        ego.ego_odometry(ego_odometry)
        between = time.perf_counter()
        decision = ego.decide(MATE, step, pair.ego, pair.mate, prediction, odometry)
        done = time.perf_counter()
        seconds = (step - start) / 10.0
        out.append(
            TrackStep(step, seconds, pair, prediction, decision, done - between, between - began)
        )
    return out


def frames_of(index: int, steps: list[TrackStep]) -> tuple[list[Frame], list[Frame]]:
    """(single-frame, tracked) frames of one track, for nope.sequence_metrics."""
    single, tracked = [], []
    for s in steps:
        truth = s.pair.relative_pose
        single.append(
            Frame(
                index,
                s.seconds,
                s.pair.overlap,
                s.prediction.overlap,
                *pose_errors(s.single_pose, truth),
            )
        )
        pe, re = pose_errors(s.decision.pose, truth)
        tracked.append(
            Frame(
                index, s.seconds, s.pair.overlap, s.decision.overlap, pe, re, s.decision.confident
            )
        )
    return single, tracked


def evaluate_track(
    model: Any,
    book: Any,
    index: int,
    track: Track,
    budget: int | None = None,
    tracker_conf: TrackerConfig | None = None,
    decisions: TrackedDecisions | None = None,
) -> TrackRun:
    """One track: packets through the codec, NOPE's predictions, the tracked decisions."""
    pairs, odometry, sizes = received_track(track, budget, book)
    began = time.perf_counter()
    predictions = predict_track(model, pairs)
    network_s = time.perf_counter() - began
    steps = decide_track(
        track,
        pairs,
        odometry,
        predictions,
        tracker_conf or TrackerConfig(),
        decisions or TrackedDecisions(),
    )
    return TrackRun(index, track, steps, sizes, network_s)


def load(checkpoint: str | None = None, compiled: bool = True) -> tuple[Any, list]:
    """The model (traced when `compiled`) and the codebooks its checkpoint carries."""
    from nope.checkpoint import load_model
    from v2x.over_codec import checkpoint_codebooks

    model, state = load_model(checkpoint)
    if compiled:
        model.compile()
    return model, list(checkpoint_codebooks(state).values())


def evaluate_tracks(
    data: str,
    checkpoint: str | None = None,
    split: str = "test",
    budget: int | None = None,
    max_tracks: int | None = None,
    tracker_conf: TrackerConfig | None = None,
    decisions: TrackedDecisions | None = None,
    progress: Any = None,
    on_track: Callable[[TrackRun], None] | None = None,
) -> dict[str, Any]:
    """`v2x evaluate --sequences`: {"single_frame": ..., "tracked": ...} with the same keys.

    on_track, when given, receives every TrackRun (the frames behind the figures)."""
    from nope.dataset import Dataset

    model, book = load(checkpoint)
    tracker_conf = tracker_conf or TrackerConfig()
    decisions = decisions or TrackedDecisions()
    single, tracked, sizes = [], [], []
    for index, track in enumerate(Dataset(data, split).tracks()):
        if max_tracks is not None and index >= max_tracks:
            break
        run = evaluate_track(model, book, index, track, budget, tracker_conf, decisions)
        one, many = frames_of(index, run.steps)
        single.extend(one)
        tracked.extend(many)
        sizes.extend(run.packet_sizes)
        if on_track is not None:
            on_track(run)
        if progress is not None:
            progress(1)
    if not single:
        raise ValueError(f"{data} has no {split} tracks to evaluate")
    return {
        "single_frame": sequence_metrics(single),
        "tracked": sequence_metrics(tracked),
        "packet_bytes_mean": float(np.mean(sizes)),
        "decisions": asdict(decisions),
    }
