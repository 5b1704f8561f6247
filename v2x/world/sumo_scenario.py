"""A SUMO scenario as the world reads it: its files, checked, and its roads' geometry.

`--world sumo:NAME` names a scenario shipped in v2x/world/scenarios (v2x.world.sumo_scenarios
generates them), `--world sumo:PATH.sumocfg` a user's own. The world needs from a scenario:

- a road network (`.net.xml`) in metres: SUMO's Cartesian network coordinates are the world
  frame. A network left in longitude and latitude (netconvert --proj.plain-geo) is refused,
  with the command that projects it;
- lanes that passenger cars may use, for the connected vehicles;
- pedestrian lanes (sidewalks) when its routes have persons walking, since SUMO cannot
  place a person without one;
- its routes (`route-files`), which SUMO owns: car-following, lane changes, junctions,
  traffic lights.

Every problem is a ScenarioError whose message names the file and what is missing.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SHIPPED = Path(__file__).parent / "scenarios"
PREFIX = "sumo:"
BUILTIN = "builtin"


class ScenarioError(ValueError):
    """A SUMO scenario the world cannot use; the message says why."""


@dataclass(frozen=True)
class Scenario:
    """A SUMO scenario's files."""

    name: str
    config: Path | None  # the .sumocfg, None when only a network was given
    network: Path
    routes: tuple[Path, ...]


@dataclass
class Road:
    """One SUMO edge, one direction of travel, as polylines on the ground."""

    edge_id: str
    outer: np.ndarray  # [P x 2] the right-hand boundary of its lanes (sidewalk included)
    lanes: list[tuple[np.ndarray, float]]  # (centre line [P x 2], width m) per lane
    speed: float  # m/s, its fastest lane's limit
    sidewalk: bool  # it has a lane only pedestrians use
    to_node: str
    has_opposite: bool  # another edge joins the same two junctions the other way


@dataclass
class RoadNetwork:
    """What the world builds its static scene from."""

    roads: list[Road]
    junctions: list[np.ndarray] = field(default_factory=list)  # [P x 2] junction outlines
    signals: set[str] = field(default_factory=set)  # junctions with traffic lights
    boundary: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # x0, y0, x1, y1


def is_sumo(world: str) -> bool:
    return world.startswith(PREFIX)


def shipped_names() -> list[str]:
    if not SHIPPED.is_dir():
        return []
    return sorted(p.name for p in SHIPPED.iterdir() if (p / f"{p.name}.sumocfg").exists())


def resolve(world: str) -> Scenario:
    """The scenario `--world` names: sumo:NAME (shipped) or sumo:PATH (.sumocfg or .net.xml)."""
    if not is_sumo(world):
        raise ScenarioError(f"--world {world!r}: expected {BUILTIN!r} or sumo:NAME or sumo:PATH")
    spec = world[len(PREFIX) :]
    path = Path(spec)
    if spec.endswith((".sumocfg", ".net.xml", ".xml")):
        if not path.is_file():
            raise ScenarioError(f"--world {world}: no such file {path}")
        if spec.endswith(".sumocfg"):
            return _from_config(path)
        return Scenario(path.name.split(".")[0], None, path, ())
    shipped = SHIPPED / spec / f"{spec}.sumocfg"
    if not shipped.is_file():
        known = ", ".join(shipped_names()) or "none"
        raise ScenarioError(
            f"--world {world}: no shipped SUMO scenario {spec!r} (shipped: {known}); "
            "give sumo:PATH.sumocfg for your own"
        )
    return _from_config(shipped)


def load(world: str) -> tuple[Scenario, RoadNetwork]:
    """The scenario `--world` names and its road network, checked for what the world needs
    (sidewalks when its routes have persons walking)."""
    scenario = resolve(world)
    return scenario, read_network(scenario.network, routes_have_persons(scenario.routes))


def canonical(world: str) -> str:
    """`--world` as the configuration records it: "builtin", "sumo:NAME" for a shipped
    scenario, "sumo:/absolute/path" for a user's own (so that other processes and later
    runs find it); raises ScenarioError for what cannot be used."""
    if world == BUILTIN:
        return world
    scenario, _ = load(world)
    if scenario.config is not None and scenario.config.parent.parent == SHIPPED:
        return f"{PREFIX}{scenario.name}"
    return f"{PREFIX}{(scenario.config or scenario.network).resolve()}"


def _from_config(path: Path) -> Scenario:
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, OSError) as error:
        raise ScenarioError(f"{path}: not a readable SUMO configuration ({error})") from None

    def values(key: str) -> list[Path]:
        found = root.find(f".//{key}")
        if found is None or not found.get("value"):
            return []
        return [path.parent / v.strip() for v in found.get("value").split(",") if v.strip()]

    networks = values("net-file")
    if not networks:
        raise ScenarioError(f"{path}: names no net-file (input/net-file), which the world needs")
    routes = values("route-files")
    for needed in [*networks, *routes]:
        if not needed.is_file():
            raise ScenarioError(f"{path}: names {needed}, which does not exist")
    return Scenario(path.name[: -len(".sumocfg")], path, networks[0], tuple(routes))


