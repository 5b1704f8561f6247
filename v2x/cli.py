"""`v2x`: the single front door of nope-v2x."""

from __future__ import annotations

import argparse
import json
import os
import runpy
import sys
from collections.abc import Callable
from pathlib import Path

from v2x.emulate import positive_int
from v2x.emulate import register as register_emulator

# bench/ modules behind `v2x bench NAME`; run by name so no package imports bench/
BENCHMARKS = {
    "dataset": "bench.dataset_speed",
    "floor": "bench.appearance_floor",
    "codec": "bench.codec_bench",
    "fuzz": "bench.fuzz_codec",
    "compare": "bench.compare",
    "emulator": "bench.emulator_bench",
    "netns": "bench.netns_bench",
    "packet-size": "bench.packet_size",
    "ceiling": "bench.ceiling",
    "rate-distortion": "bench.rate_distortion",
    "sweep": "bench.emulation_sweep",
    "inference": "bench.inference",
    "tau": "bench.tau_figure",
    "channel": "bench.channel_bench",
}


# the codec's quantizer names, listed here so `v2x --help` needs no codec import
QUANTIZER_CHOICES = ["float32", "float16", "int8", "int4", "sign", "pca", "pq"]


class CommandError(Exception):
    """An error the user can fix; printed without a traceback, exit status 2."""


