"""Difficulty floor: correspondence F1 of matching by appearance alone.

Cosine similarity of the features, thresholded Hungarian assignment, and the threshold
that is best on the evaluated split itself (an optimistic choice for the baseline). The
world is hard enough when even this optimistic F1 stays at or below 0.60.

    python -m bench.appearance_floor --data DIR [--split test] --out DIR
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nope.baselines import appearance_similarity
from nope.dataset import Dataset
from nope.matching import hungarian_matches
from nope.metrics import MatchCounts

FLOOR_MAX_F1 = 0.60


def sweep(dataset: Dataset, thresholds: np.ndarray) -> list[MatchCounts]:
    counts = [MatchCounts() for _ in thresholds]
    for pair in dataset:
        similarity = appearance_similarity(pair.ego, pair.mate)
        true = pair.correspondences()
        for t, count in zip(thresholds, counts):
            count.add(hungarian_matches(similarity, t)[0], true)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="dataset directory (default: generate one)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="small generated dataset")
    args = parser.parse_args(argv)
    print(
        f"machine: {platform.platform()}, {platform.processor() or 'cpu'}, "
        f"python {platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as scratch:
        data = args.data
        if data is None:
            from v2x.pairs import generate
            from v2x.world import DatasetConfig

            pairs = 400 if args.quick else 10_000
            config = DatasetConfig()
            config.sampling.test_fraction = 0.3
            data = generate(config, Path(scratch) / "floor", pairs, seed=7, workers=2)
            print(f"generated {pairs} pairs (seed 7, default world) in {data}")
        dataset = Dataset(data, args.split)
        start = time.time()
        thresholds = np.round(np.arange(0.30, 1.0, 0.025), 3)
        counts = sweep(dataset, thresholds)
    best = int(np.argmax([c.f1 for c in counts]))
    print(f"{'tau':>6} {'precision':>9} {'recall':>7} {'f1':>6}")
    for t, c in zip(thresholds, counts):
        marker = "  <- best" if t == thresholds[best] else ""
        print(f"{t:6.3f} {c.precision:9.3f} {c.recall:7.3f} {c.f1:6.3f}{marker}")
    result = {
        "pairs": len(dataset),
        "split": args.split,
        "best_threshold": float(thresholds[best]),
        **counts[best].as_dict(),
        "floor_max_f1": FLOOR_MAX_F1,
        "sweep": [{"threshold": float(t), **c.as_dict()} for t, c in zip(thresholds, counts)],
        "seconds": time.time() - start,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "appearance_floor.json").write_text(json.dumps(result, indent=2))
    verdict = "within" if result["f1"] <= FLOOR_MAX_F1 else "ABOVE"
    print(
        f"appearance-only F1 {result['f1']:.3f} at tau {result['best_threshold']} on "
        f"{len(dataset)} {args.split} pairs: {verdict} the {FLOOR_MAX_F1} floor"
    )
    return 0 if result["f1"] <= FLOOR_MAX_F1 else 1


if __name__ == "__main__":
    sys.exit(main())
