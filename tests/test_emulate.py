"""The emulator: the ego's tracking, the report, and whole runs as real processes.

The runs start `python -m v2x emulate ...` in a process group of its own, so a test
can send Ctrl-C to it as a terminal would (to the whole group), and can check afterwards
that no process of the run is left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import codec
from nope.graph import ObservationGraph
from nope.pose import relative_pose
from nope.tracking import TrackerConfig
from v2x.cli import main
from v2x.ego_tracking import EgoTracking
from v2x.ego_truth import Snapshot, ground_truth
from v2x.emulator.options import EmulateOptions
from v2x.emulator.report import Report, max_window_bytes, parts_dir_for, summary_text
from v2x.inference_worker import PairResult
from v2x.shaper import DEFAULT_DEPTH_BYTES, on_air_size
from v2x.transport import free_endpoint, open_session, run_router
from v2x.world import World

SEED = 2  # in this town vehicles 0, 1 and 2 see common objects nearly all the time
RUN_TIMEOUT_S = 120


# ------------------------------------------------------------------ no processes


def test_max_window_bytes():
    assert max_window_bytes([0.0, 0.5, 0.99, 1.0, 1.5], [1, 2, 3, 4, 5], 1.0) == 12  # 0.5..1.5
    assert max_window_bytes([], [], 1.0) == 0


def test_report_counts_events():
    report = Report(EmulateOptions(vehicles=2, duration_s=2.0), "r")
    events = [
        {"proc": "vehicle-1", "event": "sent", "t": 0.1, "vehicle": 1, "bytes": 100,
         "lateness_s": 0.002},
        {"proc": "channel", "event": "offered", "t": 0.1, "sender": "1", "bytes": 100},
        {"proc": "channel", "event": "delivered", "t": 0.2, "sender": "1", "bytes": 100,
         "departure": 0.19},
        {"proc": "ego-0", "event": "arrival", "t": 0.2, "t_arrival": 0.2, "ego": 0,
         "sender": "1", "capture": 0.1, "bytes": 100},
        {"proc": "ego-0", "event": "decode_error", "t": 0.3, "t_arrival": 0.3, "ego": 0,
         "sender": "9", "bytes": 5},
        {"proc": "ego-0", "event": "pair", "t": 0.3, "ego": 0, "mate": 1, "overlap": True,
         "overlap_true": True, "tp": 3, "fp": 1, "fn": 0, "pe_m": 1.5, "re_deg": 2.0},
        {"proc": "ego-0", "event": "leave", "t": 1.0, "ego": 0, "vehicle": "1"},
        {"proc": "ego-0", "event": "leave", "t": 2.0, "ego": 0, "vehicle": "0"},  # run end
        {"proc": "channel", "event": "error", "t": 2.5, "error": "ZError: gone"},
        {"proc": "router", "event": "error", "t": 2.6, "error": "ZError: port"},
    ]  # fmt: skip
    for e in events:
        report.add(e)
    r = report.build(interrupted=False, seconds=3.0)
    assert r["vehicles"]["1"]["sent"] == r["vehicles"]["1"]["delivered"] == 1
    assert r["drops"]["decode"] == 1
    assert r["latency_ms"]["p50"] == pytest.approx(100.0)
    assert r["ego"]["pairs"] == 1 and r["ego"]["f1"] == pytest.approx(6 / 7)
    assert r["ego"]["pe_median_m"] == 1.5
    assert [x["vehicle"] for x in r["membership"]["left"]] == ["1"]
    assert r["channel"]["received_bytes"] == 105
    assert [e["proc"] for e in r["run"]["errors"]] == ["channel", "router"]


def perfect_prediction(truth, nodes: tuple[int, int]) -> PairResult:
    """What a perfect matcher would answer: the true matches, with two of them the true
    pose, and match probabilities of 1 for the true matches, 0 elsewhere."""
    found = len(truth.matches) >= 2
    pose = truth.pose if found else np.full(7, np.nan)
    probs = np.zeros(nodes, np.float16)
    probs[truth.matches[:, 0], truth.matches[:, 1]] = 1
    source = "geometric" if found else "none"
    return PairResult(truth.matches, found, pose, source, found, len(truth.matches), probs)


def test_ego_tracking_follows_teammates_late_lost_and_leaving():
    events: list[dict[str, Any]] = []
    tracking = EgoTracking(lambda kind, **fields: events.append({"event": kind, **fields}), 0)
    world = World(None, SEED)
    history, packets, pairs = {}, {}, []

    def decide(mate: int, step: int) -> None:
        own, past = history[step]
        packet = packets[(mate, step)]
        truth = ground_truth(past, own, mate, packet, max_nodes=128)
        nodes = (own.graph.num_nodes, packet.graph.num_nodes)
        fields = tracking.decide(
            mate, step, own.graph, packet.graph, packet.odometry,
            perfect_prediction(truth, nodes), truth.pose,
        )  # fmt: skip
        pairs.append({"mate": mate, "step": step, "truth": truth, **fields})

    for s in range(26):
        world.step(1 if s else 0)
        history[s] = (world.observe(0), Snapshot(world))
        for mate in (1, 2):
            graph, odometry = world.observe(mate).graph, world.odometry(mate)
            data = codec.encode(graph, sender_id=mate, timestamp_ns=s * 10**8, odometry=odometry)
            packets[(mate, s)] = codec.decode(data)
        # The ego's odometry of s comes first: every packet of s is decided after it.
        tracking.ego_odometry(world.odometry(0))
        # The packets of the step before arrive, but 1's of 8 and 9 are lost and 2's of 12
        # comes three steps late.
        lost = {(1, 8), (1, 9), (2, 12)}
        for mate in (1, 2):
            if s >= 1 and (mate, s - 1) not in lost:
                decide(mate, s - 1)
        if s == 15:
            decide(2, 12)
        if s == 20:
            tracking.leave(1)
        here = world.vehicle_pose(0)
        tracking.frame(s, lambda mate, here=here: relative_pose(here, world.vehicle_pose(mate)))

    frames = [e for e in events if e["event"] == "track_frame"]
    assert [e["step"] for e in frames] == list(range(26))
    tracks = [e for e in events if e["event"] == "track"]
    late = next(p for p in pairs if p["mate"] == 2 and p["step"] == 12)
    assert late["track_outcome"] == "accepted"  # inserted at its own step, not refused
    for mate in (1, 2):
        mine = [e for e in tracks if e["teammate"] == mate]
        first = mine[0]["step"]
        assert first <= 3 and mine[0]["fix_accepted"] is True
        live = [e for e in mine if e["state"] != "dropped"]
        end = 19 if mate == 1 else 25  # 1 left at 20
        assert [e["step"] for e in live] == list(range(first, end + 1))  # every frame
        # A pose from the frame its track is confirmed on (a tentative one gives none).
        assert all(e["posed"] == (e["state"] in ("confirmed", "coasting")) for e in live)
        posed = [e for e in live if e["posed"]]
        assert len(posed) >= len(live) - TrackerConfig().confirm_fixes
        assert all(e["pe_m"] < 2.0 and e["re_deg"] < 5.0 for e in posed)
        assert all(len(e["pose"]) == 3 and len(e["covariance"]) == 9 for e in live)
        # Overlap as the truth has it, also with a single common object (prior-guided).
        mine = [p for p in pairs if p["mate"] == mate and p["step"] < end]
        assert all(p["tracked_overlap"] == p["truth"].overlap for p in mine)
    # No packet of 1 was decided in the frames after 8 and 9: its pose came from memory.
    gap = [e for e in tracks if e["teammate"] == 1 and e["step"] in (9, 10)]
    assert [e["overlap"] for e in gap] == [None, None] and all(e["posed"] for e in gap)
    dropped = [e for e in tracks if e["state"] == "dropped"]
    assert [(e["teammate"], e["step"], e["drop_reason"]) for e in dropped] == [(1, 20, "left")]
    # Its packets still on the way after that start no new track.
    assert {p["track_outcome"] for p in pairs if p["mate"] == 1 and p["step"] >= 20} == {"left"}
    guided = [p for p in pairs if p["guided"]]
    assert guided and all(len(p["truth"].matches) == 1 for p in guided)
    assert tracking.errors == 0


# fmt: off
def tracking_events() -> list[dict[str, Any]]:
    """A made-up log: teammate 1 found, lost a frame and off by 6 m once; 2 a wrong
    tentative track that is dropped; 3 found and then gone (it leaves at 0.55 s)."""
    events: list[dict[str, Any]] = [{"proc": "ego-0", "event": "ego_start", "ego": 0, "hz": 10.0}]
    for step in range(10):
        events.append({"event": "track_frame", "t": step / 10 + 0.01, "step": step,
                       "tracks": 2, "tracker_ms": 1.0, "tracker_cpu_ms": 0.5})

    def pair(mate, step, truth, single, tracked, outcome, guided=False):
        events.append({"event": "pair", "t": step / 10 + 0.05, "mate": mate, "step": step,
                       "overlap": single, "overlap_true": truth, "tp": 0, "fp": 0, "fn": 0,
                       "pe_m": None, "re_deg": None, "tracked_overlap": tracked,
                       "track_outcome": outcome, "guided": guided})

    def track(mate, step, state, pe=None, re=None, posed=True, reason=None):
        events.append({"event": "track", "t": step / 10 + 0.01, "teammate": mate, "step": step,
                       "state": state, "posed": posed, "pe_m": pe, "re_deg": re,
                       "drop_reason": reason})

    for step in range(2, 10):
        outcome = "started" if step == 2 else "accepted" if step < 8 else "no_fix"
        pair(1, step, True, step < 6, step < 9, outcome, guided=step == 8)
        pair(2, step, False, step in (3, 4), step == 3,
             {3: "started", 4: "rejected"}.get(step, "no_track"))
    for step in range(1, 6):
        pair(3, step, True, True, True, "started" if step == 1 else "accepted")
    for step in (3, 4, 5, 6, 7):
        track(1, step, "confirmed", 0.5, 1.0)
    track(1, 9, "confirmed", 6.0, 1.0)  # a confident pose more than 5 m off
    track(2, 4, "tentative", 30.0, 20.0)
    track(2, 5, "tentative", 30.0, 20.0)
    track(2, 6, "dropped", posed=False, reason="unconfirmed")
    for step in (2, 3, 4, 5):
        track(3, step, "confirmed", 1.0, 2.0)
    track(3, 6, "dropped", posed=False, reason="left")
    events.append({"event": "leave", "t": 0.55, "vehicle": "3"})
    for e in events:
        e.setdefault("proc", "ego-0")
        e["ego"] = 0
    return events
# fmt: on


def test_report_tracking_section():
    report = Report(EmulateOptions(vehicles=4, duration_s=1.0), "r")
    for e in tracking_events():
        report.add(e)
    r = report.build(interrupted=False, seconds=1.5)
    t = r["tracking"]
    # Over the teammates that overlapped (1 and 3), the steps after their first fix until
    # they left: 1 has 5 good of 7 (3 to 9), 3 has 4 of 4 (2 to 5; it left before 6).
    assert t["pose_availability"] == pytest.approx(9 / 11)
    assert t["pose_availability_min"] == pytest.approx(5 / 7)
    one, three = t["per_teammate"]["0/1"], t["per_teammate"]["0/3"]
    assert one["pose_availability"] == pytest.approx(5 / 7) and one["first_fix_step"] == 3
    assert three["pose_availability"] == 1.0 and three["frames_after_first_fix"] == 4
    # From the first true overlap (1: step 2, 3: step 1): 5 of 8 and 4 of 5.
    assert one["pose_availability_after_overlap"] == pytest.approx(5 / 8)
    assert t["pose_availability_after_overlap"] == pytest.approx(9 / 13)
    assert one["time_to_first_fix_s"] == three["time_to_first_fix_s"] == pytest.approx(0.1)
    assert not t["per_teammate"]["0/2"]["overlapped"]
    assert (t["teammates_tracked"], t["teammates_overlapped"], t["teammates_fixed"]) == (3, 2, 2)
    # Poses: 5 x 0.5 m, 6 m, 2 x 30 m (tentative), 4 x 1 m; 1 confident pose of 10 is off.
    assert t["posed_frames"] == 12 and t["pe_median_m"] == 1.0
    assert t["false_track_rate"] == pytest.approx(1 / 10)
    # The overlap decision on the 21 scored pairs, tracked and single-frame.
    assert t["pairs"] == 21
    assert t["overlap_accuracy"] == pytest.approx(19 / 21) and t["nda"] == pytest.approx(7 / 8)
    assert t["single_frame"] == {"overlap_accuracy": pytest.approx(15 / 21), "nda": 0.75}
    assert r["ego"]["overlap_accuracy"] == pytest.approx(15 / 21)  # the ego section as before
    assert t["tracks_started"] == 3 and t["guided_overlaps"] == 1
    assert t["outcomes"] == {"accepted": 9, "no_fix": 2, "no_track": 6, "rejected": 1,
                             "started": 3}  # fmt: skip
    assert t["tracks_dropped"] == {"left": 1, "unconfirmed": 1}
    assert t["frames"] == 10 and t["tracker_ms"]["mean"] == 1.0
    assert t["tracker_cpu_ms"]["mean"] == 0.5
    assert "tracking  pose availability 0.818 (lowest 0.714" in summary_text(r)


def test_report_tracking_section_of_pairs_never_tracked():
    """A couple that never overlaps and is never tracked (an untrained model never fixes):
    its scored pairs still count."""
    report = Report(EmulateOptions(vehicles=2, duration_s=1.0), "r")
    for step in range(3):
        report.add({"proc": "ego-0", "event": "pair", "t": step / 10, "ego": 0, "mate": 1,
                    "step": step, "overlap": False, "overlap_true": False, "tp": 0,
                    "fp": 0, "fn": 0, "pe_m": None, "re_deg": None, "tracked_overlap": step == 2,
                    "track_outcome": "no_track", "guided": False})  # fmt: skip
    t = report.build(interrupted=False, seconds=1.0)["tracking"]
    assert t["pairs"] == 3 and t["overlap_accuracy"] == pytest.approx(2 / 3)
    assert t["teammates_tracked"] == 0 and t["pose_availability"] is None


@pytest.mark.parametrize(
    "flags",
    [
        ["--budget", "foo"],
        ["--vehicles", "-1"],
        ["--rate-mbps", "-1"],
        ["--duration", "0"],
        ["--mode", "broadcast"],
        ["--run", "a/b"],
    ],
)
def test_bad_flags_are_argparse_errors(flags, capsys):
    with pytest.raises(SystemExit) as done:
        main(["emulate", *flags])
    assert done.value.code == 2
    assert "error" in capsys.readouterr().err


def test_a_team_budget_without_the_team_layer_is_an_error(capsys):
    assert main(["emulate", "--team-pairs", "4"]) == 2
    assert "needs --team" in capsys.readouterr().err


@pytest.mark.parametrize(
    "settings, message",
    [('{"guided": true}', "unknown setting 'guided'"), ("{oops", "is not JSON")],
)
def test_wrong_decision_settings_are_refused_before_anything_starts(settings, message, capsys):
    assert main(["emulate", "--decisions", settings]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_too_many_vehicles_is_an_error(capsys):
    assert main(["emulate", "--vehicles", "30"]) == 2
    assert "connected vehicles" in capsys.readouterr().err


# ------------------------------------------------------------------ real runs


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """An untrained NOPE saved in nope.checkpoint's format."""
    from nope.checkpoint import checkpoint_state, save_checkpoint
    from nope.model import NOPE

    path = tmp_path_factory.mktemp("model") / "untrained.pt"
    save_checkpoint(path, checkpoint_state(NOPE()))
    return path


