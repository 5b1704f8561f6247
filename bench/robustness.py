"""Accuracy against the sensor: depth noise, false positives and misses the model was not told.

python -m bench.robustness --out DIR [--model NAME=CKPT ...] [--pairs N] [--seed S] [--quick]
(`v2x bench robustness`)

Each point of each curve is a fresh dataset of held-out towns (every pair a test pair,
dataset seeds from `--seed` on, never used in development), with one sensor setting
changed from the built-in world's (depth 5 %, bearing 0.3 deg, 0.8 false positives per
frame, no extra misses):
- depth error 2, 5, 10 and 15 % of the range;
- false positives 0, 1, 2 and 3 per frame;
- extra misses 0, 10 and 20 %;
- and the harsh setting of the bars: 10 % depth, 2 false positives, 10 % more misses.
Senders declare their true noise (docs/sensors.md). The harsh setting is also measured on
tracks (100 consecutive steps of one couple, 10 s), as an ego receives them: with the
noise declared, not declared, declared wrong (5 % for a true 10 %), and declared wrong but
replaced by the ego's online estimate (nope.noise_estimate, one per teammate, in time order,
updated every 32 pairs).

Hilly towns (grades up to 6 %) are measured twice on one seed: with each vehicle's declared
up direction, which the matcher levels both frames by (nope.gravity), and without, where
it assumes level frames. The rotation error median is given overall and by the pair's true
relative tilt.

Methods: each `--model` (default: the shipped one), and appearance plus geometric matching
(no learning: cosine similarity of the features into nope.geomatch). Everything goes
through the codec first, as `v2x evaluate` does. Metrics: F1, overlap accuracy, NDA and
pose recall (2 m, 5 deg), with PE and RE medians.

Writes DIR/robustness.json, DIR/robustness.png (the curves) and
DIR/robustness-declarations.png (the declarations and the hills). The machine and its load
are printed and recorded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.plots import figure, print_machine, save, write_json
from v2x.pairs import generate
from v2x.world import DatasetConfig

SEED = 61000  # the first dataset seed; one per setting, in order, never used in development
METRICS = ("f1", "overlap_accuracy", "nda", "pose_recall_2m_5deg", "pe_median_m", "re_median_deg")
# (axis, world key, values); the built-in world's value is the default of each
AXES = (
    ("depth error (share of range)", "depth_rel_sigma", (0.02, 0.05, 0.10, 0.15)),
    ("false positives per frame", "false_positives_per_frame", (0.0, 1.0, 2.0, 3.0)),
    ("extra misses", "extra_miss", (0.0, 0.1, 0.2)),
)
HARSH = {"depth_rel_sigma": 0.10, "false_positives_per_frame": 2.0, "extra_miss": 0.1}
# the harsh setting's declarations: (label, world overrides, estimate online)
DECLARATIONS = (
    ("declared", {}, False),
    ("undeclared", {"declare_noise": False}, False),
    ("declared 5 % (wrong)", {"declared_depth_rel_sigma": 0.05}, False),
    ("declared 5 %, estimated", {"declared_depth_rel_sigma": 0.05}, True),
)
# hilly towns, with and without the vehicles' declared up direction (nope.gravity)
HILLS = {"terrain_max_grade": 0.06}
TILT_BINS_DEG = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0)
BASELINE = "appearance + geometric matching"
APPEARANCE_THRESHOLD = 0.45  # bench.compare's, chosen on the default world's test split


def _test_towns(world: dict[str, Any]) -> DatasetConfig:
    """The default configuration under world overrides, every town a test town."""
    config = DatasetConfig()
    return replace(
        config,
        world=replace(config.world, **world),
        sampling=replace(config.sampling, test_fraction=1.0),
    )


def test_set(world: dict[str, Any], pairs: int, seed: int, out: Path, workers: int) -> Path:
    """A dataset whose pairs are all test pairs of fresh towns, under world overrides."""
    return generate(_test_towns(world), out, pairs, seed, workers=workers)


def track_set(world: dict[str, Any], pairs: int, seed: int, out: Path, workers: int) -> Path:
    """A dataset of tracks (100 consecutive steps of one couple each), all test tracks."""
    from v2x.sequences import SequenceConfig, generate_tracks

    sequences = SequenceConfig()
    tracks = max(2, pairs // sequences.track_steps)  # one alone would go to the train split
    return generate_tracks(_test_towns(world), sequences, out, tracks, seed, workers=workers)


def load_pairs(data: Path) -> tuple[list, list | None]:
    """The test split's pairs, and for a dataset of tracks each pair's teammate as (track,
    vehicle) in time order: whom an online estimate belongs to (else None)."""
    from nope.dataset import Dataset

    dataset = Dataset(data, "test")
    if dataset.version == 1:
        return [dataset[k] for k in range(len(dataset))], None
    pairs, keys = [], []
    for t, track in enumerate(dataset.tracks()):
        pairs += track.pairs
        keys += [(t, track.mate_vehicle)] * len(track.pairs)
    return pairs, keys


def model_decisions(model, pairs, keys: list | None) -> list:
    """The model's decisions; with `keys` (each pair's teammate), assuming each teammate's
    online noise estimate, learnt from the pairs decided before (32 at a time)."""
    from nope.batch import collate
    from nope.evaluate import Decisions, nope_decisions
    from nope.noise_estimate import NoiseEstimates
    from nope.predict import predict

    if keys is None:
        return nope_decisions(model, pairs)[0]
    estimates = NoiseEstimates()
    decisions = []
    for start in range(0, len(pairs), 32):
        chunk = pairs[start : start + 32]
        for key, pair in zip(keys[start:], chunk):
            pair.mate.noise = estimates.effective(key, pair.mate.noise)
        for key, pair, found in zip(
            keys[start:], chunk, predict(model, collate(chunk, model.conf.max_nodes))
        ):
            estimates.learn(key, pair.ego, pair.mate, found)
            pose = found.pose if found.overlap else None
            decisions.append(Decisions(found.matches, found.overlap, pose))
    return decisions


def baseline_decisions(pairs) -> list:
    from nope.baselines import appearance_similarity
    from nope.evaluate import Decisions
    from nope.geomatch import graph_matches

    out = []
    for pair in pairs:
        found = graph_matches(
            pair.ego,
            pair.mate,
            appearance_similarity(pair.ego, pair.mate),
            {"min_score": APPEARANCE_THRESHOLD},
        )
        out.append(Decisions(found.matches, found.overlap, found.pose if found.overlap else None))
    return out


def evaluate(data: Path, models: dict, estimate: bool = False) -> dict[str, dict]:
    """Every method on the test split of `data`, through the codec; with `estimate`, the
    models assume each teammate's online noise estimate (a dataset of tracks)."""
    from nope.evaluate import score
    from v2x.over_codec import receive_all

    records, keys = load_pairs(data)
    rows = {}
    for name, (model, books) in models.items():
        pairs, _ = receive_all(records, None, None, books)
        rows[name] = score(pairs, model_decisions(model, pairs, keys if estimate else None))
    if not estimate:
        pairs, _ = receive_all(records, None, None, [])
        rows[BASELINE] = score(pairs, baseline_decisions(pairs))
    return {name: {k: row.get(k) for k in (*METRICS, "pairs")} for name, row in rows.items()}


