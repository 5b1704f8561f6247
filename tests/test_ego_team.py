"""The team layer in the emulator: v2x.ego_team and the report's "team" section."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from nope.graph import ObservationGraph
from nope.odometry import Odometry
from nope.team import TeamConfig
from nope.tracking import Tracker
from v2x.cli import main
from v2x.ego_team import LAG_STEPS, EgoTeam, next_budget
from v2x.ego_truth import joined_members
from v2x.emulator.options import EmulateOptions
from v2x.emulator.report import Report


def graph() -> ObservationGraph:
    positions = np.array([[10.0, 0, 1], [20, 2, 1], [30, -2, 1]], np.float32)
    return ObservationGraph(positions, np.ones((3, 8), np.float32), np.zeros(3), np.ones(3))


def packet(step: int) -> SimpleNamespace:
    odometry = Odometry(0, step, np.zeros(3), np.eye(3) * 1e-8)
    return SimpleNamespace(graph=graph(), odometry=odometry)


def no_match() -> SimpleNamespace:
    return SimpleNamespace(
        overlap=False,
        geometric_success=False,
        matches=np.zeros((0, 2), np.int64),
        pose=np.full(7, np.nan),
        num_inliers=0,
        match_probs=None,
    )


def truth(step, packets):
    return {m: np.array([5.0 * m, 0, 0, 1, 0, 0, 0]) for m in packets}, {0}


def test_the_team_layer_plans_within_its_budget_carries_what_found_no_room_and_adapts():
    events = []
    team = EgoTeam(lambda kind, **f: events.append({"event": kind, **f}), 0, TeamConfig(), 50)
    tracker = Tracker()
    mates = range(1, 9)  # 8 teammates: 28 pairs, more than the 24 of a frame
    for s in range(14):
        tracker.ego_odometry(Odometry(0, s, np.zeros(3), np.eye(3) * 1e-8))
        for m in mates:
            team.packet(m, s, packet(s))
        team.tick(s, tracker, truth)
        # The worker has room for 5 pairs per step.
        for job in team.take(5):
            team.result(job, no_match())
    frames = [e for e in events if e["event"] == "team"]
    assert [e["step"] for e in frames] == list(range(0, 14 - LAG_STEPS - 1))
    planned = [e["pairs_planned"] for e in frames]
    decided = [e["pairs_decided"] for e in frames]
    late = [e["pairs_decided_late"] for e in frames]
    # A full budget at first. The worker takes 5 of its 24; the other 19 wait one frame,
    # which then plans none of its own: they fill the new budget of 5.
    assert planned[:2] == [24, 0] and decided[:2] == [5, 0] and late[1] == 5
    # The 14 it still had no room for are unscored; after that nothing is.
    assert TeamConfig().pairs_per_frame == 24 and team.stats.pairs_unscored == 14
    # Then the budget probes one more (6), the extra pair waits and is decided late, and
    # the next frame plans one less: 5 pairs per step, as the worker takes.
    assert planned[2:] == [5, 6, 4, 6, 4, 6, 4, 6]
    # Each event's late pairs were decided during that frame: 5 answers every step.
    assert [d + n for d, n in zip(decided, late)] == [5] * len(frames)
    stats = team.stats
    assert stats.pairs_planned == (
        stats.pairs_decided + stats.pairs_decided_late + stats.pairs_unscored + team.waiting
    )
    assert team.errors == 0


def test_a_pair_answered_after_its_frame_is_still_decided_and_counted_late():
    events = []
    team = EgoTeam(lambda kind, **f: events.append({"event": kind, **f}), 0, TeamConfig(), 50)
    decided = []
    real = team.team.decide_pair
    team.team.decide_pair = lambda pair, step, *rest: (
        decided.append(step) or real(pair, step, *rest)
    )
    tracker = Tracker()
    held = []  # the first frame's first job, out at the worker while its frame is finished
    for s in range(8):
        tracker.ego_odometry(Odometry(0, s, np.zeros(3), np.eye(3) * 1e-8))
        for m in (1, 2, 3):
            team.packet(m, s, packet(s))
        team.tick(s, tracker, truth)
        for job in held:  # its answer comes one tick late
            team.result(job, no_match())
        jobs = team.take(3)
        held = jobs[:1] if jobs and not decided else []
        for job in jobs[len(held) :]:
            team.result(job, no_match())
    frames = [e for e in events if e["event"] == "team"]
    first = frames[0]
    assert first["pairs_planned"] == 3 and first["pairs_decided"] == 2
    assert sum(e["pairs_decided_late"] for e in frames) == 1
    assert team.stats.pairs_decided_late == 1 and team.stats.pairs_unscored == 0
    assert decided.count(first["step"]) == 3  # the late one went to its pair's track too


def test_the_budget_probes_for_room_only_after_the_worker_answered_all_that_was_queued():
    assert next_budget(24, queued=6, answered=6) == 7
    assert next_budget(24, queued=24, answered=24) == 24  # never past pairs_per_frame
    assert next_budget(24, queued=7, answered=5) == 5
    assert next_budget(24, queued=3, answered=0) == 0
    assert next_budget(24, queued=0, answered=0) == 1  # a starved frame tries again


def test_a_path_of_overlapping_views_joins_members_to_the_ego():
    ids = {0: np.array([1, 2, -1]), 3: np.array([2, 7]), 5: np.array([7, 9]), 6: np.array([11])}
    assert joined_members(0, ids) == {0, 3, 5}  # 5 through 3; 6 shares nothing; -1 is noise


def team_event(step, teammates, planned=4, decided=4):
    return {
        "event": "team",
        "proc": "ego-0",
        "ego": 0,
        "step": step,
        "teammates": teammates,
        "edges": [[0, 1, "direct"], [1, 2, "teammates"]],
        "removed": [],
        "loops": 0,
        "inconsistent": 0,
        "pairs_planned": planned,
        "pairs_decided": decided,
        "team_ms": 2.0,
    }


def mate(m, joined, pe, direct=True):
    return {"teammate": m, "joined": joined, "pe_m": pe, "re_deg": None if pe is None else 0.5,
            "direct": direct}  # fmt: skip


def test_report_team_section():
    report = Report(EmulateOptions(vehicles=3, duration_s=1.0), "r")
    report.add(team_event(0, [mate(1, True, 0.5), mate(2, False, None)], planned=4, decided=2))
    report.add(team_event(1, [mate(1, True, 0.4), mate(2, True, 1.0, direct=False)]))
    report.add(team_event(2, [mate(1, True, None), mate(2, True, 8.0, direct=False)]))
    t = report.build(interrupted=False, seconds=1.5)["team"]
    assert t["enabled"] and t["team_frames"] == 3
    # Joined frames: 1 at 0, 1, 2 (2 good); 2 at 1, 2 (1 good, one 8 m off)
    assert t["pose_availability"] == pytest.approx(3 / 5)
    assert t["per_teammate"] == {"0/1": pytest.approx(2 / 3), "0/2": pytest.approx(1 / 2)}
    assert t["false_pose_rate"] == pytest.approx(1 / 4)
    assert t["poses_through"] == pytest.approx(2 / 5)
    assert (t["pairs_planned"], t["pairs_decided"], t["pairs_unscored"]) == (12, 10, 2)


def test_a_run_without_the_team_layer_says_so():
    report = Report(EmulateOptions(vehicles=2, duration_s=1.0), "r")
    assert report.build(interrupted=False, seconds=1.0)["team"] == {"enabled": False}


def write_log(path, events) -> None:
    path.write_text("\n".join(json.dumps(e) for e in events) + "\n")


def posed(m, direct, path):
    pose, truth = [10.0 * m, 2.0, 0.1], [10.0 * m, 2.5, 0.1]
    covariance = [0.04, 0, 0, 0, 0.04, 0, 0, 0, 1e-4]
    return {**mate(m, True, 0.5, direct), "pose": pose, "truth": truth, "covariance": covariance,
            "path": path}  # fmt: skip


def test_show_team_draws_the_frame_with_the_most_teammates_through_others(tmp_path, capsys):
    log = tmp_path / "events.jsonl"
    first = team_event(5, [posed(1, True, [0, 1]), {**mate(2, False, None), "truth": [40, 9, 0]}])
    second = team_event(6, [posed(1, True, [0, 1]), posed(2, False, [0, 1, 2])])
    write_log(log, [{"event": "arrival", "proc": "ego-0"}, first, second])
    out = tmp_path / "team.png"
    assert main(["show", str(log), "--team", "--out", str(out)]) == 0
    assert "team frame at step 6: 2 of 2 teammates posed" in capsys.readouterr().out
    assert cv2.imread(str(out)) is not None
    assert main(["show", str(log), "--team", "--step", "5", "--out", str(out)]) == 0


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no such file"),
        ('{"event": "arrival"}\n', "no team events"),
        ("{oops\n", "not a JSON line"),
    ],
)
def test_show_team_refuses_a_log_it_cannot_draw_in_one_line(tmp_path, capsys, content, message):
    log = tmp_path / "events.jsonl"
    if content is not None:
        log.write_text(content)
    assert main(["show", str(log), "--team", "--out", str(tmp_path / "t.png")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
