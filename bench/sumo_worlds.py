"""SUMO worlds beside the built-in one: their cost, and the shipped model's accuracy on each.

python -m bench.sumo_worlds --out DIR [--pairs N] [--seeds S ...] [--worlds W ...] [--quick]
(`v2x bench sumo`)

1. Speed, per world: the world's step and one connected vehicle's observation (detection
   and appearance), per frame, median over `frames` frames with 8 connected vehicles, and
   the time to build the world (a SUMO world includes its warm-up).
2. Accuracy, per world and seed: a fresh dataset (`v2x dataset --world W --pairs N --seed S`)
   and the shipped model on its test split, whose towns (seeds of the world) training never
   saw, through the codec as `v2x evaluate` does: F1, overlap accuracy, NDA, PE and RE
   medians, pose recall (2 m, 5 deg). Each figure is the mean over the seeds, with its
   range.

Writes DIR/sumo_worlds.json and DIR/sumo_worlds.png. The machine and its load are printed
and recorded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from bench.plots import figure, print_machine, save, write_json
from v2x.pairs import generate
from v2x.world import DatasetConfig, World, WorldConfig

WORLDS = ("builtin", "sumo:grid", "sumo:spider", "sumo:random", "sumo:highway")
SEEDS = (51, 52, 53)  # never used in development
METRICS = ("f1", "overlap_accuracy", "nda", "pe_median_m", "re_median_deg", "pose_recall_2m_5deg")
SPEED_VEHICLES = 8
# one colour per world (the cost panel uses greys: its colours mean cost parts, not worlds)
WORLD_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#d62728", "#8c564b")


def speed(world_spec: str, frames: int) -> dict[str, float]:
    """Build, step and observe one world: milliseconds."""
    config = WorldConfig(backend=world_spec, connected_vehicles=SPEED_VEHICLES)
    began = time.perf_counter()
    world = World(config, 1)
    build_s = time.perf_counter() - began
    steps, observations, nodes = [], [], []
    try:
        for _ in range(frames):
            began = time.perf_counter()
            world.step()
            world.objects()
            steps.append(time.perf_counter() - began)
            for vehicle in range(SPEED_VEHICLES):
                began = time.perf_counter()
                observed = world.observe(vehicle)
                observations.append(time.perf_counter() - began)
                nodes.append(len(observed.object_ids))
    finally:
        world.close()
    return {
        "build_s": build_s,
        "step_ms": 1e3 * statistics.median(steps),
        "observe_ms_per_vehicle": 1e3 * statistics.median(observations),
        "nodes_per_view": statistics.mean(nodes),
        "objects": len(world.objects().ids),
    }


def dataset(world: str, pairs: int, seed: int, out: Path, workers: int) -> Path:
    """A fresh dataset of `world` (as `v2x dataset --world`) in `out`."""
    config = DatasetConfig()
    config = replace(config, world=replace(config.world, backend=world))
    return generate(config, out, pairs, seed, workers=workers)


def accuracy(world_spec: str, pairs: int, seed: int, scratch: Path, workers: int) -> dict:
    """The shipped model on a fresh dataset's test split of one world and seed."""
    from v2x.over_codec import evaluate_checkpoint

    data = scratch / f"{world_spec.replace(':', '-')}-{seed}"
    began = time.perf_counter()
    dataset(world_spec, pairs, seed, data, workers)
    generate_s = time.perf_counter() - began
    result = evaluate_checkpoint(str(data), sweep=False)
    shutil.rmtree(data, ignore_errors=True)
    return {
        **{k: result.get(k) for k in METRICS},
        "test_pairs": result.get("pairs"),
        "generate_s": generate_s,
    }


def summary(runs: list[dict]) -> dict[str, Any]:
    out = {}
    for key in METRICS:
        values = [r[key] for r in runs if r.get(key) is not None]
        out[key] = {
            "mean": statistics.mean(values) if values else None,
            "min": min(values) if values else None,
            "max": max(values) if values else None,
        }
    return out


