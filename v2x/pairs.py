"""Sampling (ego, teammate) pairs from the world and writing them as a dataset.

One town is one unit of work: it is simulated, sampled at regular instants, and its pairs
become one shard. A town's quota of overlapping and non-overlapping pairs is fixed before
it runs, so the result does not depend on how many worker processes build the towns.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nope.dataset import DatasetWriter
from nope.pose import relative_pose
from nope.sensor_noise import SensorNoise
from v2x.world import DatasetConfig, Observation, World
from v2x.world.sensor import Detections

SPLIT_CODE = {"train": 1, "test": 2}


def town_seed(seed: int, split: str, index: int) -> int:
    """World seed of the index-th town of a split; train and test draw from separate streams."""
    state = np.random.SeedSequence(seed, spawn_key=(SPLIT_CODE[split], index)).generate_state(2)
    return int(state[0]) << 32 | int(state[1])


@dataclass
class TownJob:
    split: str
    index: int
    seed: int  # world seed of the town
    pairs: int  # how many pairs this town contributes
    overlapping: int  # of which overlapping


def plan(config: DatasetConfig, pairs: int, seed: int) -> list[TownJob]:
    """Split the requested pairs into train and test towns with fixed quotas."""
    sampling = config.sampling
    test_pairs = int(round(pairs * sampling.test_fraction)) if pairs > 1 else 0
    jobs = []
    for split, count in (("train", pairs - test_pairs), ("test", test_pairs)):
        towns = math.ceil(count / sampling.pairs_per_town)
        for index in range(towns):
            quota = min(sampling.pairs_per_town, count - index * sampling.pairs_per_town)
            overlapping = int(round(quota * sampling.overlap_fraction))
            jobs.append(TownJob(split, index, town_seed(seed, split, index), quota, overlapping))
    return jobs


@dataclass
class ViewSummary:
    """The sets that decide how a pair of views is classified."""

    objects: frozenset[int]  # true objects seen
    groups: frozenset[int]  # their look-alike groups

    @classmethod
    def of(cls, found: Detections) -> ViewSummary:
        real = found.ids >= 0
        return cls(frozenset(found.ids[real].tolist()), frozenset(found.groups[real].tolist()))


def classify(ego: ViewSummary, mate: ViewSummary) -> tuple[bool, bool]:
    """(overlap, hard negative). Overlap: a true object seen by both (the paper's rule).
    Hard negative: no overlap, yet the views share at least two look-alike groups."""
    if not ego.objects.isdisjoint(mate.objects):
        return True, False
    return False, len(ego.groups & mate.groups) >= 2


def sample_town(config: DatasetConfig, job: TownJob) -> dict[str, np.ndarray]:
    """Simulate one town and return its shard arrays (see nope.dataset.SHARD_ARRAYS)."""
    sampling = config.sampling
    world = World(config.world, job.seed)
    rng = np.random.default_rng(np.random.SeedSequence(job.seed, spawn_key=(5,)))
    world.step(sampling.warmup_steps)
    need_overlap, need_negative = job.overlapping, job.pairs - job.overlapping
    ratio = (1 - sampling.overlap_fraction) / max(sampling.overlap_fraction, 1e-9)
    views: list[Observation] = []
    pairs: list[tuple[int, int, np.ndarray, bool, bool]] = []
    max_instants = 4 * job.pairs // max(sampling.max_pairs_per_instant // 2, 1) + 100
    for _ in range(max_instants):
        if need_overlap + need_negative == 0:
            break
        detections = [world.detect(v) for v in range(world.num_connected)]
        summaries = [ViewSummary.of(d) for d in detections]
        overlapping, hard, easy = [], [], []
        for i, ego in enumerate(summaries):
            for j, mate in enumerate(summaries):
                if i != j:
                    overlap, is_hard = classify(ego, mate)
                    (overlapping if overlap else hard if is_hard else easy).append((i, j))
        cap = sampling.max_pairs_per_instant
        n_overlap = min(len(overlapping), cap // 2 if need_negative else cap, need_overlap)
        if need_overlap == 0:
            n_negative = min(len(hard) + len(easy), need_negative, cap)
        else:
            n_negative = min(
                len(hard) + len(easy),
                need_negative,
                cap - n_overlap,
                math.ceil(max(n_overlap, 1) * ratio),
            )
        n_hard = min(
            len(hard),
            max(int(round(n_negative * sampling.hard_negative_share)), n_negative - len(easy)),
        )
        chosen = (
            _pick(rng, overlapping, n_overlap, True, False)
            + _pick(rng, hard, n_hard, False, True)
            + _pick(rng, easy, n_negative - n_hard, False, False)
        )
        need_overlap -= n_overlap
        need_negative -= n_negative
        index_of: dict[int, int] = {}
        for i, j, overlap, is_hard in chosen:
            for v in (i, j):
                if v not in index_of:
                    index_of[v] = len(views)
                    views.append(world.describe(v, detections[v]))
            pose = relative_pose(world.vehicle_pose(i), world.vehicle_pose(j))
            pairs.append((index_of[i], index_of[j], pose, overlap, is_hard))
        world.step(sampling.sample_every_steps)
    if need_overlap + need_negative:
        raise RuntimeError(
            f"town {job.split}/{job.index} (seed {job.seed}) produced only "
            f"{len(pairs)} of {job.pairs} pairs; the world is too sparse for "
            "this sampling configuration"
        )
    return shard_arrays(views, pairs)


def _pick(
    rng: np.random.Generator, candidates: list, count: int, overlap: bool, hard: bool
) -> list[tuple[int, int, bool, bool]]:
    if count <= 0:
        return []
    chosen = rng.choice(len(candidates), size=count, replace=False)
    return [(*candidates[k], overlap, hard) for k in sorted(chosen.tolist())]


def _noise_row(noise: SensorNoise | None) -> tuple[float, float]:
    """A view's row of the shard's view_noise: NaN when it declares nothing."""
    return (np.nan, np.nan) if noise is None else (noise.depth_rel_sigma, noise.bearing_sigma_deg)


def _up_row(up: np.ndarray | None) -> np.ndarray:
    """A view's row of the shard's view_up: NaN when it declares nothing."""
    return np.full(3, np.nan) if up is None else up


def shard_arrays(views: list[Observation], pairs: list) -> dict[str, np.ndarray]:
    sizes = [v.graph.num_nodes for v in views]
    dim = views[0].graph.feature_dim if views else 0

    def nodes(get: Callable[[Observation], np.ndarray], width: int | None) -> np.ndarray:
        parts = [get(v) for v in views]
        empty = np.zeros((0,) if width is None else (0, width))
        return np.concatenate(parts) if parts else empty

    return {
        "view_offsets": np.concatenate([[0], np.cumsum(sizes)]),
        "view_pose": np.array([v.pose for v in views]).reshape(-1, 7),
        "view_vehicle": np.array([v.vehicle for v in views]),
        "view_step": np.array([v.step for v in views]),
        "view_noise": np.array([_noise_row(v.graph.noise) for v in views]).reshape(-1, 2),
        "view_up": np.array([_up_row(v.graph.up) for v in views]).reshape(-1, 3),
        "positions": nodes(lambda v: v.graph.positions, 3),
        "features": nodes(lambda v: v.graph.features, dim),
        "class_ids": nodes(lambda v: v.graph.class_ids, None),
        "confidences": nodes(lambda v: v.graph.confidences, None),
        "object_ids": nodes(lambda v: v.object_ids, None),
        "true_positions": nodes(lambda v: v.true_positions, 3),
        "pair_views": np.array([(p[0], p[1]) for p in pairs]).reshape(-1, 2),
        "pair_pose": np.array([p[2] for p in pairs]).reshape(-1, 7),
        "pair_overlap": np.array([p[3] for p in pairs], dtype=bool),
        "pair_hard_negative": np.array([p[4] for p in pairs], dtype=bool),
    }


def _run_job(args: tuple[DatasetConfig, TownJob]) -> tuple[TownJob, dict[str, np.ndarray]]:
    config, job = args
    return job, sample_town(config, job)


def generate(
    config: DatasetConfig,
    out: str | Path,
    pairs: int,
    seed: int,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a dataset of `pairs` pairs to `out`, one town at a time (memory stays bounded
    by a town's shard). Towns are built by `workers` processes, results written in order."""
    config.validate()
    if pairs < 1:
        raise ValueError("--pairs must be at least 1")
    jobs = plan(config, pairs, seed)
    writer = DatasetWriter(out, config.world.feature_dim, config.to_dict(), overwrite)
    try:
        for job, arrays in _results(config, jobs, workers):
            writer.add_shard(job.split, arrays, town_seed=job.seed)
            if progress:
                progress(job.pairs)
        return writer.finish(seed=seed, requested_pairs=pairs)
    except BaseException:
        writer.abort()
        raise


def _results(
    config: DatasetConfig, jobs: list[TownJob], workers: int
) -> Iterator[tuple[TownJob, dict[str, np.ndarray]]]:
    yield from in_job_order(_run_job, [(config, job) for job in jobs], workers)


def in_job_order(run: Callable[[Any], Any], jobs: list, workers: int) -> Iterator[Any]:
    """run(job) for every job, in the jobs' order, on up to `workers` processes."""
    if workers <= 1 or len(jobs) <= 1:
        yield from map(run, jobs)
        return
    with multiprocessing.Pool(min(workers, len(jobs))) as pool:
        # imap keeps the shard order, and at most a few finished towns wait in memory
        yield from pool.imap(run, jobs)
