"""Training NOPE: seeded, resumable, with per-epoch metrics and an optional graph augmentation;
then the decision settings tuned on held-out towns for an export (`tune_decisions`).

The augmentation hook is how the codec's quantization noise enters the loop without nope/
importing codec/: the caller (`v2x train`) passes a function that round-trips the
teammate's graph through a randomly chosen quantizer and budget, exactly as the ego
receives it over the channel.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nope import predict
from nope.batch import collate
from nope.checkpoint import (
    checkpoint_state,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from nope.dataset import Dataset, PairRecord
from nope.losses import NOPELoss
from nope.model import NOPE

# (pair, rng) -> pair: a transformed copy, e.g. the teammate's graph after the codec
Augment = Callable[[PairRecord, np.random.Generator], PairRecord]


@dataclass
class TrainConfig:
    epochs: int = 12  # passes over the training pairs (the shipped model ran with --epochs 11)
    batch_size: int = 32  # pairs per optimizer step
    lr: float = 1e-3  # Adam learning rate (the paper's)
    lr_final_fraction: float = 0.05  # cosine decay to this share of lr by the last epoch
    seed: int = 0  # seeds shuffling, dropout, augmentation and initialization
    validation_pairs: int = 1000  # pairs held out from the training towns for the epoch log
    max_pairs: int | None = None  # use only the first pairs of the split (quick runs)
    time_limit_s: float | None = None  # stop after the epoch that passes this wall time
    threads: int | None = None  # torch threads (default: torch's choice)
    model: dict[str, Any] = field(default_factory=dict)  # NOPE conf overrides
    loss: dict[str, Any] = field(default_factory=dict)  # NOPELoss conf overrides


@dataclass
class EpochLog:
    epoch: int
    seconds: float
    train_loss: float
    train_high: float
    train_low: float
    val_f1: float
    val_overlap_accuracy: float
    val_pe_median_m: float
    lr: float


def split_validation(pairs: list, count: int) -> tuple[list, list]:
    """The last `count` items (pairs, or their indices; the last town's shard) validate, at
    most a fifth of them; the rest train."""
    count = min(count, len(pairs) // 5)
    return (pairs[:-count], pairs[-count:]) if count else (pairs, [])


def batches(items: list, size: int, rng: np.random.Generator | None) -> list[list]:
    order = rng.permutation(len(items)) if rng is not None else np.arange(len(items))
    return [[items[k] for k in order[i : i + size]] for i in range(0, len(items), size)]


def quick_validation(model: NOPE, pairs: list[PairRecord], batch_size: int = 64) -> dict:
    """Match F1, overlap accuracy and the learned pose's median error on held-out pairs."""
    from nope.metrics import MatchCounts

    model.eval()
    counts, right, errors = MatchCounts(), 0, []
    with torch.inference_mode():
        for chunk in batches(pairs, batch_size, None):
            data = collate(chunk, model.conf.max_nodes)
            pred = model(data)
            matched = predict.match(model, data, pred["match_probs"])
            for k, (pair, found) in enumerate(zip(chunk, matched)):
                counts.add(found.matches, pair.correspondences())
                right += found.overlap == bool(data["overlap"][k])
                if pair.overlap and "pose_t" in pred:
                    t = pred["pose_t"][k].numpy()
                    errors.append(float(np.linalg.norm(t - pair.relative_pose[:3])))
    return {
        "f1": counts.f1,
        "overlap_accuracy": right / max(len(pairs), 1),
        "pe_median_m": float(np.median(errors)) if errors else math.nan,
    }


def train(
    data_dir: str | Path,
    out: str | Path,
    config: TrainConfig,
    augment: Augment | None = None,
    extras: dict[str, Any] | None = None,
    log: Callable[[str], None] = print,
    progress: bool = True,
) -> dict[str, Any]:
    """Train on the train split of `data_dir`, checkpointing to `out` after every epoch.

    If `out` exists, training resumes from it (same config required), so an interrupted
    run continues where its last epoch ended. `extras` (e.g. a codec codebook) are stored
    in the checkpoint. Returns the final checkpoint state.
    """
    from tqdm import tqdm

    out = Path(out)
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    dataset = Dataset(data_dir, "train")
    pairs = (
        list(dataset)
        if config.max_pairs is None
        else [dataset[k] for k in range(min(config.max_pairs, len(dataset)))]
    )
    train_pairs, val_pairs = split_validation(pairs, config.validation_pairs)
    model = NOPE({"input_dim": dataset.feature_dim, **config.model})
    criterion = NOPELoss(config.loss)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    steps_per_epoch = math.ceil(len(train_pairs) / config.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda step: cosine(
            step / max(steps_per_epoch * config.epochs, 1), config.lr_final_fraction
        ),
    )
    history: list[dict] = []
    start_epoch = 0
    if out.exists():
        state = load_checkpoint(out)
        if _identity(state["train_config"]) != _identity(asdict(config)):
            raise ValueError(
                f"{out} was trained with another configuration; choose a new "
                "--out or the same settings to resume"
            )
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        history, start_epoch = state["history"], state["epoch"]
        log(f"resuming {out} after epoch {start_epoch}")
    log(
        f"training on {len(train_pairs)} pairs, validating on {len(val_pairs)}, "
        f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters"
    )
    started = time.time()
    state: dict[str, Any] = {}
    for epoch in range(start_epoch, config.epochs):
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(epoch,)))
        torch.manual_seed(config.seed * 1000 + epoch)
        model.train()
        sums = {"total": 0.0, "high": 0.0, "low": 0.0}
        epoch_start = time.time()
        bar = tqdm(
            batches(train_pairs, config.batch_size, rng),
            desc=f"epoch {epoch + 1}",
            unit="batch",
            disable=not progress,
            leave=False,
        )
        for chunk in bar:
            if augment is not None:
                chunk = [augment(p, rng) for p in chunk]
            data = collate(chunk, model.conf.max_nodes)
            losses = criterion(model(data), data)
            optimizer.zero_grad()
            losses["total"].backward()
            # clipped apart: the pose loss is in square metres and would otherwise
            # shrink the matching network's gradients through a shared norm
            for group in parameter_groups(model):
                torch.nn.utils.clip_grad_norm_(group, 5.0)
            optimizer.step()
            schedule.step()
            for key in sums:
                sums[key] += float(losses[key].detach()) if key in losses else 0.0
            bar.set_postfix(loss=f"{losses['total'].item():.3f}")
        val = (
            quick_validation(model, val_pairs)
            if val_pairs
            else {"f1": math.nan, "overlap_accuracy": math.nan, "pe_median_m": math.nan}
        )
        entry = EpochLog(
            epoch + 1,
            time.time() - epoch_start,
            sums["total"] / steps_per_epoch,
            sums["high"] / steps_per_epoch,
            sums["low"] / steps_per_epoch,
            val["f1"],
            val["overlap_accuracy"],
            val["pe_median_m"],
            schedule.get_last_lr()[0],
        )
        history.append(asdict(entry))
        log(json.dumps(asdict(entry)))
        state = checkpoint_state(
            model,
            optimizer=optimizer.state_dict(),
            schedule=schedule.state_dict(),
            epoch=epoch + 1,
            history=history,
            train_config=asdict(config),
            data=str(data_dir),
            **(extras or {}),
        )
        save_checkpoint(out, state)
        with open(out.with_name(out.name + ".log.jsonl"), "a") as f:
            f.write(json.dumps(asdict(entry)) + "\n")
        if config.time_limit_s is not None and time.time() - started > config.time_limit_s:
            log(f"time limit reached after epoch {epoch + 1}")
            break
    return state or load_checkpoint(out)