def plot(result: dict, path: Path) -> Path:
    worlds = list(result["accuracy"])
    shown = ("f1", "overlap_accuracy", "nda", "pose_recall_2m_5deg")
    fig, (left, right) = figure(1, 2, width=6.0, height=3.8)
    width = 0.8 / len(worlds)
    for w, name in enumerate(worlds):
        stats = result["accuracy"][name]["summary"]
        means = [stats[k]["mean"] or 0.0 for k in shown]
        low = [m - (stats[k]["min"] or 0.0) for m, k in zip(means, shown)]
        high = [(stats[k]["max"] or 0.0) - m for m, k in zip(means, shown)]
        xs = [k + (w - (len(worlds) - 1) / 2) * width for k in range(len(shown))]
        shade = WORLD_COLOURS[w % len(WORLD_COLOURS)]
        left.bar(xs, means, width, yerr=[low, high], capsize=2, color=shade, label=name)
    left.set_xticks(range(len(shown)), ["F1", "overlap acc.", "NDA", "pose recall\n2 m, 5°"])
    left.set_ylim(0, 1.05)
    left.set_ylabel("share (mean over seeds, range as whiskers)")
    left.set_title("Shipped model on each world's held-out towns")
    left.legend(loc="lower left", ncols=2)
    names = list(result["speed"])
    step = [result["speed"][n]["step_ms"] for n in names]
    observe = [result["speed"][n]["observe_ms_per_vehicle"] for n in names]
    xs = range(len(names))
    right.bar([x - 0.2 for x in xs], step, 0.4, color="0.3", label="world step")
    right.bar([x + 0.2 for x in xs], observe, 0.4, color="0.7", label="observe, per vehicle")
    right.set_xticks(list(xs), names, rotation=30, ha="right")
    right.set_ylabel("ms per frame (median)")
    load = result["machine"].get("load_average")
    right.set_title(
        f"Cost per frame ({SPEED_VEHICLES} connected vehicles)\nload average {load[0]:.1f}"
        if load
        else f"Cost per frame ({SPEED_VEHICLES} connected vehicles)"
    )
    right.legend()
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--pairs", type=int, default=6000, help="pairs per dataset")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS))
    parser.add_argument("--frames", type=int, default=100, help="frames of the speed test")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true", help="2 worlds, 1 seed, 300 pairs")
    parser.add_argument("--speed-only", action="store_true", help="only the cost per frame")
    args = parser.parse_args(argv)
    if args.quick:
        args.worlds, args.seeds, args.pairs, args.frames = args.worlds[:2], args.seeds[:1], 300, 10
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = print_machine()
    result: dict[str, Any] = {"machine": machine, "pairs": args.pairs, "seeds": args.seeds}
    result["speed"] = {w: speed(w, args.frames) for w in args.worlds}
    for name, row in result["speed"].items():
        print(
            f"{name:14s} build {row['build_s']:.2f} s, step {row['step_ms']:.2f} ms, "
            f"observe {row['observe_ms_per_vehicle']:.2f} ms per vehicle, "
            f"{row['nodes_per_view']:.1f} nodes per view",
            flush=True,
        )
    if args.speed_only:
        result["load_average_end"] = os.getloadavg()
        print(f"wrote {write_json(out / 'sumo_worlds_speed.json', result)}")
        return 0
    scratch = Path(tempfile.mkdtemp(prefix="v2x-sumo-worlds-"))
    result["accuracy"] = {}
    try:
        for name in args.worlds:
            runs = []
            for seed in args.seeds:
                run = accuracy(name, args.pairs, seed, scratch, args.workers)
                runs.append({"seed": seed, **run})
                print(
                    f"{name:14s} seed {seed}: {run['test_pairs']} test pairs, F1 {run['f1']:.3f}, "
                    f"overlap acc. {run['overlap_accuracy']:.3f}, NDA {run['nda']:.3f}, pose "
                    f"recall {run['pose_recall_2m_5deg']:.3f}, {run['generate_s']:.0f} s",
                    flush=True,
                )
            result["accuracy"][name] = {"runs": runs, "summary": summary(runs)}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    result["load_average_end"] = os.getloadavg()
    print(f"wrote {write_json(out / 'sumo_worlds.json', result)}")
    print(f"wrote {plot(result, out / 'sumo_worlds.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
