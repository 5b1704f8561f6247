"""Packet size: bytes per observation for each way of sharing it, on the same camera frames.

    python -m bench.packet_size --out DIR [--quick] [--seed 0] [--vehicles 8] [--instants 3]
                                [--checkpoint CKPT]

Frames: a World of the default configuration (seed 0), the first `--vehicles` connected
vehicles at `--instants` instants 10 s apart, each rendered at 1280x720 (render_view) and
observed (the graph it would send). Per frame:

- measured: the rendered image as JPEG (quality 90) and PNG (cv2.imencode), and the NOPE
  graph through codec.encode under every quantizer in codec.QUANTIZERS (no budget, so
  every node travels; "pca" uses the checkpoint's codebook, or one fitted on this world,
  "pq" one of 48 sub-vectors fitted on this world);
- computed: the raw BGR frame; SuperGlue-style keypoints (2048 x (2 float32 coordinates +
  1 float32 score + 256-d float32 descriptor)); a CoViS-Net-style token grid (128 tokens x
  24 channels, float16);
- quoted from the paper's Table I: SuperGlue 2.3 MB, CoViS-Net 0.75 MB, NOPE 27.0 KB
  (read as decimal units: 1 KB = 1000 B).

For each: mean bytes, the time to send it at 7.2 Mbit/s (bytes * 8 / 7.2e6) and how many
teammates one channel serves at 10 Hz (floor(7.2e6 / (8 * bytes * 10))). Prints the machine
and a table, writes DIR/packet_size.json and DIR/packet_size.png (bars on a log axis).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

RATE_BPS = 7.2e6  # the V2X channel (paper, section I)
HZ = 10.0
FRAME_SPACING_STEPS = 100  # 10 s between instants at 10 Hz
JPEG_QUALITY = 90
SUPERGLUE_KEYPOINTS = 2048
SUPERGLUE_BYTES = SUPERGLUE_KEYPOINTS * (2 + 1 + 256) * 4  # xy + score + descriptor, float32
COVIS_TOKENS, COVIS_CHANNELS = 128, 24
COVIS_BYTES = COVIS_TOKENS * COVIS_CHANNELS * 2  # float16
PAPER_BYTES = {  # Table I of the paper, decimal units
    "superglue_paper": 2.3e6,
    "covisnet_paper": 0.75e6,
    "nope_paper": 27.0e3,
}
PCA_DIM = 64  # as v2x.over_codec.PCA_DIM, for the fallback codebook


def transmission_ms(nbytes: float, rate_bps: float = RATE_BPS) -> float:
    return nbytes * 8 / rate_bps * 1e3


def teammates_served(nbytes: float, rate_bps: float = RATE_BPS, hz: float = HZ) -> int:
    """How many teammates one channel carries at `hz` packets per second each."""
    if nbytes <= 0:
        return 0
    return int(math.floor(rate_bps / (8 * nbytes * hz)))


def capture_frames(seed: int, vehicles: int, instants: int):
    """(images, observations of the measured vehicles, graphs of every connected vehicle)."""
    import cv2

    from v2x.world import World, WorldConfig
    from v2x.world.render import render_view

    cv2.setNumThreads(1)
    world = World(WorldConfig(), seed)
    if vehicles > world.num_connected:
        raise ValueError(f"the world has {world.num_connected} connected vehicles, not {vehicles}")
    images, observations, all_graphs = [], [], []
    for instant in range(instants):
        if instant:
            world.step(FRAME_SPACING_STEPS)
        for v in range(world.num_connected):
            observation = world.observe(v)
            all_graphs.append(observation.graph)
            if v < vehicles:
                observations.append(observation)
                images.append(render_view(world, v))
    return images, observations, all_graphs


def pca_codebook(checkpoint: str | None, graphs):
    """(codebook, where it came from): the checkpoint's, else one fitted on `graphs`.

    A packet's size does not depend on the codebook's values, only on its k and inner
    quantizer, so fitting on the measured world itself is harmless here."""
    import codec
    from nope.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
    from v2x.over_codec import PCA_CODEBOOK_ID, checkpoint_codebooks

    path = checkpoint
    if path is None:
        path = str(DEFAULT_CHECKPOINT) if DEFAULT_CHECKPOINT.is_file() else None
    if path is not None:
        books = checkpoint_codebooks(load_checkpoint(path))
        if "pca" in books:
            return books["pca"], f"checkpoint {path}"
    rows = np.concatenate([g.features for g in graphs if g.num_nodes])
    k = min(PCA_DIM, *rows.shape)
    return codec.fit_pca_codebook(rows, k, PCA_CODEBOOK_ID), f"fitted on {len(rows)} features"


def pq_codebook(graphs):
    """A PQ codebook (v2x.over_codec.PQ_SUBVECTORS sub-vectors) fitted on `graphs`; as for
    PCA, the size of a packet depends only on the number of sub-vectors."""
    import codec
    from codec.codebook import PQ_MAX_CENTROIDS
    from v2x.over_codec import PQ_CODEBOOK_ID, PQ_SUBVECTORS

    rows = np.concatenate([g.features for g in graphs if g.num_nodes])
    centroids = min(PQ_MAX_CENTROIDS, len(rows))
    return codec.fit_pq_codebook(rows, PQ_SUBVECTORS, PQ_CODEBOOK_ID, centroids=centroids)


def graph_sizes(observations, book) -> tuple[dict[str, list[int]], dict[str, str]]:
    """codec.encode lengths per quantizer (every one in codec.QUANTIZERS at run time)."""
    import codec

    sizes: dict[str, list[int]] = {}
    skipped: dict[str, str] = {}
    for quantizer in codec.QUANTIZERS:
        try:
            sizes[quantizer] = [
                len(
                    codec.encode(
                        o.graph,
                        quantizer=quantizer,
                        codebook=book,
                        sender_id=o.vehicle,
                        timestamp_ns=o.timestamp_ns,
                    )
                )
                for o in observations
            ]
        except (ValueError, TypeError, KeyError) as error:  # e.g. a codebook of another kind
            skipped[quantizer] = str(error)
    return sizes, skipped


def row(name: str, label: str, kind: str, values: list[float]) -> dict:
    mean = float(np.mean(values))
    return {
        "name": name,
        "label": label,
        "kind": kind,
        "frames": len(values) if kind == "measured" else None,
        "bytes_mean": mean,
        "bytes_min": float(np.min(values)),
        "bytes_max": float(np.max(values)),
        "transmission_ms": transmission_ms(mean),
        "teammates_at_10hz": teammates_served(mean),
    }


def plot(rows: list[dict], path: Path) -> Path:
    from bench.plots import colour, figure, save, si_bytes_label

    fig, (ax,) = figure(1, 1, width=8.5, height=0.32 * len(rows) + 1.4)
    ordered = sorted(rows, key=lambda r: r["bytes_mean"])
    y = np.arange(len(ordered))
    ax.barh(
        y,
        [r["bytes_mean"] for r in ordered],
        color=[colour(r["kind"]) for r in ordered],
        height=0.7,
    )
    for k, r in enumerate(ordered):
        ax.text(r["bytes_mean"] * 1.12, k, si_bytes_label(r["bytes_mean"]), va="center", fontsize=8)
    ax.set_yticks(y, [r["label"] for r in ordered])
    ax.set_xscale("log")
    lo = min(r["bytes_mean"] for r in ordered) / 2
    ax.set_xlim(lo, max(r["bytes_mean"] for r in ordered) * 6)
    ax.grid(axis="y", visible=False)
    one = RATE_BPS / 8 / HZ  # the whole channel, for one teammate at 10 Hz
    ax.axvline(one, color="black", linestyle="--", linewidth=1)
    ax.text(one, len(ordered) - 0.4, " 1 teammate fills 7.2 Mbit/s at 10 Hz", fontsize=8)
    ax.axvline(one / 24, color="grey", linestyle=":", linewidth=1)
    ax.text(one / 24, -0.9, " 24 teammates", fontsize=8, color="grey")
    ax.set_xlabel("bytes per observation (log scale)")
    handles = [
        ax.bar(0, 0, color=colour(kind), label=kind) for kind in ("measured", "computed", "quoted")
    ]
    ax.legend(handles=handles, loc="lower right")
    ax.set_title("Packet size per shared observation")
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="2 vehicles at 1 instant")
    parser.add_argument("--seed", type=int, default=0, help="world seed")
    parser.add_argument("--vehicles", type=int, help="measured vehicles (default 8, quick 2)")
    parser.add_argument("--instants", type=int, help="instants 10 s apart (default 3, quick 1)")
    parser.add_argument("--checkpoint", help="take the PCA codebook from this checkpoint")
    args = parser.parse_args(argv)
    from bench.plots import fmt, print_machine, write_json

    info = print_machine()
    vehicles = args.vehicles or (2 if args.quick else 8)
    instants = args.instants or (1 if args.quick else 3)
    import cv2

    start = time.time()
    try:
        images, observations, all_graphs = capture_frames(args.seed, vehicles, instants)
    except ValueError as error:
        print(f"packet_size: error: {error}", file=sys.stderr)
        return 2
    jpeg = [
        len(cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1]) for im in images
    ]
    png = [len(cv2.imencode(".png", im)[1]) for im in images]
    height, width = images[0].shape[:2]
    book, book_source = pca_codebook(args.checkpoint, all_graphs)
    sizes, skipped = graph_sizes(observations, [book, pq_codebook(all_graphs)])
    nodes = [o.graph.num_nodes for o in observations]
    rows = [
        row("image_raw", f"raw image {width}x{height} BGR", "computed", [width * height * 3]),
        row("image_png", "raw image, PNG", "measured", png),
        row("image_jpeg90", f"raw image, JPEG q{JPEG_QUALITY}", "measured", jpeg),
        row(
            "superglue_keypoints",
            f"SuperGlue-style {SUPERGLUE_KEYPOINTS} keypoints",
            "computed",
            [SUPERGLUE_BYTES],
        ),
        row("superglue_paper", "SuperGlue (paper)", "quoted", [PAPER_BYTES["superglue_paper"]]),
        row("covisnet_paper", "CoViS-Net (paper)", "quoted", [PAPER_BYTES["covisnet_paper"]]),
        row(
            "covisnet_tokens",
            f"CoViS-Net-style {COVIS_TOKENS}x{COVIS_CHANNELS} f16 tokens",
            "computed",
            [COVIS_BYTES],
        ),
        row("nope_paper", "NOPE (paper)", "quoted", [PAPER_BYTES["nope_paper"]]),
    ]
    rows += [row(f"graph_{q}", f"NOPE graph, {q}", "measured", s) for q, s in sizes.items()]
    seconds = time.time() - start

    print(
        f"{len(images)} frames ({vehicles} vehicles x {instants} instants, world seed "
        f"{args.seed}), {np.mean(nodes):.1f} objects per graph (min {min(nodes)}, max "
        f"{max(nodes)}); PCA codebook {book_source}"
    )
    print(
        f"{'way of sharing':44s} {'kind':>8s} {'mean bytes':>12s} {'min':>10s} {'max':>10s} "
        f"{'tx @7.2Mbps':>12s} {'teammates @10Hz':>16s}"
    )
    for r in rows:
        print(
            f"{r['label']:44s} {r['kind']:>8s} {r['bytes_mean']:12,.0f} "
            f"{r['bytes_min']:10,.0f} {r['bytes_max']:10,.0f} "
            f"{fmt(r['transmission_ms'], '.2f'):>9s} ms {r['teammates_at_10hz']:16,d}"
        )
    for quantizer, reason in skipped.items():
        print(f"quantizer {quantizer} skipped: {reason}")
    out = Path(args.out)
    png_path = plot(rows, out / "packet_size.png")
    json_path = write_json(
        out / "packet_size.json",
        {
            "machine": info,
            "seed": args.seed,
            "frames": len(images),
            "vehicles": vehicles,
            "instants": instants,
            "image_size": [width, height],
            "objects_per_graph_mean": float(np.mean(nodes)),
            "rate_bps": RATE_BPS,
            "hz": HZ,
            "pca_codebook": book_source,
            "quantizers": list(sizes),
            "skipped_quantizers": skipped,
            "rows": rows,
            "sizes": {r["name"]: r for r in rows},
            "seconds": seconds,
        },
    )
    print(f"wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