# settings that may change between a run and its resumption (more epochs, another machine)
RESUMABLE_CHANGES = ("epochs", "time_limit_s", "threads")


def _identity(config: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if k not in RESUMABLE_CHANGES}


def parameter_groups(model: NOPE) -> list[list[torch.nn.Parameter]]:
    """The pose network's parameters, and all the others."""
    pose = {id(p) for p in model.pose.parameters()} if model.pose is not None else set()
    groups = [
        [p for p in model.parameters() if id(p) in pose],
        [p for p in model.parameters() if id(p) not in pose],
    ]
    return [g for g in groups if g]


def cosine(progress: float, final: float) -> float:
    return final + (1 - final) * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


def held_out_pairs(data_dir: str | Path, config: TrainConfig) -> list[PairRecord]:
    """The held-out training towns' pairs (the validation pairs of `train`)."""
    dataset = Dataset(data_dir, "train")
    count = len(dataset) if config.max_pairs is None else min(config.max_pairs, len(dataset))
    # the same split as training's, on indices, so that only the held-out pairs are read
    _, held_out = split_validation(list(range(count)), config.validation_pairs)
    return [dataset[k] for k in held_out]


def tune_decisions(state: dict[str, Any], data_dir: str | Path, config: TrainConfig) -> dict:
    """Choose the decision settings on the held-out training towns (never the test split):
    tau of the paper's matcher by the best correspondence F1; the geometric matcher's search
    and share-rule settings by the best F1 + overlap accuracy, then its verifier, fitted for
    that search (nope.evaluate.tune_verifier). Updates the state; returns the winners."""
    from nope.evaluate import (
        GEOMATCH_RULE,
        GEOMATCH_SEARCH,
        geomatch_sweep,
        match_probabilities,
        threshold_sweep,
        tune_verifier,
    )

    pairs = held_out_pairs(data_dir, config)
    model = model_from_checkpoint(state).compile()  # the sweeps run the high level many times
    sweep = threshold_sweep(model, pairs, thresholds=np.round(np.arange(0.05, 1.0, 0.025), 3))
    best_tau = max(sweep, key=lambda row: row["f1"])
    probs = match_probabilities(model, pairs)
    geo = geomatch_sweep(model, pairs, probs=probs)
    best_geo = max(geo, key=lambda row: row["f1"] + row["overlap_accuracy"])
    chosen = {key: best_geo[key] for key in (*GEOMATCH_SEARCH, *GEOMATCH_RULE)}
    verified = tune_verifier(model, pairs, chosen, probs)
    chosen.update(verifier=verified["verifier"], accept_probability=verified["accept_probability"])
    state["model_conf"] = {
        **state["model_conf"],
        "match_threshold": best_tau["threshold"],
        "geomatch": chosen,
    }
    state["validation_sweep"] = sweep
    state["validation_geomatch_sweep"] = geo
    state["validation_verifier"] = verified
    return {"tau": best_tau, "geomatch": best_geo, "verifier": verified}
