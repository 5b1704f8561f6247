"""Metrics of a method over tracks: what it decided at every step of every track.

A track is consecutive steps (10 Hz) of one (ego, teammate) couple (nope.dataset.Track).
The same metrics judge the single-frame method and the tracker, on the same frames:

- overlap_accuracy: share of frames whose overlap decision equals the truth;
- nda: share of the truly non-overlapping frames declared non-overlapping;
- pose_availability: from each track's first fix on (its first frame with a pose), the
  share of frames with a pose within 2 m and 5 deg of the truth;
- pe_median_m, re_median_deg: over every frame that has a pose;
- false_track_rate: share of the frames with a pose the method stands behind (a confirmed
  track, or any single-frame pose) that is more than 5 m off;
- time_to_first_fix_s: median over the tracks that get a fix, from the track's start;
- tracks, tracks_with_fix, frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nope.geometry import rotation_error_deg, translation_error

GOOD_POSE_M = 2.0  # a pose within 2 m and 5 deg counts as available
GOOD_POSE_DEG = 5.0
FALSE_TRACK_M = 5.0  # a confident pose farther off than this is a false track
KEYS = (
    "overlap_accuracy",
    "nda",
    "pose_availability",
    "pe_median_m",
    "re_median_deg",
    "false_track_rate",
    "time_to_first_fix_s",
    "tracks",
    "tracks_with_fix",
    "frames",
)


def pose_errors(pose: np.ndarray | None, truth: np.ndarray) -> tuple[float | None, float | None]:
    """(position error m, rotation error deg) of a [7] pose; (None, None) without one."""
    if pose is None or not np.all(np.isfinite(pose)):
        return None, None
    return float(translation_error(pose, truth)), float(rotation_error_deg(pose, truth))


@dataclass
class Frame:
    """One step of one track, as one method saw it."""

    track: int
    seconds: float  # since the track's first step
    overlap_true: bool
    overlap: bool  # the method's decision
    pe_m: float | None  # position error of its pose, None without a pose
    re_deg: float | None  # rotation error of its pose
    confident: bool = True  # the method stands behind this pose (a confirmed track)

    @property
    def has_pose(self) -> bool:
        return self.pe_m is not None

    @property
    def good_pose(self) -> bool:
        return self.has_pose and self.pe_m <= GOOD_POSE_M and self.re_deg <= GOOD_POSE_DEG


def _share(flags: Sequence[bool]) -> float | None:
    return float(np.mean(flags)) if len(flags) else None


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


def sequence_metrics(frames: Sequence[Frame]) -> dict[str, float | int | None]:
    """The KEYS over `frames` (any order); None where a figure has nothing to count."""
    by_track: dict[int, list[Frame]] = {}
    for frame in frames:
        by_track.setdefault(frame.track, []).append(frame)
    after_fix, first_fix = [], []
    for track in by_track.values():
        track.sort(key=lambda f: f.seconds)
        fixed = [k for k, f in enumerate(track) if f.has_pose]
        if fixed:
            first_fix.append(track[fixed[0]].seconds - track[0].seconds)
            after_fix.extend(f.good_pose for f in track[fixed[0] :])
    posed = [f for f in frames if f.has_pose]
    confident = [f for f in posed if f.confident]
    return {
        "overlap_accuracy": _share([f.overlap == f.overlap_true for f in frames]),
        "nda": _share([not f.overlap for f in frames if not f.overlap_true]),
        "pose_availability": _share(after_fix),
        "pe_median_m": _median([f.pe_m for f in posed]),
        "re_median_deg": _median([f.re_deg for f in posed]),
        "false_track_rate": _share([f.pe_m > FALSE_TRACK_M for f in confident]),
        "time_to_first_fix_s": _median(first_fix),
        "tracks": len(by_track),
        "tracks_with_fix": len(first_fix),
        "frames": len(frames),
    }
