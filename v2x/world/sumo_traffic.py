"""Road users from Eclipse SUMO (libsumo): car-following, lane changes, junctions and traffic
lights are SUMO's; the connected vehicles are SUMO vehicles the world adds.

Start. SUMO loads the scenario with `--seed` from the world's seed and steps at the world's
rate (0.1 s). Teleporting is off (`--time-to-teleport -1`), so no road user jumps. The
scenario's traffic runs for a warm-up, drawn from the seed in [WARMUP_S], so that the roads
are full and every seed starts from another moment.

Connected vehicles. `connected_vehicles` passenger cars of the vType `v2x_connected` (a copy
of SUMO's default car) are added with routes between random edges, each at a free
place of its first edge; with `convoy_fraction` one takes an earlier one's route, and so
starts on the same edge, as vehicles meet in traffic. When a connected vehicle nears the
end of its route it gets a new destination, so it never leaves. Connected vehicle k is
the world's vehicle k (`poses(count)` gives them first), with object id first_id + k.

Determinism. SUMO is deterministic for a given scenario, seed and build, and so is
everything here: ids are given in the order road users first appear, and random choices
come from the world's generator. Two instances of one (scenario, seed) agree step by step
(tests/test_sumo_world.py); every process of the emulator steps its own instance.

libsumo runs one simulation per process: opening a second SUMO world closes the first,
and the first then refuses to step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from v2x.world.config import WorldConfig
from v2x.world.sumo_scenario import Scenario
from v2x.world.town import CLASS_ID, Objects, sample_groups

WARMUP_S = (60.0, 240.0)  # drawn per seed: the scenario's traffic before step 0
CONNECTED_TYPE = "v2x_connected"
INSERT_TIMEOUT_S = 60.0  # every connected vehicle must be on the road by then
INSERT_RETRY_S = 5.0  # one not yet inserted after this long starts on another route
REROUTE_EDGES_LEFT = 2  # a connected vehicle this close to its route's end gets a new one
ROUTE_TRIES = 200  # random destinations tried before a network is declared unusable
PERSON_SIZE = (0.5, 0.5, 1.75)
# SUMO vehicle classes as the world's object classes (others are cars)
VEHICLE_CLASS = {
    "truck": "truck",
    "trailer": "truck",
    "delivery": "truck",
    "bus": "bus",
    "coach": "bus",
    "bicycle": "cyclist",
    "moped": "cyclist",
    "motorcycle": "cyclist",
}

_open: SumoTraffic | None = None  # libsumo's one simulation in this process


def _libsumo() -> Any:
    try:
        import libsumo
    except ImportError:
        raise RuntimeError(
            "SUMO worlds need libsumo: pip install 'nope-v2x[sumo]' (eclipse-sumo, libsumo)"
        ) from None
    return libsumo


class SumoTraffic:
    """The road users of a SUMO scenario at the world's rate."""

    def __init__(
        self,
        scenario: Scenario,
        config: WorldConfig,
        rng: np.random.Generator,
        seed: int,
        first_id: int,
    ) -> None:
        global _open
        self.sumo = _libsumo()
        if _open is not None:
            _open.close()
        self.rng, self.first_id, self.config = rng, first_id, config
        self.dt = 1.0 / config.hz
        files = ["-c", str(scenario.config)] if scenario.config else ["-n", str(scenario.network)]
        self.sumo.start(
            ["sumo", *files, "--seed", str(seed % 2**31), "--step-length", f"{self.dt:g}"]
            + ["--time-to-teleport", "-1", "--collision.action", "warn"]
            + ["--no-step-log", "true", "--no-warnings", "true", "--begin", "0"]
        )
        _open, self.closed = self, False
        # road users by ("vehicle" or "person", SUMO id): SUMO's vehicles and persons may
        # share ids
        self._known: dict[tuple[str, str], int] = {}  # -> object id
        self._groups: dict[int, int] = {}
        self._sizes: dict[tuple[str, str], tuple[float, float, float]] = {}
        self._classes: dict[tuple[str, str], int] = {}
        self.connected = [f"{CONNECTED_TYPE}.{k}" for k in range(config.connected_vehicles)]
        for k, name in enumerate(self.connected):
            self._known[("vehicle", name)] = first_id + k
        self._edges = [
            e for e in self.sumo.edge.getIDList() if not e.startswith(":") and self._allows_cars(e)
        ]
        self._onward = [e for e in self._edges if self._leads_on(e)]
        if not self._onward:
            raise RuntimeError("the SUMO network has no edge a car can go on from")
        warmup = float(rng.uniform(*WARMUP_S))
        for _ in range(int(round(warmup / self.dt))):
            self.sumo.simulationStep()
        self._add_connected()
        self._snapshot()

    def _allows_cars(self, edge: str) -> bool:
        lanes = self.sumo.edge.getLaneNumber(edge)
        return any(
            "passenger" in self.sumo.lane.getAllowed(f"{edge}_{k}")
            or not self.sumo.lane.getAllowed(f"{edge}_{k}")
            for k in range(lanes)
        )

    def _leads_on(self, edge: str) -> bool:
        """Can a car go on from the end of `edge` (no dead end)?"""
        lanes = self.sumo.edge.getLaneNumber(edge)
        return any(self.sumo.lane.getLinks(f"{edge}_{k}") for k in range(lanes))

    def _route(self, start: str | None = None) -> list[str]:
        """A route from `start` (or a random edge) to a random edge that leads on, so that
        it can always be extended."""
        for _ in range(ROUTE_TRIES):
            a = start or self._edges[int(self.rng.integers(len(self._edges)))]
            b = self._onward[int(self.rng.integers(len(self._onward)))]
            if a == b:
                continue
            route = self.sumo.simulation.findRoute(a, b, vType=CONNECTED_TYPE)
            if len(route.edges) >= 2:
                return list(route.edges)
        where = f"from edge {start}" if start else "between its edges"
        raise RuntimeError(
            f"the SUMO network has no route for a connected vehicle {where} in "
            f"{ROUTE_TRIES} tries: connected vehicles need a network where a car can "
            "keep driving (turnarounds at dead ends, or loops)"
        )

    def _extend(self, name: str) -> None:
        """A new destination for a connected vehicle near the end of its route."""
        route = list(self.sumo.vehicle.getRoute(name))
        here = self.sumo.vehicle.getRouteIndex(name)
        if here >= len(route) - REROUTE_EDGES_LEFT:
            self.sumo.vehicle.setRoute(name, route[here:] + self._route(start=route[-1])[1:])

    def _add_connected(self) -> None:
        sumo = self.sumo
        sumo.vehicletype.copy("DEFAULT_VEHTYPE", CONNECTED_TYPE)
        sumo.vehicletype.setVehicleClass(CONNECTED_TYPE, "passenger")
        routes: list[list[str]] = []
        for k, name in enumerate(self.connected):
            if k and self.rng.random() < self.config.convoy_fraction:
                edges = routes[int(self.rng.integers(k))]
                delay = float(self.rng.uniform(0.0, 5.0))  # behind the leader, a little later
            else:
                edges, delay = self._route(), 0.0
            routes.append(edges)
            self._insert(name, edges, delay, attempt=0)
        attempts = dict.fromkeys(self.connected, 0)
        waited = dict.fromkeys(self.connected, 0.0)
        for _ in range(int(round(INSERT_TIMEOUT_S / self.dt))):
            present = set(sumo.vehicle.getIDList())
            # In the connected vehicles' order, never a set's: a set's order changes with
            # Python's hash seed, and the random routes drawn here would follow it.
            waiting = [name for name in self.connected if name not in present]
            for name in self.connected:
                if name in present:
                    self._extend(name)  # the first ones must not arrive while others wait
            if not waiting:
                return
            for name in waiting:
                waited[name] += self.dt
                if waited[name] >= INSERT_RETRY_S:  # its first edge stays full: elsewhere
                    sumo.vehicle.remove(name)
                    attempts[name] += 1
                    waited[name] = 0.0
                    self._insert(name, self._route(), 0.0, attempts[name])
            sumo.simulationStep()
        present = set(sumo.vehicle.getIDList())
        missing = [n for n in self.connected if n not in present]
        raise RuntimeError(
            f"SUMO could not insert {len(missing)} connected vehicles within "
            f"{INSERT_TIMEOUT_S:.0f} s (the network is too full or too small for "
            f"{len(self.connected)}); try fewer connected vehicles"
        )

    def _insert(self, name: str, edges: list[str], delay: float, attempt: int) -> None:
        """Ask SUMO to insert a connected vehicle at a free place of its route's first edge."""
        route = f"{name}.route.{attempt}"
        self.sumo.route.add(route, edges)
        depart = f"{self.sumo.simulation.getTime() + delay:.1f}"
        self.sumo.vehicle.add(
            name, route, typeID=CONNECTED_TYPE, depart=depart,
            departLane="free", departPos="random_free", departSpeed="max",
        )  # fmt: skip

    def close(self) -> None:
        global _open
        if not self.closed:
            self.sumo.close()
            self.closed = True
        if _open is self:
            _open = None

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("this SUMO world was closed (libsumo runs one per process)")

    def step(self, dt: float) -> None:
        self._check_open()
        self.sumo.simulationStep()
        self._keep_connected()
        self._snapshot()

    def _keep_connected(self) -> None:
        present = set(self.sumo.vehicle.getIDList())
        for name in self.connected:
            if name not in present:
                raise RuntimeError(f"connected vehicle {name} left the SUMO simulation")
            self._extend(name)

    def _object_id(self, key: tuple[str, str], class_id: int) -> int:
        known = self._known.get(key)
        if known is None:
            known = self._known[key] = self.first_id + len(self._known)
        if known not in self._groups:
            self._groups[known] = int(sample_groups(self.rng, class_id, 1)[0])
        return known

    def _snapshot(self) -> None:
        """Every road user's box now: connected vehicles first, then vehicles, then persons."""
        sumo = self.sumo
        connected = set(self.connected)  # membership only: the order is getIDList's
        others = [v for v in sumo.vehicle.getIDList() if v not in connected]
        rows = []
        for name in [*self.connected, *others]:
            key = ("vehicle", name)
            if key not in self._sizes:
                self._sizes[key] = (
                    sumo.vehicle.getLength(name),
                    sumo.vehicle.getWidth(name),
                    sumo.vehicle.getHeight(name),
                )
                kind = VEHICLE_CLASS.get(sumo.vehicle.getVehicleClass(name), "car")
                self._classes[key] = CLASS_ID[kind]
            x, y = sumo.vehicle.getPosition(name)
            yaw = math.radians(90.0 - sumo.vehicle.getAngle(name))
            length = self._sizes[key][0]  # SUMO places a vehicle by its front bumper
            rows.append((key, x - length / 2 * math.cos(yaw), y - length / 2 * math.sin(yaw), yaw))
        for name in sumo.person.getIDList():
            key = ("person", name)
            self._sizes.setdefault(key, PERSON_SIZE)
            self._classes.setdefault(key, CLASS_ID["pedestrian"])
            x, y = sumo.person.getPosition(name)
            rows.append((key, x, y, math.radians(90.0 - sumo.person.getAngle(name))))
        names = [r[0] for r in rows]
        classes = np.array([self._classes[n] for n in names], np.int64)
        self.ids = np.array([self._object_id(n, c) for n, c in zip(names, classes)], np.int64)
        self._xy = np.array([r[1:3] for r in rows], np.float64).reshape(-1, 2)
        self._yaw = np.array([r[3] for r in rows], np.float64)
        sizes = np.array([self._sizes[n] for n in names], np.float32).reshape(-1, 3)
        self._objects = Objects(
            self.ids,
            classes,
            np.array([self._groups[i] for i in self.ids], np.int64),
            np.concatenate([self._xy, sizes[:, 2:3] / 2], axis=1),
            self._yaw,
            sizes,
        )

    def poses(self, count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ground positions [K x 2] and headings [K]: all road users, or the first `count`
        (the connected vehicles)."""
        agents = slice(None) if count is None else slice(0, count)
        return self._xy[agents], self._yaw[agents]

    def objects(self) -> Objects:
        return self._objects
