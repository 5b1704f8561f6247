"""The world on Eclipse SUMO: deterministic, agreeing copies, the sensor's rules, clear errors
for scenarios it cannot use, and the built-in world unchanged."""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")

from v2x.world import World, WorldConfig  # noqa: E402
from v2x.world.sensor import segments_blocked, segments_blocked_oriented  # noqa: E402
from v2x.world.sumo_scenario import ScenarioError, canonical, resolve  # noqa: E402


def _tools() -> Path:
    import sumo

    return Path(sumo.__file__).parent / "tools"


def small_scenario(directory: Path, sidewalks: bool = True, persons: bool = True) -> Path:
    """A 3 x 3 grid with cars (and persons): netgenerate and randomTrips, seeded."""
    net = directory / "small.net.xml"
    options = ["--sidewalks.guess"] if sidewalks else []
    subprocess.run(
        ["netgenerate", "--grid", "--grid.number", "3", "--grid.length", "100"]
        + ["--default.lanenumber", "2", "--tls.guess", "--seed", "1", "-o", str(net)]
        + options,
        check=True,
        capture_output=True,
    )
    routes = []
    jobs = [("cars", ["--period", "1.5", "--validate"])]
    if persons:
        jobs.append(("persons", ["--period", "2", "--pedestrians"]))
    for name, extra in jobs:
        out = directory / f"{name}.rou.xml"
        subprocess.run(
            [sys.executable, str(_tools() / "randomTrips.py"), "-n", str(net), "-o", str(out)]
            + ["-e", "400", "--seed", "2", *extra],
            check=True,
            capture_output=True,
            cwd=directory,  # randomTrips leaves its side files in the working directory
        )
        routes.append(out.name)
    config = directory / "small.sumocfg"
    config.write_text(
        "<configuration><input>"
        f'<net-file value="{net.name}"/><route-files value="{",".join(routes)}"/>'
        "</input></configuration>"
    )
    return config


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    return small_scenario(tmp_path_factory.mktemp("sumo"))


def sumo_config(path: Path, vehicles: int = 4) -> WorldConfig:
    return WorldConfig(backend=f"sumo:{path}", connected_vehicles=vehicles)


def digests(config: WorldConfig, seed: int, steps: int) -> list[str]:
    world = World(config, seed)
    try:
        out = []
        for _ in range(steps):
            world.step()
            observed = world.observe(0)
            state = world.digest()
            graph = hashlib.sha256(observed.graph.positions.tobytes()).hexdigest()[:16]
            out.append(f"{state}:{graph}")
        return out
    finally:
        world.close()


def test_a_sumo_world_steps_deterministically(scenario):
    config = sumo_config(scenario)
    first, again = digests(config, 3, 20), digests(config, 3, 20)
    assert first == again
    assert digests(config, 4, 20) != first  # another seed is another world


@pytest.mark.parametrize("shipped", [False, True])
def test_two_instances_agree_step_by_step(scenario, shipped):
    """libsumo runs one simulation per process: the other instance runs in a child, whose
    Python hash seed differs. The shipped highway with 24 connected vehicles makes some
    wait for room and start elsewhere, where a set's order once made copies differ."""
    config = WorldConfig(backend="sumo:highway") if shipped else sumo_config(scenario)
    with mp.get_context("spawn").Pool(1) as pool:
        theirs = pool.apply(digests, (config, 5, 30))
    assert digests(config, 5, 30) == theirs


def test_sumo_observations_follow_the_sensor_rules(scenario):
    config = sumo_config(scenario)
    world = World(config, 1)
    try:
        seen = 0
        for _ in range(30):
            world.step()
            for vehicle in range(config.connected_vehicles):
                observed = world.observe(vehicle)
                real = observed.object_ids >= 0
                truth = observed.true_positions[real]
                seen += len(truth)
                assert np.all(np.linalg.norm(truth[:, :2], axis=1) <= config.max_range_m + 1e-3)
                bearing = np.degrees(np.arctan2(truth[:, 1], truth[:, 0]))
                assert np.all(np.abs(bearing) <= config.hfov_deg / 2 + 1e-3)
                xy, _ = world.vehicle_state(vehicle)
                ids = observed.object_ids[real]
                objects = world.objects()
                row = {int(i): k for k, i in enumerate(objects.ids)}
                centres = objects.centres[[row[int(i)] for i in ids], :2]
                assert not segments_blocked_oriented(xy, centres, world.town.buildings).any()
                assert world.vehicle_object_id(vehicle) not in set(ids.tolist())
        assert seen > 100  # the scene has something to see
        assert len(world.town.buildings) > 10 and len(world.town.static) > 100
        classes = set(world.objects().classes.tolist())
        assert {0, 4} <= classes  # cars and pedestrians from SUMO
    finally:
        world.close()


