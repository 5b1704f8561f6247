"""The threshold figure (the paper's Fig. 5): overlap accuracy and F1 against tau.

    python -m bench.tau_figure --out DIR --metrics FILE          # a `v2x evaluate` JSON
    python -m bench.tau_figure --out DIR [--quick] [--data DIR] [--checkpoint CKPT]
                               [--max-pairs 1000] [--budget B] [--quantizer Q]

With --metrics, the `tau_sweep` list that `v2x evaluate` writes is plotted as it is.
Otherwise the sweep is computed the same way (v2x.over_codec.evaluate_checkpoint: the
teammate graphs through the codec at --budget / --quantizer, then
nope.evaluate.threshold_sweep) on the test split of --data, or of a small dataset of the
default world generated into a temporary directory. Each point thresholds the same match
probabilities at tau (Hungarian assignment, overlap iff at least min_matches matches).
Prints the sweep, marks the best tau of each metric and the model's own threshold, and
shades the paper's best range [0.6, 0.7]. Writes DIR/tau_figure.json and DIR/tau_figure.png.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

PAPER_BEST = (0.6, 0.7)  # the paper's best range of tau for both metrics


def from_metrics(path: str) -> tuple[list[dict], dict[str, Any]]:
    data = json.loads(Path(path).read_text())
    sweep = data.get("tau_sweep") if isinstance(data, dict) else None
    if not sweep:
        raise ValueError(f"{path} holds no tau_sweep list (write it with `v2x evaluate --json`)")
    for point in sweep:
        missing = {"threshold", "f1", "overlap_accuracy"} - set(point)
        if missing:
            raise ValueError(f"{path}: a tau_sweep entry lacks {sorted(missing)}")
    keys = ("pairs", "threshold", "checkpoint", "budget", "quantizer", "split")
    return sweep, {"source": str(path), **{k: data.get(k) for k in keys}}


def computed(args) -> tuple[list[dict], dict[str, Any]]:
    from bench.rate_distortion import generated_dataset
    from v2x.over_codec import evaluate_checkpoint

    with contextlib.ExitStack() as stack:
        data = args.data
        if data is None:
            scratch = stack.enter_context(tempfile.TemporaryDirectory())
            data = generated_dataset(scratch, 200 if args.quick else 2000)
        max_pairs = args.max_pairs or (24 if args.quick else 1000)
        result = evaluate_checkpoint(
            str(data), args.checkpoint, args.split, args.budget, args.quantizer, max_pairs
        )
    keys = ("pairs", "threshold", "checkpoint", "budget", "quantizer", "split")
    meta = {"source": str(args.data or "generated"), **{k: result.get(k) for k in keys}}
    return result["tau_sweep"], meta


def best(sweep: list[dict], key: str) -> dict[str, float]:
    """The tau with the highest `key` (the lowest tau on ties)."""
    point = max(sweep, key=lambda p: (p[key] if p[key] is not None else -1, -p["threshold"]))
    return {"threshold": point["threshold"], "value": point[key]}


def plot(sweep: list[dict], summary: dict, path: Path) -> Path:
    from bench.plots import figure, save

    fig, (ax,) = figure(1, 1, width=5.2, height=3.8)
    taus = [p["threshold"] for p in sweep]
    ax.axvspan(*PAPER_BEST, color="grey", alpha=0.15, label="paper's best range")
    for key, label, colour in (
        ("overlap_accuracy", "overlap accuracy", "#1f77b4"),
        ("f1", "F1 (correspondences)", "#d62728"),
    ):
        values = [p[key] for p in sweep]
        ax.plot(taus, values, marker="o", markersize=3.5, color=colour, label=label)
        top = summary[f"best_{key}"]
        ax.plot([top["threshold"]], [top["value"]], marker="*", markersize=12, color=colour)
    if any(p.get("nda") is not None for p in sweep):
        nda = [p.get("nda") for p in sweep]
        ax.plot(taus, nda, ":", color="#2ca02c", linewidth=1.2, label="non-overlap detection")
    if summary.get("model_threshold") is not None:
        tau = summary["model_threshold"]
        ax.axvline(tau, color="black", linestyle="--", linewidth=1, label=f"model's tau {tau:g}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("threshold tau on the match probability")
    ax.set_ylabel("score")
    ax.legend(loc="best")
    ax.set_title(f"Threshold analysis ({summary['pairs']} pairs)", fontsize=10)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="24 pairs of a small dataset")
    parser.add_argument("--metrics", help="a `v2x evaluate --json` file with tau_sweep")
    parser.add_argument("--data", help="dataset directory (default: generate a small one)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    parser.add_argument("--max-pairs", type=int, help="first pairs of the split (default 1000)")
    parser.add_argument("--budget", type=int, help="teammate packet budget in bytes")
    parser.add_argument("--quantizer", help="force a codec quantizer")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    args = parser.parse_args(argv)
    from bench.plots import fmt, print_machine, write_json

    if args.metrics is None:
        import torch

        torch.set_num_threads(args.threads)
        torch.manual_seed(0)
    info = print_machine()
    start = time.time()
    try:
        sweep, meta = from_metrics(args.metrics) if args.metrics else computed(args)
    except (FileNotFoundError, ValueError) as error:
        print(f"tau_figure: error: {error}", file=sys.stderr)
        return 2
    sweep = sorted(sweep, key=lambda p: p["threshold"])
    summary = {
        **meta,
        "model_threshold": meta.get("threshold"),
        "best_f1": best(sweep, "f1"),
        "best_overlap_accuracy": best(sweep, "overlap_accuracy"),
        "paper_best_range": list(PAPER_BEST),
    }
    summary.pop("threshold", None)
    print(f"tau sweep of {meta.get('pairs')} pairs from {meta['source']}")
    print(
        f"{'tau':>6s} {'precision':>9s} {'recall':>7s} {'F1':>6s} {'overlap acc':>11s} {'NDA':>6s}"
    )
    for p in sweep:
        marks = [
            name
            for name, key in (("best F1", "best_f1"), ("best overlap", "best_overlap_accuracy"))
            if summary[key]["threshold"] == p["threshold"]
        ]
        if (
            summary["model_threshold"] is not None
            and abs(p["threshold"] - summary["model_threshold"]) < 1e-9
        ):
            marks.append("model")
        print(
            f"{p['threshold']:6.2f} {fmt(p.get('precision'), '.3f', 9)} "
            f"{fmt(p.get('recall'), '.3f', 7)} {fmt(p['f1'], '.3f', 6)} "
            f"{fmt(p['overlap_accuracy'], '.3f', 11)} {fmt(p.get('nda'), '.3f', 6)}"
            + (f"  <- {', '.join(marks)}" if marks else "")
        )
    inside = [
        PAPER_BEST[0] - 1e-9 <= summary[k]["threshold"] <= PAPER_BEST[1] + 1e-9
        for k in ("best_f1", "best_overlap_accuracy")
    ]
    print(
        f"best F1 {summary['best_f1']['value']:.3f} at tau {summary['best_f1']['threshold']:g}, "
        f"best overlap accuracy {summary['best_overlap_accuracy']['value']:.3f} at tau "
        f"{summary['best_overlap_accuracy']['threshold']:g}; inside the paper's range "
        f"{PAPER_BEST}: F1 {'yes' if inside[0] else 'no'}, overlap {'yes' if inside[1] else 'no'}"
    )
    out = Path(args.out)
    png = plot(sweep, summary, out / "tau_figure.png")
    path = write_json(
        out / "tau_figure.json",
        {"machine": info, **summary, "sweep": sweep, "seconds": time.time() - start},
    )
    print(f"wrote {path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
