"""Inference speed: NOPE pairs per second, one pair at a time and batched, by graph size.

    python -m bench.inference --out DIR [--quick] [--checkpoint CKPT] [--threads 2]
                              [--sizes 10,20,40,80] [--batch 64] [--seconds 2]
                              [--alternatives N] [--data DIR [--real-pairs 300]]

For graphs of 10, 20, 40 and 80 nodes it times `nope.predict.match` (high level: encoder,
consensus, thresholded Hungarian assignment) and `nope.predict.predict` (the network plus
the geometric matcher and, where needed, the learned pose), each one pair per call and
`--batch` pairs per call, on the compiled model (NOPE.compile: the traced high level). The
graphs are synthetic: random unit features, positions uniform over an 80 m, 90 degree camera
frustum (x forward, 0 to 3 m up), Delaunay edges, nodes in range order. Half of the
teammate's nodes are the ego's objects seen from a pose a few metres and up to 30 degrees
away (noisy positions and features), so a trained model finds matches and predict's RANSAC
runs as it would on real pairs. Only the model call is timed: the batches are collated
beforehand. Each cell runs for at least `--seconds` after a warm-up call.

The model: --checkpoint (its architecture comes from the checkpoint), else the shipped
model, else an untrained NOPE({"dim": 128}) (the speed of match does not depend on the
weights; predict's does a little, through how many pairs reach RANSAC). Targets printed
next to the figures: 200 pairs/s one at a time and 2,000 pairs/s batched, for graphs of up
to 40 nodes. Then the compute bound: matrix-product FLOPs per 40-node pair (d = 128 and
256) against the GFLOP/s of a large product, i.e. the most pairs/s this CPU allows the
architecture. With --data, also `predict` one pair at a time on real test pairs of that
dataset, and how its time splits between the network and the geometric matcher. Writes
DIR/inference.json and DIR/inference.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

SIZES = (10, 20, 40, 80)
BATCH = 64
TARGET_SINGLE = 200.0  # pairs/s, one pair per call
TARGET_BATCHED = 2000.0  # pairs/s, batched
TARGET_MAX_NODES = 40  # the targets hold for graphs up to this size
RANGE_M = 80.0
HALF_FOV = np.radians(45.0)
UNTRAINED_CONF = {"dim": 128}
OPS = ("match", "predict")
MODES = ("single", "batched")


def untrained_checkpoint(path: str | Path, conf: dict | None = None, extras: dict | None = None):
    """Save an untrained NOPE (seeded, default conf {"dim": 128}) in the nope.checkpoint
    format; `extras` (e.g. {"codebook": ...}) are stored with it. Returns path."""
    import torch

    from nope.checkpoint import checkpoint_state, save_checkpoint
    from nope.model import NOPE

    torch.manual_seed(0)
    path = Path(path)
    save_checkpoint(path, checkpoint_state(NOPE(conf or UNTRAINED_CONF), **(extras or {})))
    return path


def load(checkpoint: str | None):
    """(model in eval mode, compiled, description)."""
    model, description = _load(checkpoint)
    return model.compile(), description


def _load(checkpoint: str | None):
    from nope.checkpoint import DEFAULT_CHECKPOINT, load_model

    if checkpoint is not None:
        return load_model(checkpoint)[0], f"checkpoint {checkpoint}"
    if DEFAULT_CHECKPOINT.is_file():
        return load_model()[0], "shipped default"
    import torch

    from nope.model import NOPE

    torch.manual_seed(0)
    model = NOPE(UNTRAINED_CONF)
    model.eval()
    return model, "untrained NOPE dim 128 (the shipped model is missing)"


def frustum_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points uniform over the ground area of an 80 m, 90 degree frustum, z in [0, 3]."""
    x = RANGE_M * np.sqrt(rng.uniform(0.0005, 1.0, n))  # area density grows with range
    y = x * np.tan(HALF_FOV) * rng.uniform(-1.0, 1.0, n)
    return np.stack([x, y, rng.uniform(0.0, 3.0, n)], axis=1)


def unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def synthetic_pair(rng: np.random.Generator, n: int, dim: int, shared: float = 0.5):
    """(ego graph, mate graph) of n nodes each, round(shared * n) of them the same objects."""
    from nope.batch import canonical_order
    from nope.graph import ObservationGraph

    ego_p = frustum_points(rng, n)
    ego_f = unit(rng.standard_normal((n, dim)))
    k = int(round(shared * n))
    yaw = rng.uniform(-np.pi / 6, np.pi / 6)
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    t = np.array([rng.uniform(-8, 8), rng.uniform(-4, 4), 0.0])
    # p_ego = R p_mate + t, so p_mate = R^T (p_ego - t)
    seen = (ego_p[:k] - t) @ rotation + rng.normal(0, 0.3, (k, 3))
    mate_p = np.concatenate([seen, frustum_points(rng, n - k)])
    noisy = ego_f[:k] + 0.3 * unit(rng.standard_normal((k, dim)))
    mate_f = np.concatenate([noisy, rng.standard_normal((n - k, dim))])
    graphs = []
    for p, f in ((ego_p, ego_f), (mate_p, unit(mate_f))):
        g = ObservationGraph(p, f, rng.integers(0, 10, n), rng.uniform(0.3, 1.0, n))
        graphs.append(g.subgraph(canonical_order(g)))
    return graphs[0], graphs[1]


def synthetic_batch(model, rng: np.random.Generator, n: int, count: int) -> dict:
    """`count` synthetic pairs of n nodes (synthetic_pair), collated for the model."""
    from nope.batch import collate_graphs

    pairs = [synthetic_pair(rng, n, model.conf.input_dim) for _ in range(count)]
    return collate_graphs([e for e, _ in pairs], [m for _, m in pairs], model.conf.max_nodes)


def timed(call, batches: list, per_call: int, min_seconds: float) -> dict[str, float]:
    """Pairs per second of `call(batch)` cycling over `batches`, after one warm-up call."""
    call(batches[0])
    calls, began = 0, time.perf_counter()
    while True:
        call(batches[calls % len(batches)])
        calls += 1
        elapsed = time.perf_counter() - began
        if elapsed >= min_seconds and calls >= 3:
            break
    return {"pairs_per_s": calls * per_call / elapsed, "calls": calls, "seconds": elapsed}


def measure(model, sizes, batch: int, min_seconds: float, seed: int) -> dict[str, Any]:
    import torch

    from nope import predict
    from nope.batch import collate_graphs

    model.eval()
    dim, max_nodes = model.conf.input_dim, model.conf.max_nodes
    ops = {"match": partial(predict.match, model), "predict": partial(predict.predict, model)}
    results: dict[str, Any] = {op: {mode: {} for mode in MODES} for op in OPS}
    overlap_share: dict[str, float] = {}
    with torch.inference_mode():
        for n in sizes:
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n,)))
            pairs = [synthetic_pair(rng, n, dim) for _ in range(batch)]
            singles = [collate_graphs([e], [m], max_nodes) for e, m in pairs]
            batched = [collate_graphs([e for e, _ in pairs], [m for _, m in pairs], max_nodes)]
            found = predict.match(model, batched[0])
            overlap_share[str(n)] = float(np.mean([pair.overlap for pair in found]))
            for op, call in ops.items():
                results[op]["single"][str(n)] = timed(call, singles, 1, min_seconds)
                results[op]["batched"][str(n)] = timed(call, batched, batch, min_seconds)
    return {"cells": results, "overlap_share": overlap_share}


