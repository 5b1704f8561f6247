"""Baselines and NOPE on the same test pairs, through the same codec: one comparison table.

    python -m bench.compare --data DIR [--checkpoint CKPT] [--head-variant CKPT] [--budget B]
                            [--max-pairs N] --out DIR

Methods, all on the packets the codec delivers:
- appearance only: Hungarian matching on feature cosine similarity with rigid RANSAC; the same
  with the geometric matcher (nope.geomatch) instead of Hungarian; and the paper's procedure
  for its graph-matching baselines (object centres in the image, essential matrix with RANSAC
  and decomposition, scale from the ground truth since monocular geometry cannot recover it);
- NOPE with the paper's matcher (thresholded Hungarian at tau): learned pose only (the
  paper's method; its learned pose has collapsed toward the mean pose, docs/model.md),
  with the RANSAC pose on its matches, and with the essential matrix;
- NOPE with the geometric matcher (the shipped default);
- given --head-variant, the same encoder with the other assignment head (the shipped model has
  the SuperGlue/LightGlue-style dustbin head; the variant is the paper's sigmoid head).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from nope.baselines import (
    appearance_matches,
    appearance_similarity,
    essential_matrix_pose,
    geometric_pose,
)
from nope.checkpoint import load_model
from nope.dataset import Dataset
from nope.evaluate import HEADLINE_METRICS, Decisions, nope_decisions, score
from nope.geomatch import graph_matches
from nope.predict import update_geomatch
from v2x.over_codec import checkpoint_codebooks, receive_all
from v2x.world import WorldConfig
from v2x.world.sensor import Camera

APPEARANCE_THRESHOLD = 0.45  # the best threshold of the appearance floor on the test split
COLUMNS = HEADLINE_METRICS


def appearance_methods(pairs, camera: Camera, alternatives: int = 1) -> dict[str, list[Decisions]]:
    """The appearance-only rows; the geometric matcher gets NOPE's `alternatives` poses."""
    ransac, geometric, essential = [], [], []
    for pair in pairs:
        matches, scores = appearance_matches(pair.ego, pair.mate, APPEARANCE_THRESHOLD)
        overlap = len(matches) > 0
        ransac.append(
            Decisions(matches, overlap, geometric_pose(pair.ego, pair.mate, matches, scores))
        )
        essential.append(Decisions(matches, overlap, _essential(pair, matches, camera)))
        found = graph_matches(
            pair.ego,
            pair.mate,
            appearance_similarity(pair.ego, pair.mate),
            {"min_score": APPEARANCE_THRESHOLD, "alternatives": alternatives},
        )
        geometric.append(
            Decisions(found.matches, found.overlap, found.pose if found.overlap else None)
        )
    return {
        "appearance + rigid RANSAC": ransac,
        "appearance + geometric matching": geometric,
        "appearance + essential matrix": essential,
    }


def _essential(pair, matches: np.ndarray, camera: Camera) -> np.ndarray | None:
    distance = float(np.linalg.norm(pair.relative_pose[:3]))
    return essential_matrix_pose(
        pair.ego, pair.mate, matches, camera.K, camera.mount_height, true_distance=distance
    )


def nope_methods(pairs, checkpoint: str | None, camera: Camera) -> tuple[dict, float]:
    """The rows of one checkpoint, named by its head; also its pairs/s (geometric matcher)."""
    model, _ = load_model(checkpoint)
    model.compile()  # traced high level: the same decisions, faster
    name = f"NOPE ({model.conf.head} head)"
    model.conf.matcher = "hungarian"  # the paper's matcher
    paper, _ = nope_decisions(model, pairs)
    model.conf.matcher = "geometric"
    decisions, seconds = nope_decisions(model, pairs)
    learned = [Decisions(d.matches, d.overlap, d.extra_poses["learned"]) for d in paper]
    essential = [
        Decisions(d.matches, d.overlap, _essential(p, d.matches, camera))
        for p, d in zip(pairs, paper)
    ]
    methods = {
        f"{name}, paper: Hungarian + learned pose (collapsed)": learned,
        f"{name}, Hungarian + RANSAC pose": paper,
        f"{name}, Hungarian + essential matrix": essential,
        f"{name}, geometric matching": decisions,
    }
    return methods, len(pairs) / seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="dataset directory (its test split)")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    parser.add_argument(
        "--head-variant", help="a checkpoint with the other assignment head, for its rows"
    )
    parser.add_argument("--budget", type=int, help="teammate packet budget in bytes")
    parser.add_argument("--max-pairs", type=int)
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="200 pairs")
    args = parser.parse_args(argv)
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}"
    )
    dataset = Dataset(args.data, "test")
    count = min(200 if args.quick else args.max_pairs or len(dataset), len(dataset))
    model, state = load_model(args.checkpoint)
    books = list(checkpoint_codebooks(state).values())
    pairs, sizes = receive_all([dataset[k] for k in range(count)], args.budget, None, books)
    camera = Camera.from_config(WorldConfig())
    start = time.time()
    methods = appearance_methods(pairs, camera, update_geomatch(model, {})["alternatives"])
    nope, speed = nope_methods(pairs, args.checkpoint, camera)
    methods.update(nope)
    if args.head_variant:
        methods.update(nope_methods(pairs, args.head_variant, camera)[0])
    table = {name: score(pairs, decisions) for name, decisions in methods.items()}
    header = f"{'method':52s}" + "".join(f"{c[:12]:>13s}" for c in COLUMNS)
    print(f"{count} test pairs, teammate packets {np.mean(sizes):.0f} B on average")
    print(header)
    for name, row in table.items():
        print(f"{name:52s}" + "".join(f"{row[c]:13.3f}" for c in COLUMNS))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(
        json.dumps(
            {
                "pairs": count,
                "budget": args.budget,
                "packet_bytes_mean": float(np.mean(sizes)),
                "nope_pairs_per_s": speed,
                "seconds": time.time() - start,
                "methods": table,
            },
            indent=2,
            default=float,
        )
    )
    print(f"wrote {out / 'compare.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
