"""What memory can give the overlap decision: oracle trackers on a dataset of tracks.

    v2x bench tracking-ceiling [--quick] -- --data DIR [--split S] [--checkpoint CKPT]
                               [--max-tracks N]
    python -m bench.tracking_ceiling --data DIR [...] --out DIR

Every track's packets cross the codec and NOPE decides every frame, as in `v2x evaluate
--sequences` (v2x.track_evaluation). Two oracles then decide overlap with the TRUE pose,
as prior-guided matching does with a track's prediction (nope.tracking.gating, a pose
covariance of 0.3 m and 0.5 deg): the pair overlaps when a correspondence the gate allows
has a match probability of at least p.

- `from_first_frame`: the true pose at every frame, as if a perfect track existed from
  the start. It bounds what the network's match probabilities can verify with a prior.
- `from_first_right_fix`: the true pose only from the first frame whose single-frame
  pose is right (within 2 m and 5 deg) on; before it, the single-frame decision. No
  tracker fed by this matcher's fixes can know the pose earlier, so this bounds what
  memory alone can add to the single-frame method.

Also the share of overlapping frames before a track's first frame that shares k or more
objects (k = 2 to 5): frames that any method verifying k shared objects first must miss;
and the same when the k distinct objects may come over the last WINDOW_STEPS frames, as
multi-frame matching (nope.tracking.pooled) would gather them. Writes
DIR/tracking_ceiling.json.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bench.plots import print_machine, write_json
from nope import geometry
from nope.dataset import Dataset, DatasetError
from nope.odometry import se2_from_pose
from nope.sequence_metrics import pose_errors
from nope.tracking.decisions import guided_overlap
from v2x.outputs import OutputError, check_directory
from v2x.track_evaluation import load, predict_track, received_track

PROBABILITIES = (0.05, 0.01)
ORACLE_COVARIANCE = np.diag([0.3**2, 0.3**2, np.radians(0.5) ** 2])
RIGHT_POSE = (2.0, 5.0)  # m, deg: a single-frame pose this close is a right fix
WINDOW_STEPS = 10  # frames over which shared objects may add up (1 s)


def first_with(shared: list[set[int]], k: int, window: int) -> int:
    """The first frame whose last `window` frames share k distinct objects, or len."""
    for i in range(len(shared)):
        if len(set().union(*shared[max(0, i - window + 1) : i + 1])) >= k:
            return i
    return len(shared)


def gated_overlap(pair, probs: np.ndarray | None, min_probability: float) -> bool:
    """Does a correspondence the true pose allows have a match probability this high?"""
    prior = se2_from_pose(pair.relative_pose), ORACLE_COVARIANCE
    return guided_overlap(pair.ego, pair.mate, probs, prior, geometry.default_conf, min_probability)


def right_fix(pair, prediction) -> bool:
    if not (prediction.overlap and prediction.geometric_success):
        return False
    pe, re = pose_errors(prediction.pose, pair.relative_pose)
    return pe < RIGHT_POSE[0] and re < RIGHT_POSE[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a dataset of tracks (--sequences)")
    parser.add_argument("--split", default="train", help="default: train (never tune on test)")
    parser.add_argument("--checkpoint", help="default: the shipped model")
    parser.add_argument("--max-tracks", type=int)
    parser.add_argument("--quick", action="store_true", help="5 tracks")
    parser.add_argument("--out", default="out/bench", help="directory for tracking_ceiling.json")
    args = parser.parse_args(argv)
    try:
        out = check_directory(args.out, f"--out {args.out}") / "tracking_ceiling.json"
    except OutputError as error:
        print(f"tracking_ceiling: {error}", file=sys.stderr)
        return 2
    try:
        dataset = Dataset(args.data, args.split)
        next(dataset.tracks(), None)  # a dataset of pairs is refused here, not after the model
    except DatasetError as error:
        print(f"tracking_ceiling: {error}", file=sys.stderr)
        return 1
    tracks = dataset.tracks()
    limit = 5 if args.quick else args.max_tracks
    info = print_machine()
    model, book = load(args.checkpoint)
    frames = 0
    right = {"single_frame": 0}
    right.update({f"from_first_frame@{p}": 0 for p in PROBABILITIES})
    right.update({f"from_first_right_fix@{p}": 0 for p in PROBABILITIES})
    missed_before = {k: 0 for k in range(2, 6)}
    missed_in_window = {k: 0 for k in range(2, 6)}
    for index, track in enumerate(tracks):
        if limit is not None and index >= limit:
            break
        pairs, _, _ = received_track(track, None, book)
        predictions = predict_track(model, pairs)
        shared = [{int(p.ego_object_ids[i]) for i, _ in p.correspondences()} for p in pairs]
        for k in missed_before:
            first = first_with(shared, k, 1)
            missed_before[k] += sum(p.overlap for p in pairs[:first])
            first = first_with(shared, k, WINDOW_STEPS)
            missed_in_window[k] += sum(p.overlap for p in pairs[:first])
        fixed = False
        for pair, prediction in zip(pairs, predictions):
            fixed = fixed or right_fix(pair, prediction)
            right["single_frame"] += prediction.overlap == pair.overlap
            for p in PROBABILITIES:
                gated = gated_overlap(pair, prediction.match_probs, p)
                right[f"from_first_frame@{p}"] += gated == pair.overlap
                decided = gated if fixed else prediction.overlap
                right[f"from_first_right_fix@{p}"] += decided == pair.overlap
            frames += 1
    if not frames:
        print(f"tracking_ceiling: {args.data} has no {args.split} tracks", file=sys.stderr)
        return 1
    result = {
        "machine": info,
        "data": args.data,
        "split": args.split,
        "frames": frames,
        "overlap_accuracy": {name: count / frames for name, count in right.items()},
        "ceiling_if_k_shared_objects_are_needed_first": {
            str(k): 1.0 - missed / frames for k, missed in missed_before.items()
        },
        "window_steps": WINDOW_STEPS,
        "ceiling_if_k_shared_objects_are_needed_within_the_window": {
            str(k): 1.0 - missed / frames for k, missed in missed_in_window.items()
        },
    }
    for name, value in result["overlap_accuracy"].items():
        print(f"overlap accuracy, {name:28s} {value:.4f}")
    for k, value in result["ceiling_if_k_shared_objects_are_needed_first"].items():
        within = result["ceiling_if_k_shared_objects_are_needed_within_the_window"][k]
        print(
            f"ceiling if {k} shared objects must come first: {value:.4f} in one frame, "
            f"{within:.4f} within {WINDOW_STEPS} frames"
        )
    print(f"wrote {write_json(out, result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