def real_pairs(model, data_dir: str | Path, count: int, min_seconds: float) -> dict[str, float]:
    """`nope.predict.predict` one pair at a time on `count` test pairs of a dataset (evenly
    spaced over its test split), and how that time splits between the network (stack,
    encoder, assignment) and the geometric matcher, each timed on its own over the same pairs
    (as `timed`, cycling over them for at least `min_seconds`)."""
    import torch

    from nope import predict
    from nope.batch import collate
    from nope.dataset import Dataset

    dataset = Dataset(data_dir, "test")
    step = max(1, len(dataset) // count)
    pairs = [dataset[k] for k in range(0, len(dataset), step)][:count]
    singles = [collate([p], model.conf.max_nodes) for p in pairs]

    def network(data):
        return model.high_level(data)[2]

    def per_pair_ms(call, inputs) -> float:
        return 1e3 / timed(lambda item: call(*item), inputs, 1, min_seconds)["pairs_per_s"]

    with torch.inference_mode():
        predict_ms = per_pair_ms(partial(predict.predict, model), [(d,) for d in singles])
        net = per_pair_ms(network, [(d,) for d in singles])
        outputs = [(model, d, network(d)["match_probs"]) for d in singles]
        geometry = per_pair_ms(predict.match_geometrically, outputs)
    return {
        "pairs": len(pairs),
        "nodes_mean": float(np.mean([(p.ego.num_nodes + p.mate.num_nodes) / 2 for p in pairs])),
        "predict_ms": predict_ms,
        "pairs_per_s": 1e3 / predict_ms,
        "network_ms": net,
        "geometric_matcher_ms": geometry,
    }


def peak_gflops(seconds: float = 1.0, size: int = 1024) -> float:
    """float32 GFLOP/s of one large square matrix product on torch's threads: the most the
    machine gives the model's matrix products."""
    import torch

    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    calls, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds or calls < 3:
        a @ b
        calls += 1
    return 2 * size**3 * calls / (time.perf_counter() - began) / 1e9


def compute_bound(model, n: int, dims: tuple[int, ...], seed: int, peak: float) -> dict:
    """Matrix-product MFLOP per pair of the high level (encoder + assignment) and the pose
    network at n nodes, for the model's width and the other `dims`, and the pairs/s that
    `peak` GFLOP/s would allow the high level alone (torch's FlopCounterMode counts matrix
    products only: the elementwise work, softmax and the geometric matcher come on top)."""
    import torch

    from nope.model import NOPE

    pairs = 4
    data = synthetic_batch(model, np.random.default_rng(seed), n, pairs)
    out = {}
    for dim in (model.conf.dim, *[d for d in dims if d != model.conf.dim]):
        net = model if dim == model.conf.dim else NOPE({**model.conf.__dict__, "dim": dim})
        net.eval()
        with torch.no_grad():
            g = net.stack(data)
            h = net.encode(g)
            encoder = _mflop(partial(net.encode, g), pairs)
            assign = _mflop(partial(net.assign, h, g, n, n), pairs)
            pose = _mflop(partial(net.regress_pose, h, g), pairs)
        out[str(dim)] = {
            "encoder_mflop": encoder,
            "high_level_mflop": encoder + assign,
            "pose_mflop": pose,
            "max_high_level_pairs_per_s": peak * 1e3 / (encoder + assign),
        }
    return out


def products_at_target(model, batch: int, seconds: float, seed: int, peak: float) -> dict:
    """bench.matrix_products on `batch` synthetic pairs of TARGET_MAX_NODES nodes."""
    from bench.matrix_products import products_alone

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(TARGET_MAX_NODES, 1)))
    data = synthetic_batch(model, rng, TARGET_MAX_NODES, batch)
    return products_alone(model, data, batch, max(seconds, 0.1), peak)