def _polyline(shape: str) -> np.ndarray:
    return np.array([[float(v) for v in point.split(",")[:2]] for point in shape.split()])


def offset_right(line: np.ndarray, distance: float) -> np.ndarray:
    """The polyline [P x 2] moved `distance` to its right (negative: left)."""
    direction = np.gradient(line, axis=0) if len(line) > 2 else np.diff(line, axis=0)[[0, -1]]
    if len(line) == 2:
        direction = np.repeat(direction[:1], 2, axis=0)
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
    right = np.stack([direction[:, 1], -direction[:, 0]], axis=1)
    return line + distance * right


def read_network(path: Path, needs_sidewalks: bool = False) -> RoadNetwork:
    """The roads, junctions and traffic lights of a .net.xml, checked for the world's needs."""
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, OSError) as error:
        raise ScenarioError(f"{path}: not a readable SUMO network ({error})") from None
    if root.tag != "net":
        raise ScenarioError(f"{path}: not a SUMO network (root element <{root.tag}>)")
    location = root.find("location")
    if location is None:
        raise ScenarioError(f"{path}: has no <location> element, so no coordinates to read")
    x0, y0, x1, y1 = (float(v) for v in location.get("convBoundary", "0,0,0,0").split(","))
    if location.get("projParameter", "!") == "!" and _looks_geographic(x0, y0, x1, y1):
        raise ScenarioError(
            f"{path}: its coordinates look like longitude and latitude, not metres; project it "
            f"with `netconvert -s {path.name} --proj.utm -o projected.net.xml`"
        )
    pairs: set[tuple[str, str]] = set()
    raw = []
    for edge in root.iter("edge"):
        if edge.get("function") in ("internal", "crossing", "walkingarea"):
            continue
        lanes = sorted(edge.findall("lane"), key=lambda lane: int(lane.get("index", 0)))
        if not lanes:
            continue
        raw.append((edge, lanes))
        pairs.add((edge.get("from", ""), edge.get("to", "")))
    roads = []
    for edge, lanes in raw:
        allow = [_allows(lane) for lane in lanes]
        if not any("passenger" in classes for classes in allow):
            continue
        shapes = [(_polyline(lane.get("shape")), float(lane.get("width", 3.2))) for lane in lanes]
        rightmost, width = shapes[0]
        sidewalk = any(classes == {"pedestrian"} for classes in allow)
        roads.append(
            Road(
                edge.get("id"),
                offset_right(rightmost, width / 2),
                shapes,
                max(float(lane.get("speed", 13.9)) for lane in lanes),
                sidewalk,
                edge.get("to", ""),
                (edge.get("to", ""), edge.get("from", "")) in pairs,
            )
        )
    if not roads:
        raise ScenarioError(f"{path}: has no lane that passenger cars may use")
    if needs_sidewalks and not any(road.sidewalk for road in roads):
        raise ScenarioError(
            f"{path}: its routes have persons walking but the network has no pedestrian "
            "lanes; rebuild it with `netconvert --sidewalks.guess` or drop the persons"
        )
    junctions = [
        _polyline(j.get("shape"))
        for j in root.iter("junction")
        if j.get("type") != "internal" and j.get("shape")
    ]
    signals = {j.get("id") for j in root.iter("junction") if "traffic_light" in j.get("type", "")}
    return RoadNetwork(roads, [j for j in junctions if len(j) >= 3], signals, (x0, y0, x1, y1))


ALL_CLASSES = frozenset(
    "passenger truck bus coach delivery bicycle pedestrian motorcycle moped taxi".split()
)


def _allows(lane: ElementTree.Element) -> set[str]:
    if lane.get("allow"):
        return set(lane.get("allow").split())
    disallowed = set(lane.get("disallow", "").split())
    return set(ALL_CLASSES) - disallowed


def _looks_geographic(x0: float, y0: float, x1: float, y1: float) -> bool:
    """Degrees: inside the globe's bounds and smaller than a degree or so across."""
    inside = -180 <= x0 <= x1 <= 180 and -90 <= y0 <= y1 <= 90
    return inside and math.hypot(x1 - x0, y1 - y0) < 5.0


def routes_have_persons(routes: tuple[Path, ...]) -> bool:
    """Do the route files define persons (pedestrians)?"""
    for path in routes:
        try:
            for _, element in ElementTree.iterparse(path):
                if element.tag in ("person", "personFlow"):
                    return True
        except (ElementTree.ParseError, OSError) as error:
            raise ScenarioError(f"{path}: not a readable SUMO route file ({error})") from None
    return False
