"""Train once on a mix of built-in and SUMO worlds: does the mix generalize better to a SUMO
scenario left out of training, and does it hold on the built-in test split?

python -m bench.mixed_worlds --out DIR --builtin DATA [--left-out random] [--checkpoint CKPT]

1. Training data, with the shipped model's budget of pairs (27,249): half the built-in
   dataset's training towns (DATA, e.g. `v2x dataset --pairs 30277 --seed 0`, the shipped
   model's), and the rest from fresh datasets of every shipped SUMO scenario but the left-out
   one, their towns interleaved (the last town, which validates and tunes the decisions, is
   a built-in one, as for the shipped model).
2. `v2x train` on it with the shipped model's recipe (11 epochs, 42 minutes at most, codec
   in the loop, `--export`). `--checkpoint` skips this and evaluates a model trained before.
3. The shipped and the mixed model on: the left-out scenario's held-out towns (fresh
   datasets of `--seeds`), every training scenario's held-out towns (fresh seeds), and the
   built-in test split of DATA.

Writes DIR/mixed_worlds.json and DIR/mixed_worlds.png.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench.plots import colour, figure, print_machine, save, write_json
from bench.sumo_worlds import METRICS, dataset, summary

SHIPPED_TRAIN_PAIRS = 27_249  # the shipped model's training pairs (docs/model.md)
SCENARIOS = ("grid", "spider", "random", "highway")
TRAIN_SEED = 71  # the SUMO training datasets' seed; evaluation seeds differ
EVAL_SEEDS = (81, 82, 83)
TITLES = {
    "f1": "F1",
    "overlap_accuracy": "overlap accuracy",
    "pose_recall_2m_5deg": "pose recall (2 m, 5°)",
}


def merge(sources: list[tuple[Path, int]], out: Path) -> Path:
    """One training dataset from the train towns of several: (dataset, towns to take) each,
    interleaved town by town, the first source's towns last (they validate)."""
    out.mkdir(parents=True)
    (out / "train").mkdir()
    (out / "test").mkdir()
    queues = []
    for path, towns in sources:
        meta = json.loads((path / "meta.json").read_text())
        queues.append([(path, entry) for entry in meta["splits"]["train"]["shards"][:towns]])
    first = json.loads((sources[0][0] / "meta.json").read_text())
    order = []
    while any(queues):
        for queue in reversed(queues):  # the first source's town comes last in each round
            if queue:
                order.append(queue.pop(0))
    shards = []
    for k, (path, entry) in enumerate(order):
        name = f"train/shard-{k:05d}.npz"
        os.link(path / entry["file"], out / name)
        world = json.loads((path / "meta.json").read_text())["config"]["world"]
        backend = world.get("backend", "builtin")
        shards.append({**entry, "file": name, "backend": backend})
    meta = {
        **first,
        "splits": {
            "train": {"pairs": sum(s["pairs"] for s in shards), "shards": shards},
            "test": {"pairs": 0, "shards": []},
        },
        "requested_pairs": sum(s["pairs"] for s in shards),
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return out


def evaluate(data: Path, checkpoint: str | None) -> dict[str, Any]:
    from v2x.over_codec import evaluate_checkpoint

    result = evaluate_checkpoint(str(data), checkpoint, sweep=False)
    return {**{k: result.get(k) for k in METRICS}, "test_pairs": result.get("pairs")}


def plot(result: dict, path: Path) -> Path:
    sets = list(result["evaluation"])
    models = ("shipped", "mixed")
    shown = ("f1", "overlap_accuracy", "pose_recall_2m_5deg")
    fig, axes = figure(1, len(shown), width=4.0, height=3.6)
    for ax, key in zip(axes, shown):
        for m, model in enumerate(models):
            means = [result["evaluation"][s][model]["summary"][key]["mean"] or 0 for s in sets]
            lows = [result["evaluation"][s][model]["summary"][key]["min"] or 0 for s in sets]
            highs = [result["evaluation"][s][model]["summary"][key]["max"] or 0 for s in sets]
            xs = [k + (m - 0.5) * 0.38 for k in range(len(sets))]
            err = [[a - b for a, b in zip(means, lows)], [b - a for a, b in zip(means, highs)]]
            ax.bar(xs, means, 0.38, yerr=err, capsize=2, color=colour(model, m), label=model)
        ax.set_xticks(range(len(sets)), sets, rotation=30, ha="right")
        ax.set_ylim(0, 1.05)
        ax.set_title(TITLES[key])
    axes[0].set_ylabel("held-out towns: mean over seeds (range)")
    axes[0].legend(title=f"left out: {result['left_out']}")
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--builtin", required=True, help="the built-in dataset (with test split)")
    parser.add_argument("--left-out", default="random", choices=SCENARIOS)
    parser.add_argument("--checkpoint", help="a mixed model trained before: skip training")
    parser.add_argument("--eval-pairs", type=int, default=6000, help="per evaluation dataset")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(EVAL_SEEDS))
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--time-limit", type=float, default=42.0, help="training minutes")
    parser.add_argument("--threads", type=int, help="torch threads of the training")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"machine": print_machine(), "left_out": args.left_out}
    scratch = Path(tempfile.mkdtemp(prefix="v2x-mixed-worlds-"))
    training = [s for s in SCENARIOS if s != args.left_out]
    checkpoint = args.checkpoint
    try:
        if checkpoint is None:
            builtin_meta = json.loads((Path(args.builtin) / "meta.json").read_text())
            builtin_towns = len(builtin_meta["splits"]["train"]["shards"]) // 2
            per_town = builtin_meta["splits"]["train"]["shards"][0]["pairs"]
            sumo_pairs = (SHIPPED_TRAIN_PAIRS - builtin_towns * per_town) // len(training)
            sources = [(Path(args.builtin), builtin_towns)]
            for name in training:
                # the dataset's own 10 % test split is left unused: its pairs are 1/0.9 more
                path = dataset(
                    f"sumo:{name}", int(sumo_pairs / 0.9) + 1, TRAIN_SEED, scratch / name,
                    args.workers,
                )  # fmt: skip
                sources.append((path, 10**6))
                print(f"training data: {name} {sumo_pairs} pairs", flush=True)
            merged = merge(sources, scratch / "mixed")
            result["training"] = json.loads((merged / "meta.json").read_text())["splits"]["train"][
                "pairs"
            ]
            checkpoint = str(out / "mixed.pt")
            command = [sys.executable, "-m", "v2x", "train", "--data", str(merged)]
            command += ["--out", str(scratch / "mixed-train.pt"), "--epochs", "11"]
            command += ["--time-limit", str(args.time_limit), "--export", checkpoint]
            if args.threads:
                command += ["--threads", str(args.threads)]
            print("training:", " ".join(command), flush=True)
            subprocess.run(command, check=True)
        result["checkpoint"] = checkpoint
        result["evaluation"] = {}
        for name in [args.left_out, *training]:
            runs: dict[str, list] = {"shipped": [], "mixed": []}
            for seed in args.seeds:
                data = dataset(
                    f"sumo:{name}", args.eval_pairs, seed, scratch / f"eval-{name}-{seed}",
                    args.workers,
                )  # fmt: skip
                for model, ckpt in (("shipped", None), ("mixed", checkpoint)):
                    runs[model].append({"seed": seed, **evaluate(data, ckpt)})
                shutil.rmtree(data)
            label = f"{name} (left out)" if name == args.left_out else name
            result["evaluation"][label] = {
                m: {"runs": r, "summary": summary(r)} for m, r in runs.items()
            }
            print(label, {m: summary(r)["f1"] for m, r in runs.items()}, flush=True)
        builtin = {
            m: [evaluate(Path(args.builtin), c)]
            for m, c in (("shipped", None), ("mixed", checkpoint))
        }
        result["evaluation"]["builtin test split"] = {
            m: {"runs": r, "summary": summary(r)} for m, r in builtin.items()
        }
        print("builtin", {m: r[0]["f1"] for m, r in builtin.items()}, flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    result["load_average_end"] = os.getloadavg()
    print(f"wrote {write_json(out / 'mixed_worlds.json', result)}")
    print(f"wrote {plot(result, out / 'mixed_worlds.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
