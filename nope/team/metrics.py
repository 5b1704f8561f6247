"""Metrics of the ego over a team: what it knew of each teammate at every frame.

The same metrics judge the pairwise method (the ego's own tracks only) and the team
method, on the same frames:

- pose_availability: over the frames where a path of overlapping views joins a teammate to
  the ego, the share with a pose within 2 m and 5 deg of the truth (per_teammate: the same
  for each teammate);
- pose_availability_from_first: the same over every frame from a teammate's first such
  frame on, joined or not (the emulator's tracking figure, for teammates that may drive
  out of everyone's sight);
- pe_median_m, re_median_deg: over every frame with a pose;
- false_pose_rate: share of the poses given that are more than 5 m off;
- poses_direct, poses_through, poses_none: of the frames counted by pose_availability, the
  share with a pose the ego holds itself (a track of its own, fused with the team's), one
  that came only through other teammates, and none.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nope.sequence_metrics import FALSE_TRACK_M, GOOD_POSE_DEG, GOOD_POSE_M

KEYS = (
    "pose_availability",
    "pose_availability_from_first",
    "false_pose_rate",
    "pe_median_m",
    "re_median_deg",
    "poses_direct",
    "poses_through",
    "poses_none",
    "teammates",
    "frames",
)


@dataclass(frozen=True)
class MemberFrame:
    """One teammate at one frame, under one method."""

    scene: int
    member: int
    step: int
    joined: bool  # a path of overlapping views joins it to the ego now
    pe_m: float | None  # None without a pose
    re_deg: float | None
    direct: bool  # the pose is the ego's own (else it came through others)

    @property
    def good(self) -> bool:
        return self.pe_m is not None and self.pe_m <= GOOD_POSE_M and self.re_deg <= GOOD_POSE_DEG


def _share(count: int, total: int) -> float | None:
    return count / total if total else None


def team_metrics(frames: Sequence[MemberFrame]) -> dict:
    """The metrics above, with `per_teammate` {"scene/member": availability}."""
    by_member: dict[tuple[int, int], list[MemberFrame]] = defaultdict(list)
    for frame in frames:
        by_member[(frame.scene, frame.member)].append(frame)
    counted, from_first, per_teammate = [], [], {}
    for (scene, member), own in sorted(by_member.items()):
        own.sort(key=lambda f: f.step)
        first = next((k for k, f in enumerate(own) if f.joined), None)
        if first is None:
            continue
        joined = [f for f in own if f.joined]
        counted.extend(joined)
        from_first.extend(own[first:])
        per_teammate[f"{scene}/{member}"] = sum(f.good for f in joined) / len(joined)
    posed = [f for f in frames if f.pe_m is not None]
    with_pose = [f for f in counted if f.pe_m is not None]
    return {
        "pose_availability": _share(sum(f.good for f in counted), len(counted)),
        "pose_availability_from_first": _share(sum(f.good for f in from_first), len(from_first)),
        "false_pose_rate": _share(sum(f.pe_m > FALSE_TRACK_M for f in posed), len(posed)),
        "pe_median_m": float(np.median([f.pe_m for f in posed])) if posed else None,
        "re_median_deg": float(np.median([f.re_deg for f in posed])) if posed else None,
        "poses_direct": _share(sum(f.direct for f in with_pose), len(counted)),
        "poses_through": _share(sum(not f.direct for f in with_pose), len(counted)),
        "poses_none": _share(len(counted) - len(with_pose), len(counted)),
        "teammates": len(per_teammate),
        "frames": len(counted),
        "per_teammate": per_teammate,
    }
