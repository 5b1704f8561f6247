"""The metrics that judge single-frame and tracked decisions over tracks."""

from __future__ import annotations

import pytest

from nope.sequence_metrics import KEYS, Frame, sequence_metrics


def test_each_figure_counts_what_it_says():
    frames = [
        # track 0: no fix for 1 s, then a good pose, a coasted good one, a 6 m false one
        Frame(0, 0.0, True, False, None, None),
        Frame(0, 1.0, True, True, 0.5, 1.0),
        Frame(0, 1.1, False, False, 1.5, 2.0),
        Frame(0, 1.2, False, True, 6.0, 1.0),
        # track 1: never a pose; the non-overlap is called right once
        Frame(1, 0.0, False, False, None, None),
        Frame(1, 0.1, False, True, None, None),
    ]
    m = sequence_metrics(frames)
    assert set(m) == set(KEYS)
    assert m["overlap_accuracy"] == pytest.approx(3 / 6)
    assert m["nda"] == pytest.approx(2 / 4)  # frames 2 and 4 of the 4 non-overlapping
    assert m["pose_availability"] == pytest.approx(2 / 3)  # from the first fix of track 0
    assert m["pe_median_m"] == pytest.approx(1.5) and m["re_median_deg"] == pytest.approx(1.0)
    assert m["false_track_rate"] == pytest.approx(1 / 3)
    assert m["time_to_first_fix_s"] == pytest.approx(1.0)
    assert (m["tracks"], m["tracks_with_fix"], m["frames"]) == (2, 1, 6)


def test_an_unconfident_pose_is_no_false_track_and_nothing_is_none_safe():
    frames = [Frame(0, 0.0, True, True, 9.0, 1.0, confident=False)]
    m = sequence_metrics(frames)
    assert m["false_track_rate"] is None and m["pose_availability"] == 0.0
    empty = sequence_metrics([])
    assert empty["overlap_accuracy"] is None and empty["tracks"] == 0
