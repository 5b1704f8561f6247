"""Team scenes: every member of a team of connected vehicles, step by step, as received.

A scene is `steps` consecutive world steps (10 Hz) of connected vehicles 0 .. N-1 of one
town, vehicle 0 the ego, as in `v2x emulate --vehicles N`. At every step it holds each
member's odometry and true pose, the ego's own graph as observed, and every teammate's
graph and odometry after the codec, at the budget the channel gives N senders (the
shaper's auto_budget at 7.2 Mbit/s). Object ids of what arrived give the truth of which
views overlap (v2x.ego_truth.joined_members). `v2x bench team` judges the ego on such
scenes (v2x.team_evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import codec
from nope.graph import ObservationGraph
from nope.odometry import Odometry
from v2x.over_codec import as_registry
from v2x.shaper import DEFAULT_RATE_BPS, auto_budget
from v2x.world import World, WorldConfig

EGO = 0  # the ego is connected vehicle 0


@dataclass(frozen=True)
class MemberView:
    """One member at one step, as the ego has it."""

    graph: ObservationGraph  # the ego's own graph, or a teammate's after the codec
    object_ids: np.ndarray  # [N] world object id per node that arrived, -1 false positive
    odometry: Odometry  # the ego's own, or as decoded from the teammate's packet
    pose: np.ndarray  # [7] true pose in the world frame (never sent)
    packet_bytes: int  # 0 for the ego


@dataclass(frozen=True)
class TeamStep:
    step: int
    members: list[MemberView]  # index = vehicle


@dataclass(frozen=True)
class TeamScene:
    seed: int
    vehicles: int
    budget: int  # bytes per packet
    steps: list[TeamStep]


def team_budget(vehicles: int, hz: float) -> int:
    """Bytes per packet when `vehicles` senders share the channel at `hz`."""
    return auto_budget(DEFAULT_RATE_BPS, hz, vehicles)


def simulate_scene(
    config: WorldConfig,
    seed: int,
    vehicles: int,
    steps: int,
    warmup_steps: int,
    book=None,
) -> TeamScene:
    """`steps` steps of vehicles 0 .. vehicles-1 of the town of `seed`, after
    `warmup_steps`; teammates' graphs cross the codec with codebooks `book`."""
    if not 2 <= vehicles <= config.connected_vehicles:
        raise ValueError(
            f"a team of {vehicles} needs 2 .. {config.connected_vehicles} connected vehicles"
        )
    budget = team_budget(vehicles, config.hz)
    registry = as_registry(book)
    world = World(config, seed)
    try:
        world.step(warmup_steps)
        out = []
        for _ in range(steps):
            members = []
            for v in range(vehicles):
                seen = world.observe(v)
                odometry = world.odometry(v)
                if v == EGO:
                    members.append(MemberView(seen.graph, seen.object_ids, odometry, seen.pose, 0))
                    continue
                packet = codec.encode(
                    seen.graph,
                    budget=budget,
                    sender_id=v,
                    timestamp_ns=seen.timestamp_ns,
                    codebook=book,
                    odometry=odometry,
                )
                decoded = codec.decode(packet, codebooks=registry)
                ids = np.asarray(seen.object_ids)[decoded.node_index]
                members.append(
                    MemberView(decoded.graph, ids, decoded.odometry, seen.pose, len(packet))
                )
            out.append(TeamStep(world.step_index, members))
            world.step()
        return TeamScene(seed, vehicles, budget, out)
    finally:
        world.close()
