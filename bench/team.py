"""Team bench: the ego's own tracks (pairwise) against the team's pose graph (team).

    python -m bench.team --out DIR [--vehicles 8 16] [--scenes 3] [--steps 300]
                         [--seed 7100] [--compute-vehicles 8 16 32] [--quick]

For each team size, `--scenes` towns of the built-in world, fresh seeds from `--seed` on
(never a town of the shipped model's training data), give `--steps` steps (10 Hz) of
connected vehicles 0 .. N-1, the ego vehicle 0 (v2x.team_scenes). Both methods run on the
same scenes in one pass (v2x.team_evaluation): the teammates' graphs and odometry cross
the codec at the channel's budget for N senders, NOPE decides the ego's pair with every
teammate and the teammate pairs the schedule chooses, in one batch per frame, and
nope.team.TeamEgo decides. The bench writes:

- team.json: per team size, `pairwise` and `team` with the same keys
  (nope.team.metrics: pose_availability, false_pose_rate, PE and RE medians, the shares of
  poses direct and through others, and availability per teammate); the cycle check's
  counts (edges, wrong edges, the share of wrong ones it removed, right ones it removed);
  and the ego's compute per frame: NOPE on the frame's batch, the ego's own tracks, and the
  team layer (schedule, teammate tracks, cycle check and pose graph), also at
  `--compute-vehicles` sizes on a shorter scene;
- team.png: availability and false-pose rate of both methods per team size, availability
  per teammate, and the compute per frame against N with the 100 ms frame period.

`--quick`: one scene of 40 steps at 8 vehicles, compute at 8 only.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.plots import fmt, print_machine, pyplot, write_json

FRAME_MS = 100.0  # the world's 10 Hz
WARMUP_STEPS = 20
COMPUTE_STEPS = 60  # steps of the compute-only scenes
METHODS = ("pairwise", "team")
COLOURS = {"pairwise": "#1f77b4", "team": "#ff7f0e"}
PARTS = {
    "network_s": "NOPE (network and matcher)",
    "pairwise_s": "ego's own tracks",
    "team_s": "team layer",
}
PART_COLOURS = {"network_s": "#7f7f7f", "pairwise_s": "#1f77b4", "team_s": "#ff7f0e"}


def world_for(vehicles: int):
    from v2x.world import WorldConfig

    config = WorldConfig()
    if vehicles > config.connected_vehicles:
        config = dataclasses.replace(config, connected_vehicles=vehicles)
    return config


def compute(runs: list) -> dict[str, Any]:
    """Milliseconds per frame of each part, mean and p95, and pairs NOPE decided."""
    out: dict[str, Any] = {}
    for part in PARTS:
        values = 1000 * np.concatenate([getattr(r, part) for r in runs])
        out[part.replace("_s", "_ms")] = {
            "mean": float(values.mean()),
            "p95": float(np.percentile(values, 95)),
        }
    total = 1000 * np.sum([np.concatenate([getattr(r, p) for r in runs]) for p in PARTS], 0)
    out["total_ms"] = {"mean": float(total.mean()), "p95": float(np.percentile(total, 95))}
    out["pairs_per_frame"] = float(np.mean(np.concatenate([r.pairs_per_frame for r in runs])))
    return out


def cycle_counts(runs: list) -> dict[str, Any]:
    edges = sum(r.edges for r in runs)
    wrong = sum(r.wrong_edges for r in runs)
    caught = sum(r.wrong_caught for r in runs)
    return {
        "edge_frames": edges,
        "wrong_edge_frames": wrong,
        "wrong_caught": caught,
        "wrong_caught_share": caught / wrong if wrong else None,
        "right_removed": sum(r.right_removed for r in runs),
        "loops": sum(r.loops for r in runs),
        "inconsistent_loops": sum(r.inconsistent_loops for r in runs),
    }


def run_size(model, book, vehicles: int, seeds: list[int], steps: int, conf) -> dict[str, Any]:
    from nope.team.metrics import team_metrics
    from v2x.team_evaluation import run_scene
    from v2x.team_scenes import simulate_scene

    runs, frames = [], {m: [] for m in METHODS}
    for index, seed in enumerate(seeds):
        began = time.perf_counter()
        scene = simulate_scene(world_for(vehicles), seed, vehicles, steps, WARMUP_STEPS, book)
        run = run_scene(model, scene, index, conf)
        runs.append(run)
        for method in METHODS:
            frames[method].extend(getattr(run, method))
        print(
            f"  {vehicles} vehicles, seed {seed}: {time.perf_counter() - began:.0f} s", flush=True
        )
    out = {m: team_metrics(frames[m]) for m in METHODS}
    out["cycle_check"] = cycle_counts(runs)
    out["compute"] = compute(runs)
    out["seeds"] = seeds
    out["budget_bytes"] = scene.budget
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    plt = pyplot()
    sizes = sorted(result["sizes"], key=int)
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    avail, false, per, cost = axes.ravel()
    width = 0.38
    x = np.arange(len(sizes))
    labels = [f"{s} vehicles" for s in sizes]
    panels = (
        (avail, "pose_availability", "pose availability (within 2 m, 5 deg)", 0.90, 1.15),
        (false, "false_pose_rate", "false-pose rate (poses more than 5 m off)", 0.005, None),
    )
    for ax, key, title, bar, top in panels:
        for k, method in enumerate(METHODS):
            values = [result["sizes"][s][method][key] or 0.0 for s in sizes]
            xs = x + (k - 0.5) * width
            ax.bar(xs, values, width, color=COLOURS[method], label=method)
            for xi, v in zip(xs, values):
                ax.annotate(
                    f"{v:.3f}",
                    (xi, v),
                    ha="center",
                    va="bottom",
                    fontsize=9,
                    xytext=(0, 2),
                    textcoords="offset points",
                )
        ax.axhline(bar, color="black", linestyle=":", label=f"target {bar:g}")
        ax.set_xticks(x, labels)
        ax.set_title(title)
        ax.set_ylim(0, top if top else max(ax.get_ylim()[1] * 1.15, bar * 3))
        ax.legend(loc="upper right", ncol=3, fontsize=9)
    for k, method in enumerate(METHODS):
        for i, s in enumerate(sizes):
            values = sorted(result["sizes"][s][method]["per_teammate"].values())
            spread = np.linspace(-0.12, 0.12, max(len(values), 1))[: len(values)]
            per.scatter(
                i + (k - 0.5) * width + spread,
                values,
                color=COLOURS[method],
                s=16,
                label=method if i == 0 else None,
            )
    per.set_xticks(x, labels)
    per.set_ylim(-0.05, 1.2)
    per.set_ylabel("share of its joined frames with a good pose")
    per.set_title("availability per teammate (one dot each)")
    per.legend(loc="upper right", ncol=2, fontsize=9)
    compute_sizes = sorted(result["compute"], key=int)
    bottom = np.zeros(len(compute_sizes))
    cx = np.arange(len(compute_sizes))
    for part, label in PARTS.items():
        values = np.array(
            [result["compute"][s][part.replace("_s", "_ms")]["mean"] for s in compute_sizes]
        )
        cost.bar(cx, values, 0.6, bottom=bottom, color=PART_COLOURS[part], label=label)
        bottom += values
    cost.axhline(FRAME_MS, color="black", linestyle=":", label="frame period (100 ms)")
    cost.set_xticks(cx, [f"N = {s}" for s in compute_sizes])
    cost.set_ylim(0, max(bottom.max(), FRAME_MS) * 1.3)
    cost.set_ylabel("ms per frame (mean, one thread)")
    cost.set_title("the ego's compute per frame, offline")
    cost.legend(loc="upper left", ncol=2, fontsize=9)
    fig.suptitle(
        "pairwise (the ego's own tracks) against team (one pose graph over the team)"
        " on the same held-out scenes"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/team")
    parser.add_argument("--vehicles", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--scenes", type=int, default=3, help="towns per team size")
    parser.add_argument("--steps", type=int, default=300, help="steps per scene (10 Hz)")
    parser.add_argument("--seed", type=int, default=7100, help="first town seed")
    parser.add_argument("--compute-vehicles", type=int, nargs="+", default=[8, 16, 32])
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--quick", action="store_true", help="one short scene at 8 vehicles")
    args = parser.parse_args(argv)
    if args.quick:
        args.vehicles, args.scenes, args.steps, args.compute_vehicles = [8], 1, 40, [8]
    if min(args.vehicles + args.compute_vehicles) < 2 or args.scenes < 1 or args.steps < 1:
        print(
            "bench.team: need teams of 2 or more, --scenes and --steps of 1 or more",
            file=sys.stderr,
        )
        return 2
    from v2x.outputs import OutputError, check_directory

    try:
        out = check_directory(args.out, f"--out {args.out}")
    except OutputError as error:
        print(f"bench.team: {error}", file=sys.stderr)
        return 2
    import torch

    from nope.team import TeamConfig
    from v2x.team_evaluation import run_scene
    from v2x.team_scenes import simulate_scene
    from v2x.track_evaluation import load

    torch.set_num_threads(args.threads)
    machine = print_machine()
    model, book = load()
    conf = TeamConfig()
    result: dict[str, Any] = {
        "machine": machine,
        "steps": args.steps,
        "team_config": dataclasses.asdict(conf),
        "sizes": {},
        "compute": {},
    }
    for vehicles in args.vehicles:
        seeds = [args.seed + 100 * vehicles + k for k in range(args.scenes)]
        row = run_size(model, book, vehicles, seeds, args.steps, conf)
        result["sizes"][str(vehicles)] = row
        result["compute"][str(vehicles)] = row["compute"]
        for method in METHODS:
            m = row[method]
            print(
                f"{vehicles:3d} vehicles {method:9s} availability {fmt(m['pose_availability'])}"
                f" over {m['teammates']} teammates, false poses {fmt(m['false_pose_rate'], '.4f')}"
                f", PE {fmt(m['pe_median_m'], '.2f')} m, RE {fmt(m['re_median_deg'], '.2f')} deg"
                f", through others {fmt(m['poses_through'])}",
                flush=True,
            )
        c = row["cycle_check"]
        print(
            f"    cycle check: {c['wrong_caught']} of {c['wrong_edge_frames']} wrong edge-frames"
            f" removed, {c['right_removed']} right ones removed, {c['loops']} loops checked"
        )
    for vehicles in args.compute_vehicles:
        if str(vehicles) in result["compute"]:
            continue
        scene = simulate_scene(
            world_for(vehicles), args.seed + 7, vehicles, COMPUTE_STEPS, WARMUP_STEPS, book
        )
        result["compute"][str(vehicles)] = compute([run_scene(model, scene, 0, conf)])
    for vehicles, c in sorted(result["compute"].items(), key=lambda kv: int(kv[0])):
        print(
            f"compute at {vehicles:>2s} vehicles: {c['total_ms']['mean']:.1f} ms per frame "
            f"(p95 {c['total_ms']['p95']:.1f}), {c['pairs_per_frame']:.0f} pairs per frame: "
            f"NOPE {c['network_ms']['mean']:.1f}, own tracks {c['pairwise_ms']['mean']:.1f}, "
            f"team layer {c['team_ms']['mean']:.1f} ms",
            flush=True,
        )
    result["load_average_end"] = os.getloadavg()
    print(f"load average at the end {result['load_average_end']}")
    plot(result, out / "team.png")
    print(f"wrote {write_json(out / 'team.json', result)} and {out / 'team.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
