"""What each `v2x` subcommand does; v2x.cli holds their flags and the front door.

Each command checks its output paths before it starts working (v2x.outputs) and raises
CommandError, with one line the user can act on, for input it cannot use.
"""

from __future__ import annotations

import argparse
import json
import runpy
import sys
from pathlib import Path

from v2x.outputs import OutputError, check_directory, check_file, fallback_path, write_text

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
    "tracking-ceiling": "bench.tracking_ceiling",
    "rate-distortion": "bench.rate_distortion",
    "sweep": "bench.emulation_sweep",
    "inference": "bench.inference",
    "tau": "bench.tau_figure",
    "channel": "bench.channel_bench",
    "tracking": "bench.tracking",
    "security": "bench.security",
    "multihost": "bench.multihost",
    "sumo": "bench.sumo_worlds",
    "team": "bench.team",
    "robustness": "bench.robustness",
}


class CommandError(Exception):
    """An error the user can fix; printed without a traceback, exit status 2."""


def warn(command: str, message: str) -> None:
    """A one-line warning for something the user may not have meant; the command goes on."""
    print(f"v2x {command}: warning: {message}", file=sys.stderr, flush=True)


def world_backend(world: str) -> str:
    """`--world` checked and made canonical (v2x.world.sumo_scenario.canonical)."""
    from v2x.world.sumo_scenario import ScenarioError, canonical

    try:
        backend = canonical(world)
        if backend != "builtin":
            import libsumo  # noqa: F401  (a clear error now, not in every worker later)
    except ScenarioError as error:
        raise CommandError(str(error)) from None
    except ImportError:
        raise CommandError(
            f"--world {world}: SUMO worlds need libsumo and eclipse-sumo (pip install "
            "'nope-v2x[sumo]')"
        ) from None
    return backend


def cmd_scenarios(args: argparse.Namespace) -> int:
    from v2x.world.sumo_scenarios import generate_all

    out = Path(args.out)
    check_directory(out, f"--out {out}")
    try:
        written = generate_all(out)
    except RuntimeError as error:  # a SUMO tool failed
        raise CommandError(str(error)) from None
    for path in written:
        print(f"wrote {path}")
    return 0