def cmd_dataset(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from v2x.pairs import generate
    from v2x.world import DatasetConfig

    config = DatasetConfig.load(args.config) if args.config else DatasetConfig()
    with tqdm(total=args.pairs, unit="pair", desc="dataset", disable=args.quiet) as bar:
        path = generate(
            config,
            args.out,
            args.pairs,
            args.seed,
            workers=args.workers,
            progress=bar.update,
            overwrite=args.overwrite,
        )
    print(f"wrote {args.pairs} pairs to {path}")
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    from nope.dataset import Dataset, read_meta
    from nope.stats import summarize

    meta = read_meta(Path(args.dataset))
    splits = (
        [args.split] if args.split else [s for s in meta["splits"] if meta["splits"][s]["pairs"]]
    )
    report = {split: summarize(Dataset(args.dataset, split)) for split in splits}
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for split, s in report.items():
        o, c = s["objects_per_view"], s["correspondences_per_overlapping_pair"]
        print(
            f"[{split}] {s['pairs']} pairs from {s['towns']} towns, {s['views']} views\n"
            f"  overlap fraction            {s['overlap_fraction']:.3f}\n"
            f"  objects per view            mean {o['mean']:.1f}  p5 {o['p5']:.0f}  "
            f"p95 {o['p95']:.0f}\n"
            f"  true matches per overlap    mean {c['mean']:.1f}  p5 {c['p5']:.0f}  "
            f"p95 {c['p95']:.0f}\n"
            f"  non-covisible objects       {s['non_covisible_fraction']:.3f}\n"
            f"  false-positive nodes        {s['false_positive_fraction']:.3f}\n"
            f"  hard negatives (of non-ov.) {s['hard_negative_fraction']:.3f}"
        )
    return 0


def _model_on_pair(dataset, k: int, checkpoint: str):
    """NOPE's matches [K x 2] and pose estimate [7] (None without overlap) on pair k."""
    import numpy as np
    import torch

    from nope.batch import collate_graphs
    from nope.inference import load_model

    try:
        pair = dataset[k]
        model, _ = load_model(checkpoint)
    except (IndexError, FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    data = collate_graphs([pair.ego], [pair.mate], model.conf.max_nodes)
    with torch.inference_mode():
        out = model.predict(data)
    matches, pose = out["matches"][0], out["pose"][0]
    estimate = pose if bool(out["overlap"][0]) and np.isfinite(pose).all() else None
    truth = {tuple(m) for m in pair.correspondences().tolist()}
    right = sum(tuple(m) in truth for m in matches.tolist())
    line = (
        f"model: {len(matches)} matches ({right} correct of {len(truth)} true), overlap "
        f"{bool(out['overlap'][0])} (truth {pair.overlap}), pose {out['pose_source'][0]}"
    )
    if estimate is not None and pair.overlap:
        error = float(np.linalg.norm(estimate[:3] - pair.relative_pose[:3]))
        line += f", position error {error:.2f} m"
    print(line)
    return matches, estimate


def cmd_show(args: argparse.Namespace) -> int:
    from nope.dataset import Dataset
    from v2x.figures import pair_figure, write_png

    dataset = Dataset(args.dataset, args.split)
    matches = estimate = None
    if args.checkpoint:
        matches, estimate = _model_on_pair(dataset, args.pair, args.checkpoint)
    try:
        image = pair_figure(dataset, args.pair, matches=matches, estimate=estimate)
    except IndexError as error:
        raise CommandError(str(error)) from None
    write_png(args.out, image)
    print(f"wrote {args.out}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from nope.dataset import Dataset
    from nope.train import TrainConfig, export, train, tune_decisions
    from v2x.over_codec import CODEBOOK_KEYS, codebook_extras, codebook_from_state, training_augment

    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        seed=args.seed,
        max_pairs=args.max_pairs,
        threads=args.threads,
        time_limit_s=args.time_limit * 60 if args.time_limit else None,
        model={"dim": args.dim, "head": args.head},
    )
    extras, augment = {}, None
    if not args.no_codec:  # training noise uses the PCA one; both ship with the model
        extras = codebook_extras(Dataset(args.data, "train"))
        augment = training_augment(codebook_from_state(extras[CODEBOOK_KEYS["pca"]]))
    try:
        state = train(args.data, args.out, config, augment=augment, extras=extras)
    except (FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    state.update(extras)  # a finished run resumed only to export has its old entries
    print(f"checkpoint: {args.out} (epoch log: {args.out}.log.jsonl)")
    if args.export:
        best = tune_decisions(state, args.data, config)
        size = export(state, args.export)
        tau, geo, ver = best["tau"], best["geomatch"], best["verifier"]
        print(
            f"exported {args.export} ({size / 1e6:.1f} MB); chosen on held-out training towns: "
            f"tau {tau['threshold']} (F1 {tau['f1']:.3f}), geometric matcher min_score "
            f"{geo['min_score']}, candidates_per_node {geo['candidates_per_node']}, "
            f"min_inliers {geo['min_inliers']}, min_covisible_share "
            f"{geo['min_covisible_share']} (F1 {geo['f1']:.3f}, overlap accuracy "
            f"{geo['overlap_accuracy']:.3f}); with the verifier fitted in its place, accepting "
            f"at P >= {ver['accept_probability']}: F1 {ver['f1']:.3f}, overlap accuracy "
            f"{ver['overlap_accuracy']:.3f}"
        )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from nope.evaluate import HEADLINE_METRICS
    from v2x.over_codec import evaluate_checkpoint

    try:
        result = evaluate_checkpoint(
            args.data, args.checkpoint, args.split, args.budget, args.quantizer, args.max_pairs
        )
    except (FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    keys = ("pairs", *HEADLINE_METRICS, "packet_bytes_mean", "pairs_per_s")
    for key in keys:
        print(
            f"  {key:22s} {result[key]:.4g}"
            if isinstance(result[key], float)
            else f"  {key:22s} {result[key]}"
        )
    for source in ("geometric", "learned"):
        r = result[source]
        print(
            f"  {source + ' pose':22s} rate {r['pose_rate']:.3f}  pe median "
            f"{r['pe_median_m']:.2f} m  re median {r['re_median_deg']:.2f} deg"
        )
    print(f"wrote {out}")
    return 0


def bench_argv(args: argparse.Namespace) -> list[str]:
    """The benchmark's own argv. Everything after NAME reaches it (argparse.REMAINDER) but
    "--" separators (benchmarks take no positional arguments); a later --out there overrides
    the one given before NAME, since argparse keeps the last."""
    extra = [arg for arg in args.extra if arg != "--"]
    return ["--out", args.out] + (["--quick"] if args.quick else []) + extra


def cmd_bench(args: argparse.Namespace) -> int:
    module = BENCHMARKS[args.name]
    argv = bench_argv(args)
    saved = sys.argv
    sys.argv = [module] + argv
    try:
        runpy.run_module(module, run_name="__main__")
    except SystemExit as done:
        return int(done.code or 0)
    finally:
        sys.argv = saved
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="v2x", description="Bandwidth-constrained V2X emulator with NOPE pose estimation."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("dataset", help="generate a dataset of observation pairs")
    p.add_argument("--out", required=True, help="new directory to write")
    p.add_argument(
        "--pairs", type=positive_int, required=True, help="number of pairs (train + test)"
    )
    p.add_argument("--seed", type=int, default=0, help="dataset seed (towns derive from it)")
    p.add_argument("--config", help="JSON file overriding the default world and sampling")
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes building towns (default: all cores)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT if it holds a dataset (only once the new one is complete)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=cmd_dataset)

    p = sub.add_parser("stats", help="summarize a dataset")
    p.add_argument("dataset", help="dataset directory")
    p.add_argument("--split", choices=["train", "test"], help="one split only")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=cmd_stats)

    p = sub.add_parser("show", help="draw one pair: both views, matches, bird's-eye view")
    p.add_argument("dataset", help="dataset directory")
    p.add_argument("--pair", type=int, default=0, help="pair index within the split")
    p.add_argument("--split", choices=["train", "test"], default="test")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument(
        "--checkpoint", help="draw this model's matches and pose estimate (default: the truth)"
    )
    p.set_defaults(run=cmd_show)

    p = sub.add_parser("train", help="train NOPE on a dataset's train split (resumable)")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="checkpoint file; resumes if it exists")
    p.add_argument("--epochs", type=positive_int, default=12)
    p.add_argument("--batch-size", type=positive_int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dim", type=positive_int, default=128, help="embedding width d")
    p.add_argument(
        "--head",
        choices=["dustbin", "sigmoid"],
        default="dustbin",
        help="assignment head: dual softmax with a dustbin, or independent sigmoids",
    )
    p.add_argument("--max-pairs", type=positive_int, help="train on the first pairs only")
    p.add_argument("--time-limit", type=float, help="minutes; stop after the epoch past it")
    p.add_argument("--threads", type=positive_int, help="torch threads")
    p.add_argument(
        "--export",
        help="also write a small inference checkpoint here, with tau "
        "tuned on held-out training towns (nope/assets/nope-default.pt ships)",
    )
    p.add_argument(
        "--no-codec",
        action="store_true",
        help="train on clean graphs (no quantization noise in the loop)",
    )
    p.set_defaults(run=cmd_train)

    p = sub.add_parser("evaluate", help="score a model on a dataset, packets through the codec")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped model)")
    p.add_argument("--split", choices=["train", "test"], default="test")
    p.add_argument(
        "--quantizer",
        choices=QUANTIZER_CHOICES,
        help="force a quantizer (default: the best that fits the budget)",
    )
    p.add_argument("--budget", type=positive_int, help="bytes per teammate packet")
    p.add_argument("--max-pairs", type=positive_int, help="evaluate the first pairs only")
    p.add_argument("--json", required=True, help="metrics file to write (with the tau sweep)")
    p.set_defaults(run=cmd_evaluate)

    register_emulator(sub)  # `emulate` and `router`

    p = sub.add_parser("bench", help="run a benchmark from bench/")
    p.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    p.add_argument("--out", default="out/bench", help="directory for JSON and plots")
    p.add_argument("--quick", action="store_true", help="small size, for smoke tests")
    p.add_argument("extra", nargs=argparse.REMAINDER, help="passed on to the benchmark")
    p.set_defaults(run=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from nope.dataset import DatasetError
    from v2x.world import ConfigError

    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return run(args)
    except (CommandError, ConfigError, DatasetError) as error:
        print(f"v2x {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"v2x {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
