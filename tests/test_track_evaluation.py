"""`v2x evaluate --sequences`: single-frame and tracked decisions on the same frames."""

from __future__ import annotations

import json

import pytest
from helpers import v2x

from nope.sequence_metrics import KEYS


def test_tracked_and_single_frame_are_judged_on_the_same_frames(tracks_dataset, tmp_path):
    out = tmp_path / "m.json"
    result = v2x("evaluate", "--data", tracks_dataset, "--sequences", "--json", out)
    assert result.returncode == 0, result.stderr
    metrics = json.loads(out.read_text())
    single, tracked = metrics["single_frame"], metrics["tracked"]
    assert set(single) == set(tracked) == set(KEYS)
    assert single["frames"] == tracked["frames"] == 3 * 30 and tracked["tracks"] == 3
    # The track carries the pose through frames where one frame gives none.
    assert tracked["pose_availability"] >= single["pose_availability"]
    assert "single frame" in result.stdout and "tracked" in result.stdout


def test_a_dataset_of_pairs_is_refused(small_dataset, tmp_path):
    result = v2x("evaluate", "--data", small_dataset, "--sequences", "--json", tmp_path / "m")
    assert result.returncode == 2 and "holds pairs, not tracks" in result.stderr


def test_decision_settings_are_taken_and_recorded(tracks_dataset, tmp_path):
    out = tmp_path / "m.json"
    settings = (
        '{"guided_fixes": false, "pooled_fixes": true, "pooled": {"min_objects": 6},'
        ' "tracker": {"estimate_drift": false}}'
    )
    result = v2x("evaluate", "--data", tracks_dataset, "--sequences", "--max-tracks", "1",
                 "--decisions", settings, "--json", out)  # fmt: skip
    assert result.returncode == 0, result.stderr
    decisions = json.loads(out.read_text())["decisions"]
    assert not decisions["guided_fixes"] and decisions["pooled"] == {"min_objects": 6}
    assert decisions["tracker"] == {"estimate_drift": False}


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--sequences", "--decisions", "{oops"], "--decisions is not JSON"),
        (["--sequences", "--decisions", "[1]"], "must be a JSON object"),
        (["--sequences", "--decisions", '{"guided": 1}'], "unknown setting 'guided'"),
        (["--sequences", "--decisions", '{"pooled": {"k": 1}}'], "matching setting 'k'"),
        (["--sequences", "--decisions", '{"tracker": {"k": 1}}'], "unknown tracker setting 'k'"),
        (["--sequences", "--decisions", '{"tracker": [1]}'], "tracker must be an object"),
        (["--sequences", "--decisions", '{"tracker": {"window_s": 0}}'], "window_s must be > 0"),
        (["--decisions", "{}"], "--decisions needs --sequences"),
    ],
)
def test_wrong_decision_settings_are_refused_in_one_line(tracks_dataset, tmp_path, extra, message):
    out = tmp_path / "m.json"
    result = v2x("evaluate", "--data", tracks_dataset, *extra, "--json", out)
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