def cmd_dataset(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from v2x.pairs import generate
    from v2x.world import DatasetConfig

    if args.sequences != (args.tracks is not None) or args.sequences == (args.pairs is not None):
        raise CommandError("give either --pairs N, or --sequences with --tracks N")
    if args.track_steps is not None and not args.sequences:
        raise CommandError("--track-steps needs --sequences")
    config = DatasetConfig.load(args.config) if args.config else DatasetConfig()
    if args.world:
        config.world.backend = world_backend(args.world)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a directory")
    check_directory(out.parent, f"--out {out}")
    if args.sequences:
        return _dataset_of_tracks(args, config)
    try:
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
    except (RuntimeError, ValueError) as error:  # a world too sparse or too full, a bad setting
        raise CommandError(str(error)) from None
    print(f"wrote {args.pairs} pairs to {path}")
    return 0


def _dataset_of_tracks(args: argparse.Namespace, config) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from v2x.sequences import SequenceConfig, generate_tracks

    sequences = SequenceConfig()
    if args.track_steps is not None:
        sequences = replace(sequences, track_steps=args.track_steps)
    try:
        with tqdm(total=args.tracks, unit="track", desc="dataset", disable=args.quiet) as bar:
            path = generate_tracks(
                config,
                sequences,
                args.out,
                args.tracks,
                args.seed,
                workers=args.workers,
                progress=bar.update,
                overwrite=args.overwrite,
            )
    except (RuntimeError, ValueError) as error:  # a world too sparse, a bad setting
        raise CommandError(str(error)) from None
    print(f"wrote {args.tracks} tracks of {sequences.track_steps} steps to {path}")
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    from nope.dataset import Dataset, read_meta
    from nope.stats import summarize

    meta = read_meta(Path(args.dataset))
    splits = (
        [args.split] if args.split else [s for s in meta["splits"] if meta["splits"][s]["pairs"]]
    )
    report = {split: summarize(Dataset(args.dataset, split)) for split in splits}
    world = meta.get("config", {}).get("world", {}).get("backend", "builtin")
    if args.json:
        print(json.dumps({"world": world, **report}, indent=2))
        return 0
    print(f"world: {world}")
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
    from nope.checkpoint import load_model
    from nope.predict import predict

    try:
        pair = dataset[k]
        model, _ = load_model(checkpoint)
    except (IndexError, FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    data = collate_graphs([pair.ego], [pair.mate], model.conf.max_nodes)
    with torch.inference_mode():  # eager: for one pair, tracing (model.compile()) costs more
        (out,) = predict(model, data)
    matches = out.matches
    estimate = out.pose if out.overlap and np.isfinite(out.pose).all() else None
    truth = {tuple(m) for m in pair.correspondences().tolist()}
    right = sum(tuple(m) in truth for m in matches.tolist())
    line = (
        f"model: {len(matches)} matches ({right} correct of {len(truth)} true), overlap "
        f"{out.overlap} (truth {pair.overlap}), pose {out.pose_source}"
    )
    if estimate is not None and pair.overlap:
        error = float(np.linalg.norm(estimate[:3] - pair.relative_pose[:3]))
        line += f", position error {error:.2f} m"
    print(line)
    return matches, estimate, out.overlap


def _track_image(dataset, k: int, checkpoint: str | None):
    """The track figure of track k (v2x.track_figure), and its result as one line."""
    from v2x.track_figure import load_track_scene, track_figure

    try:
        scene = load_track_scene(dataset, k, checkpoint)
    except (IndexError, FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    single, tracked = scene.metrics["single_frame"], scene.metrics["tracked"]
    cells = [
        f"{m['pose_availability']:.2f}" if m["pose_availability"] is not None else "-"
        for m in (single, tracked)
    ]
    print(
        f"track {k}: {len(scene.seconds)} frames, views overlap in {scene.overlap.mean():.0%}; "
        f"pose availability single frame {cells[0]}, tracked {cells[1]}"
    )
    return track_figure(scene)


def _show_team(args: argparse.Namespace) -> int:
    """`v2x show EVENTS.jsonl --team [--step S]`: one team frame (v2x.team_figure)."""
    from v2x.team_figure import TeamLogError, pick, team_events, team_figure

    check_file(args.out, f"--out {args.out}", (".png",))
    try:
        event = pick(team_events(args.dataset), args.step)
    except TeamLogError as error:
        raise CommandError(str(error)) from None
    written = team_figure(event, args.out)
    posed = sum(t.get("pose") is not None for t in event["teammates"])
    print(
        f"team frame at step {event['step']}: {posed} of {len(event['teammates'])} teammates "
        f"posed; wrote {written}"
    )
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from nope.dataset import Dataset
    from v2x.figures import SUPPORTED_EXTENSIONS, pair_figure, write_png

    if args.team:
        return _show_team(args)
    check_file(args.out, f"--out {args.out}", SUPPORTED_EXTENSIONS)
    dataset = Dataset(args.dataset, args.split)
    if args.track is not None:
        image = _track_image(dataset, args.track, args.checkpoint)
    else:
        matches = estimate = overlap = None
        if args.checkpoint:
            matches, estimate, overlap = _model_on_pair(dataset, args.pair, args.checkpoint)
        try:
            image = pair_figure(
                dataset, args.pair, matches=matches, estimate=estimate, model_overlap=overlap
            )
        except IndexError as error:
            raise CommandError(str(error)) from None
    written = Path(args.out)
    try:
        write_png(written, image)
    except OSError as error:  # checked at the start; the disk may have filled up since
        written = fallback_path(written)
        write_png(written, image)
        warn("show", f"could not write {args.out} ({error}); wrote {written} instead")
    print(f"wrote {written}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from nope.checkpoint import export
    from nope.dataset import Dataset
    from nope.model import NOPE
    from nope.train import TrainConfig, train, tune_decisions
    from v2x.over_codec import CODEBOOK_KEYS, codebook_extras, codebook_from_state, training_augment

    # The flags left out take nope's defaults (TrainConfig, NOPE.default_conf), read here
    # rather than in build_parser so that every other command starts without torch.
    config = TrainConfig(
        epochs=args.epochs or TrainConfig.epochs,
        batch_size=args.batch_size or TrainConfig.batch_size,
        seed=args.seed,
        max_pairs=args.max_pairs,
        threads=args.threads,
        time_limit_s=args.time_limit * 60 if args.time_limit else None,
        model={
            "dim": args.dim or NOPE.default_conf["dim"],
            "head": args.head or NOPE.default_conf["head"],
        },
    )
    check_file(args.out, f"--out {args.out}")
    check_file(f"{args.out}.log.jsonl", f"--out {args.out}")
    if args.export:
        check_file(args.export, f"--export {args.export}")
    extras, augment = {}, None
    if not args.no_codec:  # training noise uses the PCA one; both ship with the model
        train_split = Dataset(args.data, "train")
        try:
            extras = codebook_extras(train_split)
        except ValueError as error:
            raise CommandError(
                f"{args.data}: cannot fit the codec's codebooks on its {len(train_split)} "
                f"training pairs ({error}); generate more pairs or pass --no-codec"
            ) from None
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
    from nope.dataset import read_meta
    from nope.evaluate import HEADLINE_METRICS
    from v2x.over_codec import evaluate_checkpoint

    out = check_file(args.json, f"--json {args.json}")
    if not read_meta(Path(args.data))["splits"].get(args.split, {}).get("pairs"):
        raise CommandError(f"{args.data} has no {args.split} pairs to evaluate")
    if args.budget is not None:
        import codec
        from nope.dataset import Dataset

        smallest = codec.smallest_packet_size(Dataset(args.data, args.split).feature_dim)
        if args.budget < smallest:
            raise CommandError(
                f"--budget {args.budget} is below the smallest packet ({smallest} bytes)"
            )
    if args.sequences:
        return _evaluate_tracks(args, out)
    if args.decisions is not None:
        raise CommandError("--decisions needs --sequences")
    try:
        result = evaluate_checkpoint(
            args.data, args.checkpoint, args.split, args.budget, args.quantizer, args.max_pairs
        )
    except (FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    written = write_text(out, json.dumps(result, indent=2))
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
    print(f"wrote {written}")
    return 0


def tracked_decisions(text: str | None):
    """`--decisions JSON` as nope.tracking.TrackedDecisions, or a CommandError naming the
    problem."""
    from dataclasses import fields

    from nope.tracking.decisions import TrackedDecisions

    if text is None:
        return TrackedDecisions()
    try:
        settings = json.loads(text)
    except json.JSONDecodeError as error:
        raise CommandError(f"--decisions is not JSON: {error.msg}") from None
    if not isinstance(settings, dict):
        raise CommandError("--decisions must be a JSON object of settings")
    known = {f.name for f in fields(TrackedDecisions)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise CommandError(
            f"--decisions: unknown setting {unknown[0]!r} (known: {', '.join(sorted(known))})"
        )
    try:
        return TrackedDecisions(**settings)
    except ValueError as error:
        raise CommandError(f"--decisions: {error}") from None


def _evaluate_tracks(args: argparse.Namespace, out: Path) -> int:
    from tqdm import tqdm

    from nope.sequence_metrics import KEYS
    from v2x.track_evaluation import evaluate_tracks

    if args.quantizer or args.max_pairs:
        raise CommandError("--quantizer and --max-pairs do not apply with --sequences")
    decisions = tracked_decisions(args.decisions)
    try:
        with tqdm(unit="track", desc="evaluate", total=args.max_tracks) as bar:
            result = evaluate_tracks(
                args.data,
                args.checkpoint,
                args.split,
                args.budget,
                args.max_tracks,
                decisions=decisions,
                progress=bar.update,
            )
    except (FileNotFoundError, ValueError) as error:
        raise CommandError(str(error)) from None
    written = write_text(out, json.dumps(result, indent=2))
    print(f"  {'':22s} {'single frame':>12s} {'tracked':>12s}")
    for key in KEYS:
        row = [result[method][key] for method in ("single_frame", "tracked")]
        cells = ["-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v) for v in row]
        print(f"  {key:22s} {cells[0]:>12s} {cells[1]:>12s}")
    print(f"wrote {written}")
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
    out = argv[len(argv) - 1 - argv[::-1].index("--out") + 1]  # the last --out wins
    check_directory(out, f"--out {out}")
    saved = sys.argv
    sys.argv = [module] + argv
    try:
        runpy.run_module(module, run_name="__main__")
    except SystemExit as done:
        return int(done.code or 0)
    finally:
        sys.argv = saved
    return 0