class Run:
    """`python -m v2x emulate ...` in its own process group."""

    def __init__(self, tmp_path: Path, flags: list[str]):
        self.report_path = tmp_path / "report.json"
        self.events_path = tmp_path / "events.jsonl"
        argv = [sys.executable, "-m", "v2x", "emulate", *flags]
        argv += ["--report", str(self.report_path), "--events", str(self.events_path)]
        self.process = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # its own group: Ctrl-C to it, and cleanup, by group
        )
        self.group = self.process.pid
        self.output = ""

    def orchestrator_events(self) -> list[dict[str, Any]]:
        path = parts_dir_for(str(self.events_path)) / "orchestrator.jsonl"
        if not path.exists():
            return []
        lines = path.read_text().splitlines()
        return [json.loads(line) for line in lines if line.endswith("}")]

    def wait_for_event(self, kind: str, timeout: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for e in self.orchestrator_events():
                if e["event"] == kind:
                    return e
            assert self.process.poll() is None, "the run ended early"
            time.sleep(0.05)
        raise AssertionError(f"no {kind!r} event after {timeout} s")

    def pid_of(self, name: str) -> int:
        return next(
            e["pid"]
            for e in self.orchestrator_events()
            if e["event"] == "spawn" and e["name"] == name
        )

    def finish(self) -> tuple[int, dict[str, Any]]:
        self.output, _ = self.process.communicate(timeout=RUN_TIMEOUT_S)
        return self.process.returncode, json.loads(self.report_path.read_text())

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.events_path.read_text().splitlines()]

    def group_is_empty(self, timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                os.killpg(self.group, 0)
            except ProcessLookupError:
                return True
            time.sleep(0.05)
        return False

    def cleanup(self) -> None:
        """Whatever happened, no process of the run outlives the test."""
        try:
            os.killpg(self.group, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if self.process.poll() is None:
            self.process.wait(timeout=10)


@pytest.fixture
def start_run(tmp_path) -> Iterator:
    runs: list[Run] = []

    def start(flags: list[str]) -> Run:
        run = Run(tmp_path, flags)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.cleanup()


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = free_endpoint()
    stop = threading.Event()
    thread = threading.Thread(target=run_router, args=([endpoint], stop))
    thread.start()
    yield endpoint
    stop.set()
    thread.join(timeout=10)


def windows_on_air(events: list[dict[str, Any]], window: float) -> int:
    delivered = [e for e in events if e["proc"] == "channel" and e["event"] == "delivered"]
    sizes = [on_air_size(e["bytes"]) for e in delivered]
    return max_window_bytes([e["departure"] for e in delivered], sizes, window)


def lag_spread(events: list[dict[str, Any]]) -> float:
    """Largest minus smallest (arrival at ego 0 - delivery by the model), in seconds.

    Zenoh keeps each key's packets in order, so the n-th arrival from a sender is the n-th
    packet the channel delivered of it.
    """
    delivered: dict[str, list[float]] = {}
    arrived: dict[str, list[float]] = {}
    for e in events:
        if e["proc"] == "channel" and e["event"] == "delivered":
            delivered.setdefault(e["sender"], []).append(e["delivered"])
        elif e["proc"] == "ego-0" and e["event"] == "arrival":
            arrived.setdefault(e["sender"], []).append(e["t_arrival"])
    lags = [a - d for s in arrived for a, d in zip(arrived[s], delivered.get(s, []))]
    return max(lags) - min(lags)


def test_overloaded_run_stays_under_the_cap(start_run, checkpoint):
    rate_bps = 0.5e6
    # Three vehicles at 10 Hz with up to 6 kB each offer about twice the 62.5 kB/s.
    run = start_run(
        ["--vehicles", "3", "--duration", "4", "--rate-mbps", "0.5", "--budget", "6000",
         "--queue-kb", "32", "--seed", str(SEED), "--checkpoint", str(checkpoint),
         "--alternatives", "1"]
    )  # fmt: skip
    status, report = run.finish()
    assert status == 0, run.output
    assert run.group_is_empty()
    assert report["run"]["alternatives"] == 1  # the ego's matcher setting is on record
    channel, drops = report["channel"], report["drops"]
    assert channel["offered_bytes"] > 1.5 * rate_bps / 8 * 4  # really overloaded
    assert drops["queue"] > 0
    # Whole packets are counted at their last frame's departure, whose earlier frames may
    # have left before the window: the burst is the bucket depth plus one packet.
    events = run.events()
    largest = max(on_air_size(e["bytes"]) for e in events if e["event"] == "delivered")
    burst = DEFAULT_DEPTH_BYTES + largest
    for window in (0.25, 1.0):  # the radio model: exact, from the channel's departure times
        assert windows_on_air(events, window) <= rate_bps / 8 * window + burst
    # At the receiver, a packet arrives some lag after the model delivered it (the
    # channel's publish lag plus the Zenoh hops). Arrivals in any window of w seconds come
    # from deliveries in a window of w + (largest lag - smallest lag), so that is the bound;
    # the lags are measured, as they grow when the machine is busy.
    spread = lag_spread(events)
    assert spread < 0.5  # the transport itself must not hold packets back for long
    cap_bps = rate_bps * (1 + spread) + 8 * burst
    assert channel["max_window_throughput_bps"] <= cap_bps
    assert channel["throughput_bps"] > 0.6 * rate_bps  # the link was kept busy
    # Every packet the ego received decoded, and it scored pairs against ground truth.
    ego = report["ego"]["per_ego"]["0"]
    assert drops["decode"] == 0 and ego["decode_errors"] == 0
    assert ego["received"] == ego["decoded"] > 0
    # A secured run (the default): every packet signed within its budget, and verified.
    security = report["security"]
    assert security["mode"] == "secure" and security["rejected_total"] == 0
    assert security["verified"] == ego["received"]
    sent = [e["bytes"] for e in events if e["event"] == "sent"]
    assert sent and max(sent) <= 6000
    assert report["ego"]["pairs"] > 0
    assert report["ego"]["overlap_accuracy"] is not None
    assert report["latency_ms"]["p50"] > 0 and report["age_of_information_ms"]["p50"] > 0
    assert set(report["vehicles"]) == {"0", "1", "2"}
    assert all(v["sent"] >= 30 for v in report["vehicles"].values())  # of 40 steps in 4 s
    assert report["membership"]["left"] == []
    assert all(p["exitcode"] == 0 for p in report["processes"].values())
    assert "F1" in run.output and "drops" in run.output  # progress lines and the summary


def test_killed_vehicle_and_garbage(start_run, checkpoint, router):
    run_id = f"kill{os.getpid()}"
    # Insecure: the garbage is put on the router directly, as nobody could in a secured run.
    run = start_run(
        ["--vehicles", "3", "--duration", "5", "--seed", str(SEED), "--checkpoint",
         str(checkpoint), "--connect", router, "--run", run_id, "--insecure"]
    )  # fmt: skip
    go = run.wait_for_event("go")
    session = open_session("client", connect=[router])
    try:
        time.sleep(max(0.0, go["epoch_wall"] + 1.5 - time.time()))
        os.kill(run.pid_of("vehicle-1"), signal.SIGKILL)
        killed_at = time.time() - go["epoch_wall"]
        # Garbage on the delivery keys, as if the channel had forwarded a corrupt packet.
        for k, payload in enumerate([b"", b"junk", b"NOPG" + bytes(60), os.urandom(300)]):
            session.put(f"v2x/{run_id}/rx/{7 + k}", payload)
        session.put(f"v2x/{run_id}/rx/2", codec.encode(World(None, 0).observe(2).graph)[:-1])
        # Well-formed packets the ego cannot use: another model's feature width, and a
        # vehicle the world does not have. Skipped and counted, not fatal either.
        graph = World(None, SEED).observe(2).graph
        narrow = ObservationGraph(
            graph.positions, graph.features[:, :8], graph.class_ids, graph.confidences
        )
        session.put(f"v2x/{run_id}/rx/5", codec.encode(narrow, sender_id=5))
        session.put(f"v2x/{run_id}/rx/30", codec.encode(graph, sender_id=30))
        status, report = run.finish()
    finally:
        session.close()
    assert status == 1, run.output  # the killed vehicle is a run error
    assert run.group_is_empty()
    assert [(e["proc"], e["kind"]) for e in report["run"]["errors"]] == [("vehicle-1", "died")]
    assert [x["vehicle"] for x in report["membership"]["left"]] == ["1"]
    assert report["processes"]["vehicle-1"]["exitcode"] == -signal.SIGKILL
    # Senders that are not the run's vehicles are no vehicles of the report.
    assert set(report["vehicles"]) == {"0", "1", "2"}
    assert set(report["membership"]["unknown"]) == {"5", "7", "8", "9", "10", "30"}
    assert report["security"]["mode"] == "insecure" and "warning" in report["security"]
    assert report["drops"]["decode"] == 5  # counted, never fatal
    skipped = report["ego"]["skipped_pairs"]
    assert skipped["feature_dim"] == 1 and skipped["unknown_vehicle"] == 1
    # The others and the ego went on after the kill.
    late = [e for e in run.events() if e.get("t", 0) > killed_at + 1.0]
    assert {e["vehicle"] for e in late if e["event"] == "sent"} == {0, 2}
    assert any(e["event"] == "pair" for e in late)
    assert report["vehicles"]["0"]["sent"] >= 40  # of 50, allowing for a busy machine


def test_a_killed_channel_and_forged_packets_are_run_errors(start_run, checkpoint, router):
    run_id = f"forge{os.getpid()}"
    run = start_run(
        ["--vehicles", "2", "--duration", "3", "--seed", str(SEED), "--checkpoint",
         str(checkpoint), "--connect", router, "--run", run_id, "--insecure"]
    )  # fmt: skip
    go = run.wait_for_event("go")
    session = open_session("client", connect=[router])
    try:
        # A vehicle that is not the run's, by its liveliness token only.
        token = session.liveliness().declare_token(f"v2x/{run_id}/alive/17")
        time.sleep(max(0.0, go["epoch_wall"] + 1.0 - time.time()))
        # Vehicle 1's packets, put straight on its delivery key: no channel carried them.
        forged = codec.encode(World(None, SEED).observe(1).graph, sender_id=1)
        for _ in range(2):
            session.put(f"v2x/{run_id}/rx/1", forged)
        time.sleep(0.2)
        os.kill(run.pid_of("channel"), signal.SIGKILL)
        status, report = run.finish()
        token.undeclare()
    finally:
        session.close()
    assert status == 1, run.output
    assert run.group_is_empty()
    errors = {(e["proc"], e["kind"]) for e in report["run"]["errors"]}
    assert errors == {("channel", "died"), ("vehicle-1", "counts")}, report["run"]["errors"]
    died = next(e for e in report["run"]["errors"] if e["kind"] == "died")
    assert died["exitcode"] == -signal.SIGKILL and "before the shutdown" in died["error"]
    assert {x["vehicle"] for x in report["membership"]["joined"]} == {"0", "1"}
    assert report["membership"]["unknown"]["17"]["joined"] == 1
    assert "ERROR     channel (died)" in run.output


def test_ctrl_c_stops_everything_and_reports(start_run):
    # The shipped model: in this town vehicles 0 and 1 overlap from the start, so the ego
    # has a track of 1 within the 2 s.
    run = start_run(["--vehicles", "2", "--duration", "30", "--seed", str(SEED)])
    go = run.wait_for_event("go")
    time.sleep(max(0.0, go["epoch_wall"] + 2.0 - time.time()))
    os.killpg(run.group, signal.SIGINT)  # what a terminal does on Ctrl-C
    status, report = run.finish()
    assert status == 130, run.output
    assert run.group_is_empty()
    assert report["run"]["interrupted"] is True
    assert 1.5 < report["run"]["seconds"] < 10
    assert report["vehicles"]["0"]["sent"] >= 15 and report["ego"]["pairs"] > 0
    assert run.events()[-1]["event"] in ("stop", "stats", "exit")  # the log is complete
    kinds = {e["event"] for e in run.events()}
    assert {"vehicle_stop", "ego_stop", "stats", "stop"} <= kinds
    # The ego's tracker: a track event of 1 at its frames, the section filled.
    events = run.events()
    tracks = [e for e in events if e["event"] == "track" and e["state"] != "dropped"]
    assert tracks and {e["teammate"] for e in tracks} == {1}
    assert all(len(e["pose"]) == 3 and len(e["covariance"]) == 9 for e in tracks)
    frames = [e["step"] for e in events if e["event"] == "track_frame"]
    assert frames == sorted(set(frames)) and len(frames) >= 15
    pairs = [e for e in events if e["event"] == "pair"]
    assert all("tracked_overlap" in e and "track_outcome" in e for e in pairs)
    t = report["tracking"]
    assert t["frames"] == len(frames) and t["teammates_tracked"] == 1
    assert t["pairs"] >= report["ego"]["pairs"] - 2  # all but those beyond the ego's odometry
    assert t["pose_availability"] is not None and t["errors"] == 0


def test_a_run_with_the_team_layer_reports_its_frames(start_run, checkpoint):
    run = start_run(
        ["--vehicles", "4", "--duration", "4", "--seed", str(SEED), "--checkpoint",
         str(checkpoint), "--insecure", "--team", "--team-pairs", "2"]
    )  # fmt: skip
    status, report = run.finish()
    assert status == 0, run.output
    team = report["team"]
    assert team["enabled"] and team["errors"] == 0
    frames = [e for e in run.events() if e["event"] == "team"]
    assert team["team_frames"] == len(frames) > 20  # one per step of the 40, from 300 ms on
    # 3 teammates, 3 pairs of them, at most 2 planned per frame
    assert all(e["pairs_planned"] <= 2 for e in frames)
    assert 0 < team["pairs_decided"] <= team["pairs_planned"]
    assert team["pairs_unscored"] == (
        team["pairs_planned"] - team["pairs_decided"] - team["pairs_decided_late"]
    )
    assert {t["teammate"] for e in frames for t in e["teammates"]} == {1, 2, 3}
    assert "team      pose availability" in run.output


def test_the_ego_replaces_a_wrong_noise_declaration_by_its_estimate(start_run, tmp_path):
    """Teammates whose depth errs 10 % while they declare 5 %: the ego, with the shipped
    model, measures it from the matches it verifies and assumes its estimate instead."""
    config = tmp_path / "wrong.json"
    config.write_text(
        json.dumps({"world": {"depth_rel_sigma": 0.10, "declared_depth_rel_sigma": 0.05}})
    )
    run = start_run(
        ["--vehicles", "3", "--duration", "8", "--seed", str(SEED), "--config", str(config),
         "--insecure"]
    )  # fmt: skip
    status, report = run.finish()
    assert status == 0, run.output
    assumed = report["noise"]
    assert assumed, "no teammate's noise was re-estimated"
    for entry in assumed.values():
        assert entry["declared"]["depth_rel_sigma"] == pytest.approx(0.05, abs=1e-4)
        assert 0.07 < entry["assumed"]["depth_rel_sigma"] < 0.14
        assert entry["assumed"]["bearing_sigma_deg"] == entry["declared"]["bearing_sigma_deg"]
        assert entry["samples"] >= 100
    events = [e for e in run.events() if e["event"] == "noise"]
    assert len(events) >= len(assumed)
