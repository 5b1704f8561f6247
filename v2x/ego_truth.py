"""The ego's ground truth: what it scores NOPE's predictions against (v2x.ego).

The ego keeps, for every step it observed, its own observation and a frozen `Snapshot` of
its world copy. A teammate's packet says when it was captured, so the snapshot of that step
gives the pair's ground truth (`ground_truth`):

- the teammate's true object ids come from `snapshot.detect(teammate)`, the same seeded
  detections the teammate made, in the same order; `packet.node_index` maps the nodes the
  codec kept back to them;
- a true match is an (ego node, teammate node) pair with the same object id (false
  positives have id -1 and match nothing); a pair overlaps when it has a true match, over
  the nodes the model actually sees;
- the true relative pose is the teammate's pose in the ego's frame, from
  `vehicle_pose` of both at that step.

With the team layer (v2x.ego_team), `team_truth` gives each team frame's truth: every
teammate's true pose in the ego frame, and which members a path of truly overlapping
views (over the nodes that arrived) joins to the ego.

`score` compares one prediction with its truth: the match counts and, where both say the
views overlap, the pose errors. The ego process (v2x.ego) does the receiving, pairing and
bookkeeping around them; what a pair is scored against is this module's alone.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from codec import Packet
from nope.dataset import true_correspondences
from nope.geometry import rotation_error_deg, translation_error
from nope.metrics import MatchCounts
from nope.pose import relative_pose
from v2x.world import Observation, World
from v2x.world.sensor import Detections


class Snapshot:
    """A frozen copy of the world at one step, for `detect` and `vehicle_pose` later.

    World caches the objects and the vehicle poses of the current step (both freshly built
    arrays) until the next step(); a shallow copy taken with those caches filled keeps
    them, and its step index, while the original moves on. Never step the copy: it shares
    the traffic state with the original. Each vehicle's detections are made once: the
    pairs' truth and the team layer's both ask for them. tests/test_ego_truth.py checks
    that a snapshot detects exactly what a fresh world stepped to the same step detects.
    """

    def __init__(self, world: World) -> None:
        world.objects()
        world.vehicle_state(0)
        self._world = copy.copy(world)
        self.step_index = world.step_index
        self._found: dict[int, Detections] = {}

    def detect(self, vehicle: int) -> Detections:
        if vehicle not in self._found:
            self._found[vehicle] = self._world.detect(vehicle)
        return self._found[vehicle]

    def vehicle_pose(self, vehicle: int) -> np.ndarray:
        return self._world.vehicle_pose(vehicle)


@dataclass
class Truth:
    matches: np.ndarray  # [K x 2] (ego node, teammate node) of the same object
    overlap: bool
    pose: np.ndarray  # [7] teammate pose in the ego frame


def ground_truth(
    past: Snapshot, own: Observation, mate: int, packet: Packet, max_nodes: int
) -> Truth | None:
    """Truth for one pair at the snapshot's step; None when the packet does not fit it.

    A packet whose original node count differs from the teammate's detections at that step
    did not come from this world (another seed or config, or a forged sender id).
    """
    found = past.detect(mate)
    if len(found.ids) != packet.original_num_nodes:
        return None
    mate_ids = np.asarray(found.ids)[packet.node_index][:max_nodes]
    ego_ids = np.asarray(own.object_ids)[:max_nodes]  # the model sees the first max_nodes
    same = (ego_ids[:, None] == mate_ids[None, :]) & (ego_ids[:, None] >= 0)
    matches = np.argwhere(same).astype(np.int64).reshape(-1, 2)
    pose = relative_pose(past.vehicle_pose(own.vehicle), past.vehicle_pose(mate))
    return Truth(matches, bool(len(matches)), pose)


@dataclass
class Score:
    """One prediction against its truth."""

    counts: MatchCounts  # the predicted matches against the true ones
    pe_m: float | None  # position error; None unless both overlap and the pose is finite
    re_deg: float | None  # rotation error, likewise


def score(truth: Truth, matches: np.ndarray, overlap: bool, pose: np.ndarray) -> Score:
    """Score a prediction (its matches [K x 2], overlap decision and pose [7]) on `truth`."""
    counts = MatchCounts()
    counts.add(matches, truth.matches)
    pe = re = None
    if truth.overlap and overlap and np.isfinite(pose).all():
        pe = float(translation_error(pose, truth.pose))
        re = float(rotation_error_deg(pose, truth.pose))
    return Score(counts, pe, re)


def team_truth(
    past: Snapshot, own: Observation, packets: dict[int, Packet], members: list[int]
) -> tuple[dict[int, np.ndarray], set[int]]:
    """The team layer's truth at the snapshot's step (v2x.ego_team): the true pose [7] in
    the ego frame of every teammate with a packet of that step or among `members`, and the
    members a path of truly overlapping views joins to the ego, over the nodes that
    arrived (a packet that does not fit the snapshot joins nothing)."""
    here = past.vehicle_pose(own.vehicle)
    poses = {m: relative_pose(here, past.vehicle_pose(m)) for m in sorted({*packets, *members})}
    ids = {own.vehicle: np.asarray(own.object_ids)}
    for mate, packet in packets.items():
        found = past.detect(mate)
        if len(found.ids) == packet.original_num_nodes:
            ids[mate] = np.asarray(found.ids)[packet.node_index]
    return poses, joined_members(own.vehicle, ids)


def joined_members(ego: int, ids: dict[int, np.ndarray]) -> set[int]:
    """Members a path of overlapping views joins to the ego: ids[m] are the true object ids
    of member m's nodes (what arrived)."""
    members = sorted(ids)
    seen, frontier = {ego}, [ego]
    while frontier:
        node = frontier.pop()
        for other in members:
            if other not in seen and len(true_correspondences(ids[node], ids[other])):
                seen.add(other)
                frontier.append(other)
    return seen
