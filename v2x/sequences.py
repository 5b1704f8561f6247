"""Tracks: consecutive steps of one (ego, teammate) couple, for judging the ego over time.

A track is `track_steps` consecutive world steps (10 Hz) of one ordered couple of
connected vehicles: at every step both views, their odometry and the ground truth, as a
pair of the dataset. A couple qualifies when its views overlap at some steps and not at
others (`min_overlap_share`..`max_overlap_share` of the steps), so a track crosses
overlap and non-overlap, which a single-frame method cannot carry a pose across.

One town is one unit of work, as for pairs (v2x.pairs): its window of `track_steps` steps
is first simulated with detections only, to choose the couples, then replayed from the
same seed to describe (add features to) the views of the chosen vehicles. The result does
not depend on how many worker processes build the towns.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from nope.dataset import SEQUENCE_FORMAT_VERSION, DatasetWriter
from nope.pose import relative_pose
from v2x.pairs import ViewSummary, classify, in_job_order, shard_arrays, town_seed
from v2x.world import DatasetConfig, Observation, World


@dataclass
class SequenceConfig:
    """How tracks are sampled; stored in the dataset's meta.json as "sequences"."""

    tracks_per_town: int = 10  # couples followed in one simulated town
    track_steps: int = 100  # 10 s at 10 Hz
    min_overlap_share: float = 0.1  # a track overlaps in at least this share of its steps
    max_overlap_share: float = 0.9  # ... and at most this share: it crosses non-overlap too
    max_windows: int = 8  # windows of track_steps tried in a town before giving up

    def validate(self) -> None:
        for name in ("tracks_per_town", "track_steps", "max_windows"):
            if getattr(self, name) < 1:
                raise ValueError(f"sequences.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.min_overlap_share <= self.max_overlap_share <= 1:
            raise ValueError("sequences: need 0 <= min_overlap_share <= max_overlap_share <= 1")


@dataclass
class TrackJob:
    split: str
    index: int
    seed: int  # world seed of the town
    tracks: int  # how many tracks this town contributes


def plan_tracks(
    config: DatasetConfig, sequences: SequenceConfig, tracks: int, seed: int
) -> list[TrackJob]:
    """Split the requested tracks into train and test towns, as v2x.pairs.plan does pairs."""
    test_tracks = int(round(tracks * config.sampling.test_fraction)) if tracks > 1 else 0
    jobs = []
    for split, count in (("train", tracks - test_tracks), ("test", test_tracks)):
        for index in range(math.ceil(count / sequences.tracks_per_town)):
            quota = min(sequences.tracks_per_town, count - index * sequences.tracks_per_town)
            jobs.append(TrackJob(split, index, town_seed(seed, split, index), quota))
    return jobs


def overlap_table(world: World, steps: int) -> np.ndarray:
    """[steps x C x C] bool: does vehicle i's view overlap vehicle j's at each step.
    Steps the world forward by `steps`."""
    count = world.num_connected
    table = np.zeros((steps, count, count), dtype=bool)
    for t in range(steps):
        summaries = [ViewSummary.of(world.detect(v)) for v in range(count)]
        for i in range(count):
            for j in range(count):
                if i != j:
                    table[t, i, j] = classify(summaries[i], summaries[j])[0]
        world.step()
    return table


def choose_couples(
    table: np.ndarray, sequences: SequenceConfig, count: int, rng: np.random.Generator
) -> list[tuple[int, int]]:
    """Up to `count` ordered couples (ego, teammate) whose overlap share qualifies."""
    share = table.mean(axis=0)
    lo, hi = sequences.min_overlap_share, sequences.max_overlap_share
    candidates = [tuple(c) for c in np.argwhere((share >= lo) & (share <= hi)).tolist()]
    picked = rng.choice(len(candidates), size=min(count, len(candidates)), replace=False)
    return [candidates[k] for k in sorted(picked.tolist())]


def sample_town_tracks(
    config: DatasetConfig, sequences: SequenceConfig, job: TrackJob
) -> dict[str, np.ndarray]:
    """Simulate one town and return its shard arrays, tracks included."""
    rng = np.random.default_rng(np.random.SeedSequence(job.seed, spawn_key=(7,)))
    start = config.sampling.warmup_steps
    couples: list[tuple[int, int, int]] = []  # (window start step, ego, teammate)
    world = World(config.world, job.seed)
    world.step(start)
    for window in range(sequences.max_windows):
        need = job.tracks - len(couples)
        if need == 0:
            break
        first = start + window * sequences.track_steps
        table = overlap_table(world, sequences.track_steps)
        taken = {(e, m) for _, e, m in couples}  # one track per couple and town
        chosen = choose_couples(table, sequences, need + len(taken), rng)
        fresh = [couple for couple in chosen if couple not in taken][:need]
        couples.extend((first, e, m) for e, m in fresh)
    if len(couples) < job.tracks:
        raise RuntimeError(
            f"town {job.split}/{job.index} (seed {job.seed}) gave only {len(couples)} of "
            f"{job.tracks} tracks that cross overlap and non-overlap"
        )
    return _replay(config, sequences, job, couples)


def _replay(
    config: DatasetConfig,
    sequences: SequenceConfig,
    job: TrackJob,
    couples: list[tuple[int, int, int]],
) -> dict[str, np.ndarray]:
    """Replay the town from its seed and record the chosen couples' views step by step."""
    world = World(config.world, job.seed)
    views: list[Observation] = []
    odometry = []
    view_of: dict[tuple[int, int], int] = {}  # (step, vehicle) -> view index
    pairs: list[tuple[int, int, np.ndarray, bool, bool]] = []
    length = sequences.track_steps
    end = max(first for first, _, _ in couples) + length
    track_pairs: list[list[int]] = [[] for _ in couples]
    while world.step_index < end:
        step = world.step_index
        live = [k for k, (first, _, _) in enumerate(couples) if 0 <= step - first < length]
        vehicles = sorted({v for k in live for v in couples[k][1:]})
        found = {v: world.detect(v) for v in vehicles}
        for v in vehicles:
            view_of[(step, v)] = len(views)
            views.append(world.describe(v, found[v]))
            odometry.append(world.odometry(v))
        for k in live:
            _, ego, mate = couples[k]
            overlap, hard = classify(ViewSummary.of(found[ego]), ViewSummary.of(found[mate]))
            pose = relative_pose(world.vehicle_pose(ego), world.vehicle_pose(mate))
            track_pairs[k].append(len(pairs))
            pairs.append((view_of[(step, ego)], view_of[(step, mate)], pose, overlap, hard))
        world.step()
    # Pairs are stored track by track, each in time order.
    order = [p for track in track_pairs for p in track]
    arrays = shard_arrays(views, [pairs[p] for p in order])
    lengths = [len(track) for track in track_pairs]
    arrays["track_offsets"] = np.concatenate([[0], np.cumsum(lengths)])
    arrays["view_odometry_reference"] = np.array([o.reference_step for o in odometry])
    arrays["view_odometry"] = np.array([o.pose for o in odometry]).reshape(-1, 3)
    arrays["view_odometry_covariance"] = np.array([o.covariance for o in odometry]).reshape(
        -1, 3, 3
    )
    return arrays


def _run_job(
    args: tuple[DatasetConfig, SequenceConfig, TrackJob],
) -> tuple[TrackJob, dict[str, np.ndarray]]:
    config, sequences, job = args
    return job, sample_town_tracks(config, sequences, job)


def generate_tracks(
    config: DatasetConfig,
    sequences: SequenceConfig,
    out: str | Path,
    tracks: int,
    seed: int,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a dataset of `tracks` tracks to `out` (format version 2, docs/dataset-format.md),
    one town at a time."""
    config.validate()
    sequences.validate()
    if tracks < 1:
        raise ValueError("--tracks must be at least 1")
    jobs = plan_tracks(config, sequences, tracks, seed)
    writer = DatasetWriter(
        out,
        config.world.feature_dim,
        config.to_dict(),
        overwrite,
        version=SEQUENCE_FORMAT_VERSION,
    )
    try:
        args = [(config, sequences, job) for job in jobs]
        for job, arrays in in_job_order(_run_job, args, workers):
            writer.add_shard(job.split, arrays, town_seed=job.seed)
            if progress:
                progress(job.tracks)
        return writer.finish(seed=seed, requested_tracks=tracks, sequences=asdict(sequences))
    except BaseException:
        writer.abort()
        raise