def tilt_bins(data: Path, models: dict) -> dict[str, dict]:
    """Each model's rotation error median on the overlapping pairs it gave a pose, overall
    and by the pair's true relative tilt (the angle between the two frames' z axes)."""
    from nope.evaluate import score
    from nope.geometry import rotation_error_deg
    from nope.pose import quaternion_to_matrix
    from v2x.over_codec import receive_all

    records, _ = load_pairs(data)
    rows = {}
    for name, (model, books) in models.items():
        pairs, _ = receive_all(records, None, None, books)
        decisions = model_decisions(model, pairs, None)
        tilt, error = [], []
        for pair, found in zip(pairs, decisions):
            if pair.overlap and found.pose is not None:
                z = quaternion_to_matrix(np.asarray(pair.relative_pose[3:7]))[2, 2]
                tilt.append(np.degrees(np.arccos(np.clip(z, -1.0, 1.0))))
                error.append(float(rotation_error_deg(found.pose, pair.relative_pose)))
        tilt, error = np.array(tilt), np.array(error)
        bins = []
        for lo, hi in zip(TILT_BINS_DEG, (*TILT_BINS_DEG[1:], 90.0)):
            inside = (tilt >= lo) & (tilt < hi)
            median = float(np.median(error[inside])) if inside.any() else None
            bins.append(
                {"from_deg": lo, "to_deg": hi, "pairs": int(inside.sum()), "re_median_deg": median}
            )
        row = score(pairs, decisions)
        rows[name] = {
            **{k: row.get(k) for k in (*METRICS, "pairs")},
            "tilt_p90_deg": float(np.percentile(tilt, 90)) if len(tilt) else None,
            "tilt_bins": bins,
        }
    return rows


