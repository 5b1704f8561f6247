"""Baselines and NOPE on the same test pairs, through the same codec: one comparison table.

    python -m bench.compare --data DIR [--checkpoint CKPT] [--dustbin CKPT] [--budget B]
                            [--max-pairs N] --out DIR

Methods: appearance-only Hungarian matching with rigid RANSAC; the paper's procedure for
its graph-matching baselines (object centres in the image, essential matrix with RANSAC
and decomposition, scale taken from the ground truth because monocular geometry cannot
recover it) on appearance matches and on NOPE's matches; the paper-faithful NOPE (learned
pose only); NOPE with the geometric pose; and, given its checkpoint, the
SuperGlue/LightGlue-style dustbin head on the same encoder.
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

from nope.baselines import appearance_matches, essential_matrix_pose, geometric_pose
from nope.dataset import Dataset
from nope.evaluate import HEADLINE_METRICS, Decisions, nope_decisions, score
from nope.inference import load_model
from v2x.over_codec import codebook_from_state, receive_all
from v2x.world import WorldConfig
from v2x.world.sensor import Camera

APPEARANCE_THRESHOLD = 0.45  # the best threshold of the appearance floor on the test split
COLUMNS = HEADLINE_METRICS


def appearance_methods(pairs, camera: Camera) -> dict[str, list[Decisions]]:
    ransac, essential = [], []
    for pair in pairs:
        matches, scores = appearance_matches(pair.ego, pair.mate, APPEARANCE_THRESHOLD)
        overlap = len(matches) > 0
        ransac.append(
            Decisions(matches, overlap, geometric_pose(pair.ego, pair.mate, matches, scores))
        )
        essential.append(Decisions(matches, overlap, _essential(pair, matches, camera)))
    return {"appearance + rigid RANSAC": ransac, "appearance + essential matrix": essential}


def _essential(pair, matches: np.ndarray, camera: Camera) -> np.ndarray | None:
    distance = float(np.linalg.norm(pair.relative_pose[:3]))
    return essential_matrix_pose(
        pair.ego, pair.mate, matches, camera.K, camera.mount_height, true_distance=distance
    )


def nope_methods(
    pairs, checkpoint: str | None, camera: Camera, prefix: str = "NOPE"
) -> tuple[dict[str, list[Decisions]], float]:
    model, _ = load_model(checkpoint)
    decisions, seconds = nope_decisions(model, pairs)
    learned = [Decisions(d.matches, d.overlap, d.extra_poses["learned"]) for d in decisions]
    essential = [
        Decisions(d.matches, d.overlap, _essential(p, d.matches, camera))
        for p, d in zip(pairs, decisions)
    ]
    methods = {
        f"{prefix} (paper: learned pose)": learned,
        f"{prefix} + geometric pose": decisions,
        f"{prefix} matches + essential matrix": essential,
    }
    return methods, len(pairs) / seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="dataset directory (its test split)")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    parser.add_argument("--dustbin", help="checkpoint of the dustbin-head variant")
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
    _, state = load_model(args.checkpoint)
    book = codebook_from_state(state["codebook"]) if "codebook" in state else None
    pairs, sizes = receive_all([dataset[k] for k in range(count)], args.budget, None, book)
    camera = Camera.from_config(WorldConfig())
    start = time.time()
    methods = appearance_methods(pairs, camera)
    nope, speed = nope_methods(pairs, args.checkpoint, camera)
    methods.update(nope)
    if args.dustbin:
        methods.update(nope_methods(pairs, args.dustbin, camera, prefix="dustbin head")[0])
    table = {name: score(pairs, decisions) for name, decisions in methods.items()}
    header = f"{'method':40s}" + "".join(f"{c[:12]:>13s}" for c in COLUMNS)
    print(f"{count} test pairs, teammate packets {np.mean(sizes):.0f} B on average")
    print(header)
    for name, row in table.items():
        print(f"{name:40s}" + "".join(f"{row[c]:13.3f}" for c in COLUMNS))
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
