"""The static town: a road grid with intersections, lanes, sidewalks, building blocks and
street furniture.

World frame: x east, y north, z up, metres. Roads run along grid lines; a road is
`2 * ROAD_HALF_WIDTH` wide from curb to curb (a parking strip and two lanes each way,
right-hand traffic), with a sidewalk of `SIDEWALK_WIDTH` on each side. Buildings fill the
blocks between sidewalks and are axis-aligned boxes, which keeps occlusion tests exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from v2x.world.config import WorldConfig

# Object classes, their 3D box size (length, width, height in metres) and look-alike classes
# a detector may confuse them with.
CLASSES = (
    "car",
    "truck",
    "bus",
    "cyclist",
    "pedestrian",
    "traffic_light",
    "traffic_sign",
    "pole",
    "tree",
    "bin",
)
CLASS_ID = {name: i for i, name in enumerate(CLASSES)}
CLASS_SIZE = np.array(
    [
        [4.5, 1.8, 1.5],
        [8.0, 2.5, 3.2],
        [12.0, 2.6, 3.2],
        [1.8, 0.6, 1.7],
        [0.5, 0.5, 1.75],
        [0.4, 0.4, 4.5],
        [0.1, 0.7, 2.5],
        [0.3, 0.3, 7.0],
        [3.0, 3.0, 6.0],
        [0.6, 0.6, 1.1],
    ],
    dtype=np.float32,
)
CONFUSABLE = {0: 1, 1: 2, 2: 1, 3: 4, 4: 3, 5: 7, 7: 5, 6: 9, 9: 6, 8: 7}

# Look-alike groups per class: instances of one group share their look (same make and
# colour, same sign type). Few groups with skewed popularity make look-alikes common.
GROUPS_PER_CLASS = (24, 6, 2, 6, 30, 1, 6, 2, 4, 2)

ROAD_HALF_WIDTH = 9.0  # curb offset from the road centre line
LANE_OFFSETS = (1.75, 5.25)  # lane centres right of the centre line
PARKING_OFFSET = 8.0
SIDEWALK_WIDTH = 4.0
SIDEWALK_OFFSET = ROAD_HALF_WIDTH + SIDEWALK_WIDTH / 2


@dataclass
class Objects:
    """A set of world objects as parallel arrays, one row per object."""

    ids: np.ndarray  # [K] int64, unique in the world
    classes: np.ndarray  # [K] int64 index into CLASSES
    groups: np.ndarray  # [K] int64 look-alike group, unique across classes
    centres: np.ndarray  # [K x 3] float64 box centre in the world frame
    yaws: np.ndarray  # [K] float64 heading (the box's length axis)
    sizes: np.ndarray  # [K x 3] float32 length, width, height

    @staticmethod
    def concat(parts: list[Objects]) -> Objects:
        return Objects(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("ids", "classes", "groups", "centres", "yaws", "sizes")
            )
        )

    def __len__(self) -> int:
        return len(self.ids)


def group_offset(class_id: int) -> int:
    return int(sum(GROUPS_PER_CLASS[:class_id]))


def sample_groups(rng: np.random.Generator, class_id: int, count: int) -> np.ndarray:
    """Zipf-like popularity: a few makes and sign types dominate, as on real streets."""
    n = GROUPS_PER_CLASS[class_id]
    weights = 1.0 / np.arange(1, n + 1) ** 0.8
    return group_offset(class_id) + rng.choice(n, size=count, p=weights / weights.sum())


def placed_objects(
    rng: np.random.Generator, class_id: int, xy: np.ndarray, yaws: np.ndarray
) -> Objects:
    """Objects of one class standing at ground points [K x 2] with headings [K], sized and
    grouped at random (ids left 0 for the caller)."""
    count = len(xy)
    size = np.repeat(CLASS_SIZE[class_id][None], count, axis=0)
    size = size * rng.uniform(0.9, 1.1, (count, 1)).astype(np.float32)
    centres = np.concatenate([xy, size[:, 2:3] / 2], axis=1).astype(np.float64)
    return Objects(
        np.zeros(count, dtype=np.int64),
        np.full(count, class_id, dtype=np.int64),
        sample_groups(rng, class_id, count),
        centres,
        yaws.astype(np.float64),
        size,
    )


class Town:
    """Road graph, buildings and static objects of one town, built from a seed."""

    def __init__(self, config: WorldConfig, seed: int):
        self.config = config
        self.seed = seed
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
        gap = 2 * (ROAD_HALF_WIDTH + SIDEWALK_WIDTH)
        blocks_x = rng.uniform(config.block_min_m, config.block_max_m, config.blocks_x)
        blocks_y = rng.uniform(config.block_min_m, config.block_max_m, config.blocks_y)
        # road centre lines; blocks lie between consecutive lines
        self.road_x = np.concatenate([[0.0], np.cumsum(blocks_x + gap)])
        self.road_y = np.concatenate([[0.0], np.cumsum(blocks_y + gap)])
        self._build_graph()
        self.buildings = self._build_buildings(rng)  # [B x 5] x0, y0, x1, y1, height
        self.static = self._build_static(rng)

    # road graph ---------------------------------------------------------------------------
    def _build_graph(self) -> None:
        nx, ny = len(self.road_x), len(self.road_y)
        gx, gy = np.meshgrid(self.road_x, self.road_y, indexing="ij")
        self.nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)  # [I x 2]
        self.neighbours: list[list[int]] = [[] for _ in range(nx * ny)]
        for i in range(nx):
            for j in range(ny):
                k = i * ny + j
                if i + 1 < nx:
                    self.neighbours[k].append(k + ny)
                    self.neighbours[k + ny].append(k)
                if j + 1 < ny:
                    self.neighbours[k].append(k + 1)
                    self.neighbours[k + 1].append(k)
        self.edges = [(a, b) for a in range(len(self.nodes)) for b in self.neighbours[a] if a < b]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        margin = ROAD_HALF_WIDTH + SIDEWALK_WIDTH
        return (-margin, -margin, self.road_x[-1] + margin, self.road_y[-1] + margin)

    def _build_buildings(self, rng: np.random.Generator) -> np.ndarray:
        config, inset = self.config, ROAD_HALF_WIDTH + SIDEWALK_WIDTH
        boxes, self.parks = [], []
        for i in range(len(self.road_x) - 1):
            for j in range(len(self.road_y) - 1):
                x0, x1 = self.road_x[i] + inset, self.road_x[i + 1] - inset
                y0, y1 = self.road_y[j] + inset, self.road_y[j + 1] - inset
                if rng.random() < config.park_fraction:
                    self.parks.append((x0, y0, x1, y1))
                    continue
                # split the block along its long side into 1 to 3 buildings with alleys
                parts = int(rng.integers(1, 4))
                long_x = (x1 - x0) >= (y1 - y0)
                lo, hi = (x0, x1) if long_x else (y0, y1)
                cuts = np.sort(rng.uniform(lo, hi, parts - 1))
                edges = np.concatenate([[lo], cuts, [hi]])
                for a, b in zip(edges[:-1], edges[1:]):
                    alley = rng.uniform(0.0, 6.0) if parts > 1 else 0.0
                    a2, b2 = a + alley / 2, b - alley / 2
                    if b2 - a2 < 8.0:
                        continue
                    height = rng.uniform(config.building_min_height_m, config.building_max_height_m)
                    box = (a2, y0, b2, y1) if long_x else (x0, a2, x1, b2)
                    boxes.append((*box, height))
        return np.array(boxes, dtype=np.float64).reshape(-1, 5)

    # static objects -----------------------------------------------------------------------
    def _build_static(self, rng: np.random.Generator) -> Objects:
        config = self.config
        parts: list[Objects] = []

        def along_curbs(
            spacing: float, offset: float, class_id: int, jitter: float, keep: float = 1.0
        ) -> None:
            """Place objects along both sides of every road segment at a lateral offset."""
            points, yaws = [], []
            for a, b in self.edges:
                start, end = self.nodes[a], self.nodes[b]
                direction = (end - start) / np.linalg.norm(end - start)
                normal = np.array([-direction[1], direction[0]])
                clear = ROAD_HALF_WIDTH + SIDEWALK_WIDTH  # keep intersections free
                length = np.linalg.norm(end - start) - 2 * clear
                count = max(int(length // spacing), 0)
                for side in (-1.0, 1.0):
                    s = clear + (np.arange(count) + 0.5) * spacing
                    s = s + rng.uniform(-jitter, jitter, count)
                    s = s[rng.random(count) < keep]
                    points.append(start + s[:, None] * direction + side * offset * normal)
                    yaws.append(
                        np.full(
                            len(s),
                            np.arctan2(direction[1], direction[0]) + (np.pi if side < 0 else 0.0),
                        )
                    )
            xy = np.concatenate(points)
            parts.append(placed_objects(rng, class_id, xy, np.concatenate(yaws)))

        def per_100m(rate: float) -> float:
            return 100 / max(rate, 1e-6)

        # class, spacing (m), lateral offset from the lane centre (m), jitter (m), share kept
        curb_rows = [
            ("pole", config.lamp_spacing_m, ROAD_HALF_WIDTH + 0.5, 1.0, 1.0),
            ("traffic_sign", per_100m(config.sign_rate_per_100m), ROAD_HALF_WIDTH + 0.8, 15.0, 0.8),
            ("tree", per_100m(config.tree_rate_per_100m), ROAD_HALF_WIDTH + 2.6, 4.0, 0.7),
            ("bin", per_100m(config.bin_rate_per_100m), ROAD_HALF_WIDTH + 3.3, 20.0, 0.7),
            ("car", 6.0, PARKING_OFFSET, 0.3, config.parked_car_probability),  # parked
        ]
        for name, spacing, offset, jitter, keep in curb_rows:
            along_curbs(spacing, offset, CLASS_ID[name], jitter, keep)
        # traffic lights on the four corners of intersections with three or more roads
        corners = []
        for k, node in enumerate(self.nodes):
            if len(self.neighbours[k]) >= 3:
                d = ROAD_HALF_WIDTH + 0.6
                corners += [node + (sx * d, sy * d) for sx in (-1, 1) for sy in (-1, 1)]
        if corners:
            xy = np.array(corners)
            parts.append(
                placed_objects(
                    rng, CLASS_ID["traffic_light"], xy, rng.uniform(-np.pi, np.pi, len(xy))
                )
            )
        for x0, y0, x1, y1 in self.parks:  # about one tree per 200 m2 of park
            count = int(rng.poisson((x1 - x0) * (y1 - y0) / 200.0))
            xy = rng.uniform((x0, y0), (x1, y1), (count, 2))
            parts.append(
                placed_objects(rng, CLASS_ID["tree"], xy, rng.uniform(-np.pi, np.pi, count))
            )
        objects = Objects.concat(parts)
        objects.ids = np.arange(len(objects), dtype=np.int64)
        return objects

    # drawing (v2x.world.render, v2x.birds_eye); v2x.world.sumo_town has the same two
    def ground(self) -> list[tuple[str, np.ndarray]]:
        """("sidewalk" or "road", ground polygon [P x 2]) to draw, sidewalks under roads."""
        half = ROAD_HALF_WIDTH + SIDEWALK_WIDTH
        out = []
        for a, b in self.edges:
            p, q = self.nodes[a], self.nodes[b]
            for kind, reach in (("sidewalk", half), ("road", ROAD_HALF_WIDTH)):
                (x0, y0), (x1, y1) = np.minimum(p, q) - reach, np.maximum(p, q) + reach
                out.append((kind, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])))
        return out

    def footprints(self) -> tuple[np.ndarray, np.ndarray]:
        """The buildings' footprint corners [B x 4 x 2] (in order around) and heights [B]."""
        b = self.buildings
        corners = np.stack([b[:, [0, 1]], b[:, [2, 1]], b[:, [2, 3]], b[:, [0, 3]]], axis=1)
        return corners, b[:, 4]

    def inside_building(self, xy: np.ndarray) -> np.ndarray:
        """[K] bool: which ground points [K x 2] lie inside a building footprint."""
        b = self.buildings
        x, y = xy[:, :1], xy[:, 1:2]
        return ((x > b[:, 0]) & (x < b[:, 2]) & (y > b[:, 1]) & (y < b[:, 3])).any(axis=1)