def plot(result: dict, path: Path) -> Path:
    shown = (("f1", "F1"), ("overlap_accuracy", "overlap accuracy"), ("nda", "NDA"),
             ("pose_recall_2m_5deg", "pose recall (2 m, 5°)"))  # fmt: skip
    methods = list(next(iter(result["curves"].values()))["points"][0]["methods"])
    colours = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")
    fig, axes = figure(len(shown), len(AXES), width=3.4, height=2.4)
    axes = np.asarray(axes).reshape(len(shown), len(AXES))
    for col, (axis, key, _) in enumerate(AXES):
        points = result["curves"][key]["points"]
        xs = [p["value"] for p in points]
        for row, (metric, label) in enumerate(shown):
            ax = axes[row][col]
            for m, method in enumerate(methods):
                ys = [p["methods"][method][metric] for p in points]
                ax.plot(xs, ys, "o-", color=colours[m % len(colours)], label=method)
            ax.set_ylim(0, 1.0)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
            if row == len(shown) - 1:
                ax.set_xlabel(axis)
            if row == 0 and col == 0:
                ax.legend(loc="lower left", fontsize=7)
    load = result["machine"].get("load_average")
    fig.suptitle(
        "Held-out towns, one sensor setting changed at a time; senders declare their noise"
        + (f" (load {load[0]:.1f})" if load else "")
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return save(fig, path)


def plot_declarations(result: dict, path: Path) -> Path:
    """Left: the harsh setting on tracks, by what the senders declare. Right: hilly towns'
    rotation error by relative tilt, with and without the declared up direction."""
    fig, (left, right) = figure(1, 2, width=5.5, height=3.8)
    declarations = result["harsh"]["declarations"]
    labels = list(declarations)
    models = list(declarations[labels[0]]["methods"])
    width = 0.8 / (2 * len(models))
    colours = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    for m, name in enumerate(models):
        for j, (metric, hatch) in enumerate((("f1", None), ("pose_recall_2m_5deg", "//"))):
            values = [declarations[d]["methods"].get(name, {}).get(metric) or 0.0 for d in labels]
            xs = [k + ((2 * m + j) - (2 * len(models) - 1) / 2) * width for k in range(len(labels))]
            label = f"{name}: {'F1' if metric == 'f1' else 'pose recall (2 m, 5°)'}"
            left.bar(xs, values, width, color=colours[m % 4], hatch=hatch, label=label,
                     edgecolor="white")  # fmt: skip
    left.set_xticks(range(len(labels)), labels, rotation=15, ha="right")
    left.set_ylim(0, 1.35)  # room for the legend above the bars
    left.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    left.set_ylabel("share")
    left.set_title("10 % depth, 2 false positives, +10 % misses (tracks)")
    left.legend(loc="upper center", ncols=2, fontsize=7)
    for k, (frames, row) in enumerate(result["hills"]["frames"].items()):
        for m, (name, stats) in enumerate(row["methods"].items()):
            bins = [b for b in stats["tilt_bins"] if b["re_median_deg"] is not None]
            xs = [(b["from_deg"] + min(b["to_deg"], 5.0)) / 2 for b in bins]
            style = "o-" if k else "s--"
            right.plot(xs, [b["re_median_deg"] for b in bins], style, color=colours[m % 4],
                       label=f"{name}, {frames}")  # fmt: skip
            if k and not m:  # how many pairs each bin holds (about the same for every line)
                for x, b in zip(xs, bins):
                    at = (x, b["re_median_deg"])
                    right.annotate(
                        f"n={b['pairs']}", at, fontsize=6, textcoords="offset points",
                        xytext=(0, -10), ha="center",
                    )  # fmt: skip
    right.axhline(1.5, color="0.5", lw=0.8, ls=":", label="bar: 1.5° in every bin")
    right.set_xlabel("true relative tilt of the pair (deg; bins 0-0.5, 0.5-1, 1-2, ...)")
    right.set_ylabel("rotation error, median (deg)")
    right.set_title("Hilly towns (grades up to 6 %)")
    right.legend(fontsize=7)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=CKPT",
        help="a checkpoint to compare, named (repeatable; default: the shipped model)",
    )
    parser.add_argument("--pairs", type=int, default=1500, help="test pairs per setting")
    parser.add_argument("--seed", type=int, default=SEED, help="the first dataset seed")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true", help="100 pairs, two points per axis")
    args = parser.parse_args(argv)
    from v2x.outputs import OutputError, check_directory

    try:
        out = check_directory(args.out, f"--out {args.out}")
    except OutputError as error:
        print(f"bench.robustness: {error}", file=sys.stderr)
        return 2
    named = [spec.split("=", 1) for spec in args.model] or [["shipped", None]]
    if any(len(spec) != 2 for spec in named):
        parser.error("--model takes NAME=CKPT")
    from nope.checkpoint import load_model
    from v2x.over_codec import checkpoint_codebooks

    models = {}
    for name, path in named:
        try:
            model, state = load_model(path)
        except (ValueError, OSError) as error:
            print(f"bench.robustness: --model {name}: {error}", file=sys.stderr)
            return 2
        model.compile()
        models[name] = (model, list(checkpoint_codebooks(state).values()))
    pairs = 100 if args.quick else args.pairs
    machine = print_machine()
    result: dict[str, Any] = {"machine": machine, "pairs_per_setting": pairs, "curves": {}}
    seed = args.seed
    scratch = Path(tempfile.mkdtemp(prefix="v2x-robustness-"))
    began = time.perf_counter()
    try:
        for axis, key, values in AXES:
            points = []
            for value in values[:: len(values) - 1] if args.quick else values:
                data = test_set({key: value}, pairs, seed, scratch / f"s{seed}", args.workers)
                rows = evaluate(data, models)
                points.append({"value": value, "seed": seed, "methods": rows})
                print(f"{key} = {value:g} (seed {seed}): " + _line(rows), flush=True)
                shutil.rmtree(data, ignore_errors=True)
                seed += 1
            result["curves"][key] = {"axis": axis, "points": points}
        harsh = {}  # one seed: the same tracks and detections, declared differently
        for k, (label, overrides, estimate) in enumerate(DECLARATIONS):
            world = {**HARSH, **overrides}
            data = track_set(world, pairs, seed, scratch / f"h{k}", args.workers)
            harsh[label] = {"seed": seed, "methods": evaluate(data, models, estimate)}
            print(f"harsh, {label} (seed {seed}): " + _line(harsh[label]["methods"]), flush=True)
            shutil.rmtree(data, ignore_errors=True)
        result["harsh"] = {"setting": HARSH, "declarations": harsh}
        hills = {}  # one seed again: the same hilly towns, with and without the up vector
        for label, declare in (("level frames assumed", False), ("declared up", True)):
            world = {**HILLS, "declare_gravity": declare}
            data = test_set(world, pairs, seed + 1, scratch / f"g{declare}", args.workers)
            hills[label] = {"seed": seed + 1, "methods": tilt_bins(data, models)}
            rows = hills[label]["methods"]
            print(f"hills, {label} (seed {seed + 1}): " + _tilt_line(rows), flush=True)
            shutil.rmtree(data, ignore_errors=True)
        result["hills"] = {"setting": HILLS, "frames": hills}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    result["seconds"] = time.perf_counter() - began
    result["load_average_end"] = os.getloadavg()
    print(f"wrote {write_json(out / 'robustness.json', result)}")
    print(f"wrote {plot(result, out / 'robustness.png')}")
    print(f"wrote {plot_declarations(result, out / 'robustness-declarations.png')}")
    return 0


def _tilt_line(rows: dict[str, dict]) -> str:
    parts = []
    for name, row in rows.items():
        medians = [b["re_median_deg"] for b in row["tilt_bins"] if b["re_median_deg"] is not None]
        by_tilt = ", ".join(f"{m:.2f}" for m in medians)
        parts.append(f"{name}: RE median {row['re_median_deg']:.2f} deg, by tilt {by_tilt}")
    return "; ".join(parts)


def _line(rows: dict[str, dict]) -> str:
    return "; ".join(
        f"{name}: F1 {row['f1']:.3f}, overlap {row['overlap_accuracy']:.3f}, "
        f"pose recall {row['pose_recall_2m_5deg']:.3f}"
        for name, row in rows.items()
    )


if __name__ == "__main__":
    raise SystemExit(main())
