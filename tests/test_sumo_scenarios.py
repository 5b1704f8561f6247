from pathlib import Path

import pytest

pytest.importorskip("sumo")
libsumo = pytest.importorskip("libsumo")
sumolib = pytest.importorskip("sumolib")

from v2x.world import sumo_scenarios  # noqa: E402
from v2x.world.sumo_scenarios import SCENARIOS, generate  # noqa: E402


@pytest.fixture(scope="module")
def grid_cfg(tmp_path_factory) -> Path:
    return generate("grid", tmp_path_factory.mktemp("scenarios"))


def test_the_grid_scenario_runs_with_vehicles_and_persons(grid_cfg):
    folder = grid_cfg.parent
    assert sorted(p.name for p in folder.iterdir()) == [
        "grid.net.xml",
        "grid.ped.rou.xml",
        "grid.rou.xml",
        "grid.sumocfg",
    ]
    args = ["sumo", "-c", str(grid_cfg), "--seed", "1", "--no-step-log", "true"]
    libsumo.start(args + ["--no-warnings", "true"])
    try:
        for _ in range(300):
            libsumo.simulationStep()
        assert libsumo.simulation.getTime() == pytest.approx(30.0)
        vehicles = libsumo.vehicle.getIDList()
        assert len(vehicles) > 20
        assert libsumo.person.getIDCount() > 0
        types = {libsumo.vehicle.getTypeID(v) for v in vehicles}
        assert "car" in types
        assert libsumo.vehicletype.getVehicleClass("truck") == "truck"
        assert libsumo.vehicletype.getVehicleClass("bicycle") == "bicycle"
    finally:
        libsumo.close()


def test_the_highway_has_three_lane_carriageways_one_lane_ramps_and_no_walkers(tmp_path):
    cfg = generate("highway", tmp_path)
    folder = cfg.parent
    assert not (folder / "highway.ped.rou.xml").exists()
    assert "ped.rou.xml" not in cfg.read_text()
    net = sumolib.net.readNet(str(folder / "highway.net.xml"))
    edges = net.getEdges()
    lanes = {e.getID(): e.getLaneNumber() for e in edges}
    assert sum(n == 3 for n in lanes.values()) >= 6  # 3 motorway edges each way
    ramps = [e for e in edges if "ramp" in e.getID()]
    assert len(ramps) == 4 and all(e.getLaneNumber() == 1 for e in ramps)
    assert {e.getSpeed() for e in ramps} == {22.0}
    assert not any(lane.allows("pedestrian") for e in edges for lane in e.getLanes())
    # a ramp leads to and from the motorway
    for ramp in ramps:
        neighbours = ramp.getOutgoing() if ramp.getID().endswith("on_ramp") else ramp.getIncoming()
        assert any(e.getLaneNumber() >= 3 for e in neighbours)


def test_generating_twice_gives_identical_files(grid_cfg, tmp_path):
    again = generate("grid", tmp_path)
    first = {p.name: p.read_bytes() for p in grid_cfg.parent.iterdir()}
    second = {p.name: p.read_bytes() for p in again.parent.iterdir()}
    assert first == second


def test_an_unknown_scenario_names_the_known_ones(tmp_path):
    with pytest.raises(ValueError) as err:
        generate("motorway", tmp_path)
    for name in SCENARIOS:
        assert name in str(err.value)
    assert not any(tmp_path.iterdir())


def test_a_failing_tool_raises_with_its_message_and_leaves_no_scratch_files(tmp_path, monkeypatch):
    options = sumo_scenarios.NET_OPTIONS["highway"] + ["--no-such-option"]
    monkeypatch.setitem(sumo_scenarios.NET_OPTIONS, "highway", options)
    with pytest.raises(RuntimeError, match="netconvert failed: Error"):
        generate("highway", tmp_path)
    assert list((tmp_path / "highway").iterdir()) == []