def test_connected_vehicles_stay_on_the_road(scenario):
    config = sumo_config(scenario, vehicles=6)
    world = World(config, 2)
    try:
        start = world.traffic.poses(6)[0].copy()
        world.step(600)  # a minute: routes run out and are extended
        moved = np.linalg.norm(world.traffic.poses(6)[0] - start, axis=1)
        assert np.all(moved > 1.0)
        odometry = world.odometry(0)
        assert np.isfinite(odometry.pose).all()
    finally:
        world.close()


def test_oriented_buildings_block_as_axis_aligned_ones_do():
    rng = np.random.default_rng(0)
    low = rng.uniform(0, 100, (30, 2))
    high = low + rng.uniform(3, 20, (30, 2))
    boxes = np.concatenate([low, high, rng.uniform(8, 30, (30, 1))], axis=1)
    centre, half = (low + high) / 2, (high - low) / 2
    along_x = np.concatenate([centre, half, np.zeros((30, 1)), boxes[:, 4:]], axis=1)
    along_y = np.concatenate([centre, half[:, ::-1], np.full((30, 1), np.pi / 2), boxes[:, 4:]], 1)
    start, ends = np.array([50.0, 50.0]), rng.uniform(-20, 120, (500, 2))
    expected = segments_blocked(start, ends, boxes)
    assert 0.1 < expected.mean() < 1.0
    assert np.array_equal(segments_blocked_oriented(start, ends, along_x), expected)
    assert np.array_equal(segments_blocked_oriented(start, ends, along_y), expected)


def test_what_a_scenario_lacks_is_named(tmp_path):
    no_sidewalks = tmp_path / "bare"
    no_sidewalks.mkdir()
    config = small_scenario(no_sidewalks, sidewalks=False, persons=False)
    # persons walking on a network without sidewalks
    persons = no_sidewalks / "walkers.rou.xml"
    persons.write_text('<routes><person id="p" depart="0"><walk edges="A0A1"/></person></routes>')
    config.write_text(config.read_text().replace('cars.rou.xml"', 'cars.rou.xml,walkers.rou.xml"'))
    with pytest.raises(ScenarioError, match="no pedestrian lanes"):
        canonical(f"sumo:{config}")
    # a network left in longitude and latitude
    net = (no_sidewalks / "small.net.xml").read_text()
    geo = tmp_path / "geo.net.xml"
    geo.write_text(
        net.replace('convBoundary="0.00,0.00,200.00,200.00"', 'convBoundary="8.1,49.0,8.2,49.1"')
    )
    with pytest.raises(ScenarioError, match="longitude and latitude"):
        canonical(f"sumo:{geo}")
    missing = tmp_path / "missing.sumocfg"
    missing.write_text("<configuration><input/></configuration>")
    with pytest.raises(ScenarioError, match="names no net-file"):
        resolve(f"sumo:{missing}")
    with pytest.raises(ScenarioError, match="no shipped SUMO scenario"):
        resolve("sumo:atlantis")


def test_the_cli_refuses_an_unknown_world_in_one_line(tmp_path, capsys):
    from v2x.cli import main

    status = main(["dataset", "--out", str(tmp_path / "d"), "--pairs", "10", "--world", "sumo:x"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "no shipped SUMO scenario 'x'" in err[0]
    assert not (tmp_path / "d").exists()


def test_the_builtin_world_is_unchanged():
    """Observations and odometry of the built-in world, digested: the value is that of the
    commit before the SUMO backend (the built-in world's outputs must not move)."""
    h = hashlib.sha256()
    for seed in (0, 7):
        world = World(WorldConfig(), seed)
        for _ in range(3):
            for vehicle in range(4):
                o = world.observe(vehicle)
                for a in (o.graph.positions, o.graph.features, o.graph.class_ids, o.object_ids):
                    h.update(np.ascontiguousarray(a).tobytes())
                h.update(np.ascontiguousarray(o.pose).tobytes())
                h.update(np.ascontiguousarray(world.odometry(vehicle).pose).tobytes())
            world.step(5)
    assert h.hexdigest() == "53ee7cf6952e2a2b9177cd4f996315e817b1a6ebe2d776e3ad03799834407610"


def test_the_emulator_runs_on_a_sumo_world_and_its_copies_agree(scenario, tmp_path):
    from helpers import v2x

    report = tmp_path / "report.json"
    run = v2x(
        "emulate", "--world", f"sumo:{scenario}", "--vehicles", 3, "--duration", 3,
        "--report", report, "--quiet",
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(report.read_text())
    assert result["world"]["backend"] == f"sumo:{scenario.resolve()}"
    # vehicles 0-2 and the ego log their copies at steps 0, 10 and 20
    assert result["world"]["checked_steps"] >= 2
    assert result["world"]["disagreeing_steps"] == [] and result["run"]["errors"] == []
    assert result["ego"]["pairs"] > 0 and "copies agree" in run.stdout
