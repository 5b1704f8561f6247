"""Tracking bench: the single-frame and the tracked method on the same tracks, over time.

    python -m bench.tracking --data DIR --out DIR [--tracks N] [--checkpoint CKPT]
                             [--budget B] [--panels 4] [--figure-tracks 3,17,...] [--quick]

Every test track of a dataset of tracks (`v2x dataset --sequences`) goes through exactly
what `v2x evaluate --sequences` does (v2x.track_evaluation.evaluate_tracks): the
teammate's graph and odometry cross the codec, NOPE decides on each frame (the
single-frame method) and nope.tracking.decisions.TrackedEgo decides with the track's
memory (the tracked method). The bench writes:

- tracking.json: both methods' metrics (nope.sequence_metrics, the same figures as
  `v2x evaluate --sequences`), the position error of both at every frame of the tracks
  drawn, and the tracked method's update time per teammate per frame: TrackedEgo.decide
  (the matcher's fix and its covariance, prior-guided matching, the tracker's predict,
  receive and frame), timed around the call; NOPE's network and matcher run before it
  and are not in it. Target: at most 1 ms.
- tracking.png: the position error over time of a few tracks (`--panels`), both methods,
  with the frames whose views truly overlap shaded, and a table of the headline figures.

The tracks drawn are, unless `--figure-tracks` names them, evenly spaced over the tracks
that cross overlap and non-overlap (20 to 80 % of the frames overlap) and on which both
methods give a pose at least once. Without --data, a small dataset of tracks of the
default world is generated into a temporary directory (seed 5; --quick: 8 tracks of 40
steps, 4 of them test tracks; otherwise 40 tracks of 100 steps).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.plots import fmt, print_machine, pyplot, write_json

TARGET_MS = 1.0  # the target for the tracker's update, per teammate per frame
FIGURE_PX = (1200, 1000)
DPI = 100
BARS = {  # the targets on held-out towns, for the table
    "overlap_accuracy": ">= 0.95",
    "nda": ">= 0.97",
    "pose_availability": ">= 0.95",
    "pe_median_m": "<= 0.5",
    "re_median_deg": "<= 0.5",
    "false_track_rate": "<= 0.01",
    "time_to_first_fix_s": "",
}
FORMATS = {"pe_median_m": ".2f", "re_median_deg": ".2f", "time_to_first_fix_s": ".1f"}
LABELS = {
    "overlap_accuracy": "overlap accuracy",
    "nda": "NDA (non-overlap detection)",
    "pose_availability": "pose availability after the first fix",
    "pe_median_m": "PE median (m)",
    "re_median_deg": "RE median (deg)",
    "false_track_rate": "false-track rate (confident, > 5 m off)",
    "time_to_first_fix_s": "time to first fix (s)",
}


def generated_tracks(scratch: str | Path, quick: bool, seed: int = 5) -> Path:
    """A small dataset of tracks of the default world, half of them test tracks."""
    from v2x.sequences import SequenceConfig, generate_tracks
    from v2x.world import DatasetConfig

    config = DatasetConfig()
    config.sampling.test_fraction = 0.5
    tracks, steps = (8, 40) if quick else (40, 100)
    sequences = SequenceConfig(tracks_per_town=4 if quick else 10, track_steps=steps)
    path = generate_tracks(config, sequences, Path(scratch) / "tracks", tracks, seed, workers=1)
    print(f"generated {tracks} tracks of {steps} steps (seed {seed}, default world) in {path}")
    return path


def series(run: Any) -> dict[str, Any]:
    """One track's per-frame record: truth overlap, both methods' position errors."""
    from nope.sequence_metrics import pose_errors

    single, tracked = [], []
    for s in run.steps:
        single.append(pose_errors(s.single_pose, s.pair.relative_pose)[0])
        tracked.append(pose_errors(s.decision.pose, s.pair.relative_pose)[0])
    return {
        "track": run.index,
        "ego_vehicle": run.track.ego_vehicle,
        "mate_vehicle": run.track.mate_vehicle,
        "seconds": [round(s.seconds, 3) for s in run.steps],
        "overlap_true": [bool(s.pair.overlap) for s in run.steps],
        "single_frame_pe_m": single,
        "tracked_pe_m": tracked,
        "tracked_confident": [bool(s.decision.confident) for s in run.steps],
    }


def pick_tracks(records: list[dict[str, Any]], count: int) -> list[int]:
    """Indices into `records` of the tracks to draw: evenly spaced over those that cross
    overlap and non-overlap and where both methods give a pose, then any others."""

    def good(r: dict[str, Any]) -> bool:
        share = float(np.mean(r["overlap_true"]))
        posed = [any(v is not None for v in r[k]) for k in ("single_frame_pe_m", "tracked_pe_m")]
        return 0.2 <= share <= 0.8 and all(posed)

    candidates = [k for k, r in enumerate(records) if good(r)]
    picked = []
    if candidates:
        spots = np.linspace(0, len(candidates) - 1, min(count, len(candidates)))
        picked = [candidates[int(round(x))] for x in spots]
    picked += [k for k in range(len(records)) if k not in picked][: count - len(picked)]
    return sorted(picked)


def summary_ms(seconds: list[float]) -> dict[str, Any]:
    ms = np.asarray(seconds, dtype=np.float64) * 1e3
    return {
        "frames": int(ms.size),
        "mean_ms": float(ms.mean()),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def plot(result: dict[str, Any], shown: list[dict[str, Any]], path: Path) -> Path:
    """Position error over time of the tracks shown, and the table of headline figures."""
    from matplotlib.gridspec import GridSpec

    from v2x.track_timeline import pe_legend_handles, pe_over_time

    plt = pyplot()
    fig = plt.figure(figsize=(FIGURE_PX[0] / DPI, FIGURE_PX[1] / DPI))
    rows = (len(shown) + 1) // 2 or 1
    grid = GridSpec(rows + 1, 2, figure=fig, height_ratios=[1.0] * rows + [0.95])
    values = [v for r in shown for k in ("single_frame_pe_m", "tracked_pe_m") for v in r[k] if v]
    ylim = (min(0.05, min(values) / 1.5), max(5.0, max(values) * 1.5)) if values else None
    for k, record in enumerate(shown):
        axes = fig.add_subplot(grid[k // 2, k % 2])
        nan = lambda xs: [np.nan if v is None else v for v in xs]  # noqa: E731
        pe_over_time(
            axes,
            np.array(record["seconds"]),
            np.array(record["overlap_true"]),
            np.array(nan(record["single_frame_pe_m"])),
            np.array(nan(record["tracked_pe_m"])),
            fontsize=10,
            ylim=ylim,
        )
        share = float(np.mean(record["overlap_true"]))
        axes.set_title(
            f"track {record['track']} (vehicles {record['ego_vehicle']} and "
            f"{record['mate_vehicle']}): views overlap in {share:.0%} of the frames",
            loc="left",
            fontsize=11,
        )
    table_axes = fig.add_subplot(grid[rows, :])
    table_axes.set_axis_off()
    single, tracked = result["single_frame"], result["tracked"]
    cells = [
        [LABELS[key], *(fmt(m[key], FORMATS.get(key, ".3f")) for m in (single, tracked)), BARS[key]]
        for key in LABELS
    ]
    update = result["update_ms"]
    cells.append(
        [
            "tracker update per teammate per frame (ms)",
            "",
            f"median {update['median_ms']:.2f}, p95 {update['p95_ms']:.2f}",
            f"<= {TARGET_MS:g}",
        ]
    )
    table = table_axes.table(
        cellText=cells,
        colLabels=["", "single frame", "tracked", "target"],
        colWidths=[0.44, 0.16, 0.24, 0.16],
        bbox=(0.0, 0.0, 1.0, 0.95),
        cellLoc="center",
    )
    table.auto_set_font_size(False)
    table.set_fontsize(10)
    for (row, col), cell in table.get_celld().items():
        cell.set_edgecolor("#C0C0C0")
        if row == 0:
            cell.set_text_props(fontweight="bold")
        if col == 0:
            cell.set_text_props(ha="left")
            cell.PAD = 0.02
    table_axes.set_title(
        f"all {single['tracks']} {result['split']} tracks, {single['frames']:,} frames",
        loc="left",
        fontsize=11,
        fontweight="bold",
    )
    fig.suptitle(
        "Position error over time: single-frame NOPE against the tracked method",
        fontsize=13,
        fontweight="bold",
        x=0.01,
        ha="left",
    )
    fig.legend(
        handles=pe_legend_handles(),
        loc="upper right",
        ncol=4,
        fontsize=9,
        bbox_to_anchor=(0.995, 0.965),
    )
    fig.tight_layout(rect=(0, 0, 1, 0.94))  # not save(): its tight_layout drops the top band
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="dataset of tracks (default: generate a small one)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--tracks", type=int, help="the first N tracks (default: all)")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    parser.add_argument("--budget", type=int, help="bytes per teammate packet (default: none)")
    parser.add_argument("--panels", type=int, default=4, help="tracks drawn (default 4)")
    parser.add_argument("--figure-tracks", help="comma-separated track indices to draw")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--quick", action="store_true", help="a tiny generated dataset")
    args = parser.parse_args(argv)

    import torch

    from v2x.track_evaluation import evaluate_tracks

    torch.set_num_threads(args.threads)
    info = print_machine()
    started = time.time()
    records: list[dict[str, Any]] = []
    decide_s: list[float] = []
    odometry_s: list[float] = []
    network_s = [0.0]

    def on_track(run: Any) -> None:
        records.append(series(run))
        decide_s.extend(s.decide_s for s in run.steps)
        odometry_s.extend(s.ego_odometry_s for s in run.steps)
        network_s[0] += run.network_s

    with contextlib.ExitStack() as stack:
        data = args.data
        if data is None:
            scratch = stack.enter_context(tempfile.TemporaryDirectory())
            data = generated_tracks(scratch, args.quick)
        max_tracks = args.tracks if args.tracks is not None else (4 if args.quick else None)
        try:
            metrics = evaluate_tracks(
                str(data), args.checkpoint, args.split, args.budget, max_tracks, on_track=on_track
            )
        except (FileNotFoundError, ValueError) as error:  # DatasetError is a ValueError
            print(f"tracking: error: {error}", file=sys.stderr)
            return 2
    frames = len(decide_s)
    update = summary_ms(decide_s)
    update.update(
        target_ms=TARGET_MS,
        median_within_target=update["median_ms"] <= TARGET_MS,
        p95_within_target=update["p95_ms"] <= TARGET_MS,
        ego_odometry_median_ms=float(np.median(odometry_s) * 1e3),
        teammates_per_frame=1,
    )
    if args.figure_tracks:
        wanted = [int(k) for k in args.figure_tracks.split(",")]
        chosen = [k for k, r in enumerate(records) if r["track"] in wanted]
    else:
        chosen = pick_tracks(records, args.panels)
    result = {
        "machine": info,
        "data": str(args.data or "generated"),
        "split": args.split,
        "checkpoint": str(args.checkpoint or "shipped default"),
        "budget": args.budget,
        **metrics,
        "update_ms": update,
        "network_ms_per_frame": network_s[0] / frames * 1e3,
        "figure_tracks": [records[k]["track"] for k in chosen],
        "pe_over_time": [records[k] for k in chosen],
        "seconds": time.time() - started,
    }
    print(
        f"{metrics['single_frame']['tracks']} {args.split} tracks, {frames} frames of {data}, "
        f"checkpoint {result['checkpoint']}, budget {args.budget or 'none'}"
    )
    print(f"  {'':40s} {'single frame':>12s} {'tracked':>12s}")
    for key, label in LABELS.items():
        row = [fmt(metrics[m][key], ".4g") for m in ("single_frame", "tracked")]
        print(f"  {label:40s} {row[0]:>12s} {row[1]:>12s}")
    verdict = "within" if update["p95_within_target"] else "ABOVE"
    print(
        f"tracker update per teammate per frame (TrackedEgo.decide, {frames} frames): median "
        f"{update['median_ms']:.3f} ms, p95 {update['p95_ms']:.3f} ms, max "
        f"{update['max_ms']:.2f} ms: p95 {verdict} the {TARGET_MS:g} ms target; NOPE "
        f"{result['network_ms_per_frame']:.2f} ms per frame before it"
    )
    out = Path(args.out)
    png = plot(result, result["pe_over_time"], out / "tracking.png")
    result["seconds"] = time.time() - started
    path = write_json(out / "tracking.json", result)
    print(f"wrote {path} and {png} ({result['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
