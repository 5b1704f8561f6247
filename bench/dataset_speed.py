"""Dataset generation speed at the paper's scale (30,277 pairs; target at most 120 s).

python -m bench.dataset_speed --out DIR [--pairs N] [--workers W] [--world W] [--quick]

--world as for `v2x dataset` (builtin, sumo:NAME, sumo:PATH.sumocfg); the JSON is
dataset_speed.json for the built-in world, dataset_speed-<name>.json for another.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from v2x.pairs import generate
from v2x.world import DatasetConfig

PAPER_PAIRS = 30_277
TARGET_SECONDS = 120.0
TARGET_SECONDS_SUMO = 180.0  # SUMO worlds step a traffic simulation, and warm it up per town


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--pairs", type=int, default=PAPER_PAIRS)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--world", default="builtin", help="as for `v2x dataset --world`")
    parser.add_argument("--quick", action="store_true", help="1,000 pairs")
    args = parser.parse_args(argv)
    pairs = 1_000 if args.quick else args.pairs
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}"
    )
    scratch = Path(tempfile.mkdtemp(prefix="v2x-dataset-speed-"))
    try:
        start = time.perf_counter()
        config = DatasetConfig()
        config.world.backend = args.world
        path = generate(config, scratch / "data", pairs, args.seed, workers=args.workers)
        seconds = time.perf_counter() - start
        size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    scaled = seconds * PAPER_PAIRS / pairs
    target = TARGET_SECONDS if args.world == "builtin" else TARGET_SECONDS_SUMO
    result = {
        "world": args.world,
        "pairs": pairs,
        "workers": args.workers,
        "seconds": seconds,
        "pairs_per_s": pairs / seconds,
        "bytes_on_disk": size,
        "seconds_at_paper_scale": scaled,
        "target_seconds": target,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "" if args.world == "builtin" else "-" + args.world.split(":")[-1].replace("/", "_")
    (out / f"dataset_speed{name}.json").write_text(json.dumps(result, indent=2))
    print(
        f"{pairs} pairs in {seconds:.1f} s ({pairs / seconds:.0f} pairs/s, "
        f"{size / 1e6:.0f} MB on disk) with {args.workers} workers; "
        f"{PAPER_PAIRS} pairs: {scaled:.0f} s (target {target:.0f} s)"
    )
    return 0 if scaled <= target else 1


if __name__ == "__main__":
    sys.exit(main())
