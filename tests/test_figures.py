"""The pair figure of `v2x show`: size, labelled views, one colour per meaning, a bird's-eye
panel that keeps both vehicles in view, and the result written on it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nope.dataset import Dataset, PairRecord
from nope.pose import quaternion_from_yaw
from v2x.birds_eye import birds_eye_limits, yaw_of
from v2x.figures import (
    FIGURE_WIDTH_PX,
    SUPPORTED_EXTENSIONS,
    PairFigure,
    draw_pair,
    legend_colours,
    pair_figure,
    result_lines,
    write_png,
)
from v2x.palette import PALETTE, distinct


@pytest.fixture(scope="module")
def test_split(small_dataset) -> Dataset:
    return Dataset(small_dataset, "test")


def distance_apart(pair: PairRecord) -> float:
    return float(np.linalg.norm(pair.relative_pose[:2]))


def figure_pixel(drawn: PairFigure, xy_fraction: tuple[float, float]) -> tuple[int, int]:
    """(column, row) in the rendered image of a point given in figure fractions."""
    width, height = drawn.figure.get_size_inches() * drawn.figure.dpi
    return int(round(xy_fraction[0] * width - 0.5)), int(round((1 - xy_fraction[1]) * height - 0.5))


def bgr(colour: str) -> np.ndarray:
    return np.array([int(colour[k : k + 2], 16) for k in (5, 3, 1)])


def test_truth_figure_has_its_size_labelled_separated_views_and_a_legend(test_split):
    drawn = draw_pair(test_split, 0)
    image = drawn.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == FIGURE_WIDTH_PX
    assert 1000 <= image.shape[0] <= 1300
    assert "ego view" in drawn.ego_view.get_title(loc="left")
    assert "teammate view" in drawn.mate_view.get_title(loc="left")
    ego_box, mate_box = drawn.ego_view.bbox, drawn.mate_view.bbox
    assert mate_box.x0 - ego_box.x1 >= 20  # a visible gap between the views
    labels = [text.get_text() for text in drawn.legend.get_texts()]
    pair = test_split[0]
    assert any(f"true correspondence ({len(pair.correspondences())})" in t for t in labels)
    assert len(drawn.lines["true correspondence"]) == len(pair.correspondences())
    assert distinct(legend_colours(drawn.legend))


def test_palette_has_one_distinct_colour_per_meaning():
    assert len(set(PALETTE.values())) == len(PALETTE)
    assert distinct(list(PALETTE.values()))


def test_far_teammate_lies_inside_the_birds_eye_panel(test_split):
    k = max(range(len(test_split)), key=lambda k: distance_apart(test_split[k]))
    pair = test_split[k]
    assert distance_apart(pair) > 100  # the case that used to clip
    drawn = draw_pair(test_split, k)
    drawn.render()  # applies the equal aspect
    box = drawn.birds_eye.bbox
    for xy in (pair.relative_pose[:2], np.zeros(2)):
        u, v = drawn.birds_eye.transData.transform(xy)
        assert box.x0 + 15 < u < box.x1 - 15 and box.y0 + 15 < v < box.y1 - 15
    # the panel uses its space: the vehicles span most of its width or height
    ego_px = drawn.birds_eye.transData.transform((0.0, 0.0))
    mate_px = drawn.birds_eye.transData.transform(pair.relative_pose[:2])
    spread = np.abs(mate_px - ego_px)
    assert spread[0] > 0.5 * box.width or spread[1] > 0.5 * box.height


def test_birds_eye_limits_keep_every_spot_inside_at_one_scale():
    spots = np.array([[0.0, 0.0], [-350.0, -330.0], [-340.0, -300.0], [20.0, 15.0]])
    box_px = (1200.0, 460.0)
    (x0, x1), (y0, y1) = birds_eye_limits(spots, box_px)
    assert np.all((spots[:, 0] > x0) & (spots[:, 0] < x1))
    assert np.all((spots[:, 1] > y0) & (spots[:, 1] < y1))
    assert (x1 - x0) / box_px[0] == pytest.approx((y1 - y0) / box_px[1])
    (x0, x1), _ = birds_eye_limits(np.zeros((1, 2)), box_px)
    assert x1 - x0 >= 40.0  # never zoomed in on a single point


def test_model_matches_are_drawn_in_their_colours(test_split):
    k = next(k for k in range(len(test_split)) if len(test_split[k].correspondences()) >= 3)
    pair = test_split[k]
    truth = pair.correspondences()
    i, j = (int(v) for v in truth[0])
    unmatched_mate_nodes = sorted(set(range(len(pair.mate.positions))) - set(truth[:, 1]))
    assert unmatched_mate_nodes, "the test needs a teammate node without a true match"
    claimed = np.array([[i, j], [i, unmatched_mate_nodes[-1]]])
    estimate = pair.relative_pose.copy()
    drawn = draw_pair(test_split, k, matches=claimed, estimate=estimate)
    lines = drawn.lines
    assert [len(lines[key]) for key in ("correct match", "wrong match", "missed match")] == [
        1,
        1,
        len(truth) - 1,
    ]
    assert "true correspondence" not in lines
    image = drawn.render()
    for key in ("correct match", "wrong match"):
        (line,) = lines[key]
        assert line.get_color() == PALETTE[key]
        column, row = figure_pixel(drawn, (line.get_xdata()[1], line.get_ydata()[1]))
        centre = image[row - 1 : row + 2, column - 1 : column + 2].reshape(-1, 3).astype(int)
        nearest = np.abs(centre - bgr(PALETTE[key])).sum(axis=1).min()
        assert nearest <= 12, f"{key} end point is {centre.tolist()}, not {PALETTE[key]}"
    labels = [text.get_text() for text in drawn.legend.get_texts()]
    assert "wrong predicted match (1)" in labels and "correct predicted match (1)" in labels
    assert f"missed true match ({len(truth) - 1})" in labels
    assert any("estimated pose" in label for label in labels)
    assert distinct(legend_colours(drawn.legend))


def test_header_states_the_model_result_and_the_pose_error(test_split):
    pair = next(p for p in test_split if len(p.correspondences()) >= 2)
    truth = pair.correspondences()
    claimed = np.array([truth[0], [truth[0][0], truth[1][1]]])
    estimate = pair.relative_pose.copy()
    estimate[0] += 1.0
    estimate[3:7] = quaternion_from_yaw(yaw_of(pair.relative_pose) + np.radians(3.0))
    first, second = result_lines(pair, claimed, estimate)
    assert f"2 matches, 1 correct of 2 claimed ({len(truth)} true)" in first
    assert "overlap: model says yes, truth yes (right)" in second
    assert "pose error: position 1.00 m, rotation 3.0°" in second
    first, second = result_lines(pair, claimed, None)
    assert "overlap: model says no, truth yes (wrong)" in second
    assert "no pose estimated" in second
    first, second = result_lines(pair, None, None)
    assert f"ground truth: overlap yes, {len(truth)} true correspondences" in first
    assert second.startswith("teammate ") and ("ahead" in second or "behind" in second)


def test_estimate_far_off_does_not_shrink_the_panel(test_split):
    k = next(k for k in range(len(test_split)) if test_split[k].overlap)
    pair = test_split[k]
    estimate = pair.relative_pose.copy()
    estimate[:2] += 5000.0
    drawn = draw_pair(test_split, k, matches=np.zeros((0, 2), int), estimate=estimate)
    (x0, x1) = drawn.birds_eye.get_xlim()
    assert x1 - x0 < 1000  # scaled on the scene, not on the stray estimate
    texts = [t.get_text() for t in drawn.birds_eye.texts]
    assert any("estimate off the panel" in t for t in texts)


def test_pair_figure_and_write_png_round_trip(test_split, tmp_path):
    assert ".png" in SUPPORTED_EXTENSIONS
    image = pair_figure(test_split, 1)
    path = tmp_path / "sub" / "pair.png"
    write_png(path, image)
    assert np.array_equal(cv2.imread(str(path)), image)
    with pytest.raises(ValueError, match="cannot write"):
        write_png(tmp_path / "pair.gif", image)
