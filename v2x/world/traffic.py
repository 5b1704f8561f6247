"""Moving road users that follow lanes and sidewalks through the town's intersections.

Every agent drives along a directed road segment (node a to node b) at a lateral offset to
the right of the centre line; at the end of a segment it picks a next segment at random
(straight ahead more often than a turn, never a U-turn unless the road ends). The first
`connected_vehicles` cars carry the camera and the radio.
"""

from __future__ import annotations

import numpy as np

from v2x.world.config import WorldConfig
from v2x.world.town import (
    CLASS_ID,
    CLASS_SIZE,
    LANE_OFFSETS,
    SIDEWALK_OFFSET,
    Objects,
    Town,
    sample_groups,
)

# speed range (m/s) and lateral offset choices per moving class
MOTION = {
    "car": ((8.0, 14.0), LANE_OFFSETS),
    "truck": ((7.0, 11.0), LANE_OFFSETS),
    "bus": ((6.0, 10.0), (LANE_OFFSETS[1],)),
    "cyclist": ((4.0, 6.5), (6.9,)),
    "pedestrian": (
        (1.0, 1.7),
        (
            SIDEWALK_OFFSET - 1.0,
            SIDEWALK_OFFSET + 1.0,
            -SIDEWALK_OFFSET + 1.0,
            -SIDEWALK_OFFSET - 1.0,
        ),
    ),
}


class Traffic:
    def __init__(self, town: Town, config: WorldConfig, rng: np.random.Generator, first_id: int):
        self.town, self.rng = town, rng
        counts = {
            "car": config.moving_cars,
            "truck": config.trucks,
            "bus": config.buses,
            "cyclist": config.cyclists,
            "pedestrian": config.pedestrians,
        }
        classes, speeds, offsets = [], [], []
        for name, count in counts.items():
            (low, high), choices = MOTION[name]
            classes.append(np.full(count, CLASS_ID[name]))
            speeds.append(rng.uniform(low, high, count))
            offsets.append(rng.choice(np.array(choices), count))
        self.classes = np.concatenate(classes).astype(np.int64)
        self.speeds = np.concatenate(speeds)
        self.offsets = np.concatenate(offsets)
        n = len(self.classes)
        self.ids = first_id + np.arange(n, dtype=np.int64)
        self.groups = (
            np.concatenate([sample_groups(rng, c, 1) for c in self.classes]).astype(np.int64)
            if n
            else np.zeros(0, np.int64)
        )
        self.sizes = CLASS_SIZE[self.classes] * rng.uniform(0.9, 1.1, (n, 1)).astype(np.float32)
        edges = [(a, b) for a, b in town.edges] + [(b, a) for a, b in town.edges]
        pick = rng.integers(0, len(edges), n)
        self.from_node = np.array([edges[k][0] for k in pick], dtype=np.int64)
        self.to_node = np.array([edges[k][1] for k in pick], dtype=np.int64)
        self.progress = rng.uniform(0, 1, n) * self._lengths()
        self._place_convoys(config)

    def _place_convoys(self, config: WorldConfig) -> None:
        """Put some connected vehicles just behind or opposite another one, so that pairs
        with overlapping views occur as often as they do when vehicles meet in traffic."""
        rng = self.rng
        for k in range(1, config.connected_vehicles):
            if rng.random() >= config.convoy_fraction:
                continue
            leader = int(rng.integers(0, k))
            a, b = self.from_node[leader], self.to_node[leader]
            length = self._lengths()[leader]
            if rng.random() < 0.6:  # following in the same direction
                self.from_node[k], self.to_node[k] = a, b
                self.progress[k] = max(self.progress[leader] - rng.uniform(8.0, 45.0), 0.0)
            else:  # oncoming
                self.from_node[k], self.to_node[k] = b, a
                ahead = length - self.progress[leader] + rng.uniform(10.0, 60.0)
                self.progress[k] = min(ahead, length)

    def _lengths(self) -> np.ndarray:
        nodes = self.town.nodes
        return np.linalg.norm(nodes[self.to_node] - nodes[self.from_node], axis=1)

    def step(self, dt: float) -> None:
        self.progress += self.speeds * dt
        lengths = self._lengths()
        for k in np.flatnonzero(self.progress >= lengths).tolist():
            while self.progress[k] >= lengths[k]:
                self.progress[k] -= lengths[k]
                self._turn(k)
                lengths[k] = np.linalg.norm(
                    self.town.nodes[self.to_node[k]] - self.town.nodes[self.from_node[k]]
                )

    def _turn(self, k: int) -> None:
        here, came_from = int(self.to_node[k]), int(self.from_node[k])
        options = [n for n in self.town.neighbours[here] if n != came_from] or [came_from]
        heading = self.town.nodes[here] - self.town.nodes[came_from]
        straight = [
            n for n in options if np.dot(self.town.nodes[n] - self.town.nodes[here], heading) > 0
        ]
        weights = np.array([3.0 if n in straight else 1.0 for n in options])
        self.from_node[k] = here
        self.to_node[k] = options[int(self.rng.choice(len(options), p=weights / weights.sum()))]

    def poses(self, count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground positions [K x 2] and headings [K] of all agents, or of the first `count`
        (the connected vehicles' odometry needs only theirs, every step)."""
        agents = slice(None) if count is None else slice(0, count)
        start = self.town.nodes[self.from_node[agents]]
        direction = self.town.nodes[self.to_node[agents]] - start
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        right = np.stack([direction[:, 1], -direction[:, 0]], axis=1)
        progress, offsets = self.progress[agents], self.offsets[agents]
        xy = start + progress[:, None] * direction + offsets[:, None] * right
        return xy, np.arctan2(direction[:, 1], direction[:, 0])

    def objects(self) -> Objects:
        xy, yaws = self.poses()
        centres = np.concatenate([xy, self.sizes[:, 2:3] / 2], axis=1).astype(np.float64)
        return Objects(self.ids, self.classes, self.groups, centres, yaws, self.sizes)
