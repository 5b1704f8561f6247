"""What SUMO does not have, built from a SUMO network's geometry: buildings, street
furniture, parked cars and traffic lights, with the built-in town's densities.

Along the right-hand boundary of every road (each direction of travel is a SUMO edge; a
one-way edge gets both sides), outward from its outer boundary (the sidewalk's outer edge,
or the kerb where there is no sidewalk):

| what | offset from the outer boundary | spacing |
|---|---|---|
| street lamps (`pole`) | 0.5 m | `lamp_spacing_m` |
| traffic signs | 0.8 m | `sign_rate_per_100m` |
| parked cars (roads to 60 km/h) | 2.2 m | 6 m slots, `parked_car_probability` |
| bins | 1.5 m | `bin_rate_per_100m` |
| trees | 4.5 m | `tree_rate_per_100m` |
| buildings | 7 to 10 m | 12 to 45 m long, 10 to 25 m deep, gaps of 0 to 8 m |

Traffic lights stand at the end of every road into a junction that has them. Nothing is
placed within 10 m of a road's ends (the junctions stay clear), and no building or object
may stand on a road: the roads and junctions are drawn into a 1 m occupancy grid first
(OpenCV's fillPoly), and a building is kept only when its footprint is free; it then
occupies it, so buildings never overlap. Buildings are oriented boxes along their road:
`buildings` holds (centre x, centre y, half length, half width, yaw, height) per row, and
v2x.world.sensor tests lines of sight against them exactly.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from v2x.world.config import WorldConfig
from v2x.world.sumo_scenario import RoadNetwork, offset_right
from v2x.world.town import CLASS_ID, Objects, placed_objects

CLEAR_ENDS_M = 10.0  # keep this much of each road's ends free of objects
GRID_M = 1.0  # occupancy grid cell
ROAD_MARGIN_M = 1.0  # roads are drawn this much wider in the grid
PARKING_MAX_SPEED = 16.7  # m/s: parked cars line roads up to 60 km/h
# class, offset (m) outward from the road's outer boundary
FURNITURE_OFFSETS = {"pole": 0.5, "traffic_sign": 0.8, "bin": 1.5, "tree": 4.5}
PARKED_OFFSET_M = 2.2
BUILDING_SETBACK_M = (7.0, 10.0)
BUILDING_LENGTH_M = (12.0, 45.0)
BUILDING_DEPTH_M = (10.0, 25.0)
BUILDING_GAP_M = (0.0, 8.0)


def _walk(line: np.ndarray, distances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points [K x 2] at arc lengths `distances` along a polyline, and the heading there."""
    steps = np.diff(line, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    segment = np.clip(np.searchsorted(cumulative, distances, side="right") - 1, 0, len(steps) - 1)
    share = (distances - cumulative[segment]) / np.maximum(lengths[segment], 1e-9)
    points = line[segment] + share[:, None] * steps[segment]
    headings = np.arctan2(steps[segment, 1], steps[segment, 0])
    return points, headings


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def strip(centre: np.ndarray, half_width: float) -> np.ndarray:
    """The outline [2P x 2] of a strip `half_width` either side of a polyline [P x 2]."""
    return np.concatenate(
        [offset_right(centre, half_width), offset_right(centre, -half_width)[::-1]]
    )


class Occupancy:
    """A 1 m grid over the network: which cells roads, junctions and buildings take."""

    def __init__(self, network: RoadNetwork, margin: float = 60.0) -> None:
        x0, y0, x1, y1 = network.boundary
        self.origin = np.array([x0 - margin, y0 - margin])
        width = int(math.ceil((x1 - x0 + 2 * margin) / GRID_M)) + 1
        height = int(math.ceil((y1 - y0 + 2 * margin) / GRID_M)) + 1
        self.grid = np.zeros((height, width), np.uint8)
        for road in network.roads:
            for centre, lane_width in road.lanes:
                self.fill(strip(centre, lane_width / 2 + ROAD_MARGIN_M))
        for outline in network.junctions:
            self.fill(outline)

    def _cells(self, polygon: np.ndarray) -> np.ndarray:
        return np.round((polygon - self.origin) / GRID_M).astype(np.int32)

    def fill(self, polygon: np.ndarray) -> None:
        cv2.fillPoly(self.grid, [self._cells(polygon)], 1)

    def free(self, polygon: np.ndarray) -> bool:
        """Does the polygon cover some cells, none of them taken? (Drawn into a mask of its
        bounding box only: a whole-grid mask per building cost most of a town's build.)"""
        cells = self._cells(polygon)
        low = np.maximum(cells.min(axis=0), 0)
        high = np.minimum(cells.max(axis=0) + 1, self.grid.shape[::-1])
        if np.any(high <= low):
            return False
        mask = np.zeros((high[1] - low[1], high[0] - low[0]), np.uint8)
        cv2.fillPoly(mask, [cells - low], 1)
        inside = mask.astype(bool)
        window = self.grid[low[1] : high[1], low[0] : high[0]]
        return bool(inside.any()) and not bool(window[inside].any())


def rectangle(centre: np.ndarray, half_length: float, half_width: float, yaw: float) -> np.ndarray:
    """The 4 corners [4 x 2] of an oriented rectangle."""
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [half_length, half_width]
    return centre + local @ np.array([[c, s], [-s, c]])


class SumoTown:
    """The static scene of a SUMO network for one seed: `static` objects and `buildings`."""

    def __init__(self, network: RoadNetwork, config: WorldConfig, seed: int) -> None:
        self.config, self.seed, self.network = config, seed, network
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
        self.occupancy = Occupancy(network)
        self.buildings = self._build_buildings(rng)  # [B x 6] cx, cy, half l, half w, yaw, h
        self.static = self._build_static(rng)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        return self.network.boundary

    def _sides(self, road) -> list[np.ndarray]:
        """The outer boundaries objects line: the right one, and the left of a one-way road."""
        sides = [road.outer]
        if not road.has_opposite:
            left_centre, left_width = road.lanes[-1]
            sides.append(offset_right(left_centre, -left_width / 2)[::-1])
        return sides

    def _build_buildings(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        rows = []
        for road in self.network.roads:
            for side in self._sides(road):
                length = _length(side)
                position = CLEAR_ENDS_M
                while position < length - CLEAR_ENDS_M:
                    size = rng.uniform(*BUILDING_LENGTH_M)
                    depth = rng.uniform(*BUILDING_DEPTH_M)
                    setback = rng.uniform(*BUILDING_SETBACK_M)
                    height = rng.uniform(c.building_min_height_m, c.building_max_height_m)
                    middle = min(position + size / 2, length - CLEAR_ENDS_M)
                    (point,), (heading,) = _walk(side, np.array([middle]))
                    right = np.array([math.sin(heading), -math.cos(heading)])
                    centre = point + (setback + depth / 2) * right
                    corners = rectangle(centre, size / 2, depth / 2, heading)
                    if rng.random() >= c.park_fraction and self.occupancy.free(corners):
                        self.occupancy.fill(corners)
                        rows.append((*centre, size / 2, depth / 2, heading, height))
                    position += size + rng.uniform(*BUILDING_GAP_M)
        return np.array(rows, np.float64).reshape(-1, 6)

    def _build_static(self, rng: np.random.Generator) -> Objects:
        c = self.config
        spacing = {
            "pole": c.lamp_spacing_m,
            "traffic_sign": 100 / max(c.sign_rate_per_100m, 1e-6),
            "bin": 100 / max(c.bin_rate_per_100m, 1e-6),
            "tree": 100 / max(c.tree_rate_per_100m, 1e-6),
        }
        keep = {"pole": 1.0, "traffic_sign": 0.8, "bin": 0.7, "tree": 0.7}
        jitter = {"pole": 1.0, "traffic_sign": 15.0, "bin": 20.0, "tree": 4.0}
        points: dict[str, list[np.ndarray]] = {
            name: [] for name in [*spacing, "car", "traffic_light"]
        }
        headings: dict[str, list[np.ndarray]] = {name: [] for name in points}

        def line_with(
            name: str, side: np.ndarray, offset: float, gap: float, share: float, wobble: float
        ) -> None:
            usable = _length(side) - 2 * CLEAR_ENDS_M
            count = max(int(usable // gap), 0)
            if count == 0:
                return
            s = CLEAR_ENDS_M + (np.arange(count) + 0.5) * gap + rng.uniform(-wobble, wobble, count)
            s = np.clip(s[rng.random(count) < share], CLEAR_ENDS_M, CLEAR_ENDS_M + usable)
            xy, yaw = _walk(side, s)
            right = np.stack([np.sin(yaw), -np.cos(yaw)], axis=1)
            points[name].append(xy + offset * right)
            headings[name].append(yaw)

        for road in self.network.roads:
            for side in self._sides(road):
                for name, offset in FURNITURE_OFFSETS.items():
                    line_with(name, side, offset, spacing[name], keep[name], jitter[name])
                if road.speed <= PARKING_MAX_SPEED:
                    line_with("car", side, PARKED_OFFSET_M, 6.0, c.parked_car_probability, 0.3)
            if road.to_node in self.network.signals:
                (end,), (yaw,) = _walk(road.outer, np.array([max(_length(road.outer) - 1.0, 0.0)]))
                right = np.array([math.sin(yaw), -math.cos(yaw)])
                points["traffic_light"].append((end + 0.6 * right)[None])
                headings["traffic_light"].append(np.array([yaw + math.pi]))
        parts = []
        for name in points:
            if not points[name]:
                continue
            xy, yaw = np.concatenate(points[name]), np.concatenate(headings[name])
            clear = ~self._on_building(xy)
            parts.append(placed_objects(rng, CLASS_ID[name], xy[clear], yaw[clear]))
        objects = Objects.concat(parts)
        objects.ids = np.arange(len(objects), dtype=np.int64)
        return objects

    # drawing (v2x.world.render, v2x.birds_eye), as v2x.world.town.Town
    def ground(self) -> list[tuple[str, np.ndarray]]:
        """("sidewalk" or "road", ground polygon [P x 2]): every lane, then the junctions."""
        out = []
        for road in self.network.roads:
            for k, (centre, width) in enumerate(road.lanes):
                kind = "sidewalk" if road.sidewalk and k == 0 else "road"
                out.append((kind, strip(centre, width / 2)))
        out += [("road", outline) for outline in self.network.junctions]
        return out

    def footprints(self) -> tuple[np.ndarray, np.ndarray]:
        """The buildings' footprint corners [B x 4 x 2] (in order around) and heights [B]."""
        corners = [rectangle(b[:2], b[2], b[3], b[4]) for b in self.buildings]
        return np.array(corners).reshape(-1, 4, 2), self.buildings[:, 5]

    def _on_building(self, xy: np.ndarray) -> np.ndarray:
        """[K] bool: which points stand inside a building footprint."""
        b = self.buildings
        if not len(b) or not len(xy):
            return np.zeros(len(xy), bool)
        dx, dy = xy[:, None, 0] - b[None, :, 0], xy[:, None, 1] - b[None, :, 1]
        cos, sin = np.cos(b[:, 4]), np.sin(b[:, 4])
        along, across = dx * cos + dy * sin, -dx * sin + dy * cos
        return ((np.abs(along) < b[:, 2]) & (np.abs(across) < b[:, 3])).any(axis=1)