def _mflop(call, pairs: int) -> float:
    """Matrix-product MFLOP of call() per pair."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        call()
    return counter.get_total_flops() / pairs / 1e6


def verdicts(cells: dict, sizes) -> dict[str, Any]:
    """Does each op meet the targets on every size up to TARGET_MAX_NODES?"""
    small = [str(n) for n in sizes if n <= TARGET_MAX_NODES]
    out = {}
    for op in OPS:
        single = min((cells[op]["single"][n]["pairs_per_s"] for n in small), default=None)
        batched = min((cells[op]["batched"][n]["pairs_per_s"] for n in small), default=None)
        out[op] = {
            "worst_single_pairs_per_s": single,
            "worst_batched_pairs_per_s": batched,
            "single_ok": single is not None and single >= TARGET_SINGLE,
            "batched_ok": batched is not None and batched >= TARGET_BATCHED,
        }
    return out


def plot(cells: dict, sizes, batch: int, path: Path, title: str) -> Path:
    from bench.plots import figure, log2_count_axis, save

    fig, (ax,) = figure(1, 1, width=6.4, height=4.2)
    styles = {"single": "-", "batched": "--"}
    colours = {"match": "#1f77b4", "predict": "#ff7f0e"}
    for op in OPS:
        for mode in MODES:
            values = [cells[op][mode][str(n)]["pairs_per_s"] for n in sizes]
            label = f"{op}, {'1 pair' if mode == 'single' else f'batch {batch}'} per call"
            ax.plot(sizes, values, styles[mode], marker="o", color=colours[op], label=label)
    ax.set_yscale("log")
    log2_count_axis(ax, list(sizes), label="nodes per graph (both graphs)")
    ax.set_ylabel("pairs per second (log scale)")
    for target, text in ((TARGET_SINGLE, "target 1 at a time"), (TARGET_BATCHED, "target batched")):
        ax.axhline(target, color="grey", linestyle=":", linewidth=1)
        ax.text(sizes[0], target * 1.08, text, fontsize=8, color="grey")
    ax.axvspan(sizes[0] / 1.25, TARGET_MAX_NODES * 1.1, color="grey", alpha=0.06)
    ax.legend(loc="lower left")
    ax.set_title(title, fontsize=9)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="sizes 10 and 40, batch 8, 0.1 s")
    parser.add_argument("--checkpoint", help="model checkpoint (default: shipped, else untrained)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--sizes", help="comma-separated node counts (default 10,20,40,80)")
    parser.add_argument("--batch", type=int, help=f"pairs per batched call (default {BATCH})")
    parser.add_argument("--seconds", type=float, help="minimum time per cell (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--data", help="also time predict one pair at a time on this dataset's test pairs"
    )
    parser.add_argument("--real-pairs", type=int, default=300, help="how many (default 300)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if predict misses a target")
    parser.add_argument(
        "--alternatives",
        type=int,
        help="override the geometric matcher's alternative poses (the shipped model: 5)",
    )
    args = parser.parse_args(argv)
    import torch

    from bench.plots import print_machine, write_json

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    info = print_machine()
    if args.sizes:
        sizes = tuple(int(s) for s in args.sizes.split(","))
    else:
        sizes = (10, 40) if args.quick else SIZES
    batch = args.batch or (8 if args.quick else BATCH)
    seconds = args.seconds if args.seconds is not None else (0.1 if args.quick else 2.0)
    try:
        model, description = load(args.checkpoint)
    except (FileNotFoundError, ValueError) as error:
        print(f"inference: error: {error}", file=sys.stderr)
        return 2
    if args.alternatives is not None and args.alternatives < 1:
        print("inference: error: --alternatives must be at least 1", file=sys.stderr)
        return 2
    overrides = {} if args.alternatives is None else {"alternatives": args.alternatives}
    from nope.predict import update_geomatch

    alternatives = update_geomatch(model, overrides)["alternatives"]
    if max(sizes) > model.conf.max_nodes:
        print(f"inference: error: max_nodes is {model.conf.max_nodes}", file=sys.stderr)
        return 2
    print(
        f"model: {description}, dim {model.conf.dim}, threshold {model.conf.match_threshold}, "
        f"{alternatives} alternative poses; "
        f"{args.threads} torch threads, batch {batch}, >= {seconds:g} s per cell"
    )
    start = time.time()
    measured = measure(model, sizes, batch, seconds, args.seed)
    cells = measured["cells"]
    header = f"{'nodes':>5s}" + "".join(
        f"{op + (' x1' if mode == 'single' else f' x{batch}'):>16s}" for op in OPS for mode in MODES
    )
    print("pairs per second (model call only, collated input)")
    print(header + f"{'overlap found':>15s}")
    for n in sizes:
        line = f"{n:5d}" + "".join(
            f"{cells[op][mode][str(n)]['pairs_per_s']:16,.0f}" for op in OPS for mode in MODES
        )
        print(line + f"{measured['overlap_share'][str(n)]:15.2f}")
    print(
        f"{'target':>5s}"
        + f"{TARGET_SINGLE:16,.0f}{TARGET_BATCHED:16,.0f}" * 2
        + f"   (graphs up to {TARGET_MAX_NODES} nodes)"
    )
    verdict = verdicts(cells, sizes)
    for op, v in verdict.items():
        print(
            f"{op}: worst up to {TARGET_MAX_NODES} nodes {v['worst_single_pairs_per_s'] or 0:,.0f}"
            f" pairs/s one at a time ({'meets' if v['single_ok'] else 'MISSES'} "
            f"{TARGET_SINGLE:,.0f}), {v['worst_batched_pairs_per_s'] or 0:,.0f} batched "
            f"({'meets' if v['batched_ok'] else 'MISSES'} {TARGET_BATCHED:,.0f})"
        )
    peak = peak_gflops(0.2 if args.quick else 1.0)
    bound = compute_bound(model, TARGET_MAX_NODES, (128, 256), args.seed, peak)
    print(
        f"compute bound at {TARGET_MAX_NODES} nodes: one {1024}^3 matrix product runs at "
        f"{peak:.0f} GFLOP/s on {args.threads} threads"
    )
    for dim, b in bound.items():
        print(
            f"  d={dim}: high level {b['high_level_mflop']:.1f} MFLOP per pair (encoder "
            f"{b['encoder_mflop']:.1f}), pose network {b['pose_mflop']:.1f}: at that peak the "
            f"high level alone could run at most {b['max_high_level_pairs_per_s']:,.0f} pairs/s"
        )
    alone = products_at_target(model, batch, seconds, args.seed, peak)
    own = bound[str(model.conf.dim)]["max_high_level_pairs_per_s"]
    predicted = cells["predict"]["batched"].get(str(TARGET_MAX_NODES), {}).get("pairs_per_s")
    print(
        f"  the high level's {alone['products']} matrix products alone, replayed at the "
        f"model's shapes on {batch} pairs of {TARGET_MAX_NODES} nodes: "
        f"{alone['pairs_per_s']:,.0f} pairs/s ({alone['gflops']:.0f} GFLOP/s, "
        f"{alone['share_of_peak']:.0%} of the bound)"
        + ("" if predicted is None else f"; batched predict {predicted / own:.0%} of it")
    )
    real = None
    if args.data:
        try:
            real = real_pairs(model, args.data, 20 if args.quick else args.real_pairs, seconds)
        except (FileNotFoundError, ValueError) as error:
            print(f"inference: error: {error}", file=sys.stderr)
            return 2
        print(
            f"real test pairs of {args.data} ({real['pairs']}, {real['nodes_mean']:.1f} nodes "
            f"per graph on average), one at a time: predict {real['predict_ms']:.2f} ms "
            f"({real['pairs_per_s']:.0f} pairs/s), of which network {real['network_ms']:.2f} "
            f"ms and geometric matcher {real['geometric_matcher_ms']:.2f} ms"
        )
    out = Path(args.out)
    model_name = (
        "shipped model"
        if description == "shipped default"
        else ("untrained model" if description.startswith("untrained") else Path(description).name)
    )
    title = (
        f"NOPE inference, {model_name} d={model.conf.dim}, {args.threads} threads, "
        f"load avg {info['load_average'][0] if info['load_average'] else '?'}"
    )
    png = plot(cells, sizes, batch, out / "inference.png", title)
    path = write_json(
        out / "inference.json",
        {
            "machine": info,
            "model": description,
            "model_conf": {
                k: getattr(model.conf, k) for k in ("dim", "input_dim", "max_nodes", "geomatch")
            },
            "threads": args.threads,
            "batch": batch,
            "sizes": list(sizes),
            "min_seconds_per_cell": seconds,
            "pairs_per_s": {
                op: {mode: {n: c["pairs_per_s"] for n, c in by.items()} for mode, by in m.items()}
                for op, m in cells.items()
            },
            "cells": cells,
            "overlap_share": measured["overlap_share"],
            "targets": {
                "single_pairs_per_s": TARGET_SINGLE,
                "batched_pairs_per_s": TARGET_BATCHED,
                "max_nodes": TARGET_MAX_NODES,
            },
            "verdict": verdict,
            "peak_gflops": peak,
            "compute_bound": bound,
            "products_alone": alone,
            "real_pairs": real,
            "seconds": time.time() - start,
        },
    )
    print(f"wrote {path} and {png}")
    ok = verdict["predict"]["single_ok"] and verdict["predict"]["batched_ok"]
    return 1 if args.strict and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
