"""The figures of `v2x show`. The pair figure: size, labelled views, one colour per meaning, a
bird's-eye panel that keeps both vehicles in view, and the result written on it. The track
figure (--track): truth against the tracked estimate, its ellipses, the single-frame poses,
a panel that keeps the whole trajectory inside."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.lines import Line2D

from nope.dataset import Dataset, PairRecord
from nope.pose import quaternion_from_yaw
from v2x import cli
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
from v2x.track_figure import (
    TRACK_FIGURE_HEIGHT_PX,
    TRACK_FIGURE_WIDTH_PX,
    TrackScene,
    draw_track,
    load_track_scene,
    locate_track,
)
from v2x.track_timeline import overlap_periods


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


# --- the track figure (`v2x show --track K`) -----------------------------------------------


def synthetic_scene(steps: int = 60, stray_fix: bool = False) -> TrackScene:
    """The ego drives ahead at 8 m/s, the teammate crosses 30 m ahead; the tracked pose
    follows 0.3 m off with a covariance that grows while the views do not overlap."""
    seconds = np.arange(steps) / 10.0
    ego = np.stack([8.0 * seconds, np.zeros(steps), np.zeros(steps)], axis=1)
    truth = np.stack([30.0 + 2 * seconds, -20.0 + 6 * seconds, np.full(steps, 1.2)], axis=1)
    overlap = (seconds < 2.0) | (seconds >= 4.5)
    tracked = truth + np.array([0.3, 0.0, 0.0])
    tracked[:5] = np.nan  # no pose before the first fix
    sigma = np.where(overlap, 0.2, 0.2 + 0.4 * np.abs(seconds - 2.0))
    covariance = sigma[:, None, None] ** 2 * np.eye(2)
    single = np.where(overlap[:, None], truth + np.array([0.0, 0.8, 0.0]), np.nan)
    if stray_fix:
        single[10] = [5000.0, 5000.0, 0.0]
    metrics = {"pose_availability": 0.9, "pe_median_m": 0.3, "overlap_accuracy": 0.95}
    metrics |= {"re_median_deg": 0.2, "time_to_first_fix_s": 0.5}
    return TrackScene(
        split="test",
        index=7,
        ego_vehicle=2,
        mate_vehicle=5,
        seconds=seconds,
        overlap=overlap,
        ego=ego,
        truth=truth,
        tracked=tracked,
        tracked_covariance=covariance,
        tracked_confident=np.isfinite(tracked[:, 0]),
        single=single,
        single_pe=np.where(overlap, 0.8, np.nan),
        tracked_pe=np.where(np.isfinite(tracked[:, 0]), 0.3, np.nan),
        metrics={"single_frame": dict(metrics, pose_availability=0.5), "tracked": metrics},
        buildings=np.array([[[40.0, 5.0], [60.0, 5.0], [60.0, 25.0], [40.0, 25.0]]]),
    )


def test_track_figure_draws_truth_estimate_ellipses_and_fixes():
    scene = synthetic_scene()
    drawn = draw_track(scene)
    image = drawn.render()
    assert image.shape == (TRACK_FIGURE_HEIGHT_PX, TRACK_FIGURE_WIDTH_PX, 3)
    truth, tracked = drawn.artists["truth"], drawn.artists["tracked"]
    assert truth.get_color() == PALETTE["teammate"]
    assert tracked.get_color() == PALETTE["tracked estimate"]
    assert np.allclose(truth.get_xydata(), scene.truth[:, :2])
    assert np.allclose(tracked.get_xydata(), scene.tracked[:, :2], equal_nan=True)
    # 2-sigma ellipses every second from the first pose (step 5): 5, 15, ..., 55
    ellipses = drawn.artists["ellipses"]
    assert [e.center for e in ellipses] == [tuple(scene.tracked[k, :2]) for k in range(5, 60, 10)]
    for ellipse, k in zip(ellipses, range(5, 60, 10)):
        sigma = np.sqrt(scene.tracked_covariance[k][0, 0])
        assert ellipse.width == pytest.approx(4 * sigma) and ellipse.axes is drawn.birds_eye
    assert ellipses[3].width > ellipses[0].width  # grown while the views did not overlap
    # the close-up shows the largest ellipse, at 3.5 s, and the truth of that frame
    assert "zoom at 3.5 s" in drawn.zoom.get_title(loc="right")
    (x0, x1), (y0, y1) = drawn.zoom.get_xlim(), drawn.zoom.get_ylim()
    for x, y in (scene.tracked[35, :2], scene.truth[35, :2]):
        assert x0 < x < x1 and y0 < y < y1
    assert x1 - x0 < 20  # a close-up
    fixes = drawn.artists["single"].get_offsets()
    assert np.sum(np.all(np.isfinite(fixes), axis=1)) == int(scene.overlap.sum())
    # two overlap periods, marked under the truth and shaded over time
    assert len(drawn.artists["overlap"]) == 2
    assert overlap_periods(scene.seconds, scene.overlap) == [(0, 19), (45, 59)]
    labels = " ".join(text.get_text() for text in drawn.legend.get_texts())
    assert "tracked estimate (55 of 60 frames)" in labels and "2σ position ellipse" in labels
    assert "single-frame pose" in labels and "frames whose views truly overlap" in labels


def test_track_panel_keeps_the_whole_trajectory_and_its_text_inside():
    drawn = draw_track(synthetic_scene(stray_fix=True))
    drawn.render()  # applies the equal aspect
    box = drawn.birds_eye.bbox
    scene = synthetic_scene()
    for points in (scene.ego[:, :2], scene.truth[:, :2], scene.tracked[5:, :2]):
        u, v = drawn.birds_eye.transData.transform(points).T
        assert np.all((box.x0 < u) & (u < box.x1) & (box.y0 < v) & (v < box.y1))
    (x0, x1) = drawn.birds_eye.get_xlim()
    assert x1 - x0 < 500  # the stray fix 5 km off does not shrink the scene
    assert drawn.off_panel == 1
    assert any("1 too far off to show" in t.get_text() for t in drawn.legend.get_texts())
    renderer = drawn.figure.canvas.get_renderer()
    width = drawn.figure.bbox.width
    for text in drawn.figure.texts + [drawn.legend.get_title()]:
        extent = text.get_window_extent(renderer)
        assert 0 <= extent.x0 and extent.x1 <= width, text.get_text()
    assert drawn.legend.get_window_extent(renderer).x1 <= width


def test_track_figure_colours_are_distinct_per_meaning():
    drawn = draw_track(synthetic_scene())
    colours = []
    for handle in drawn.legend.legend_handles:
        colours.append(
            to_hex(handle.get_color() if isinstance(handle, Line2D) else handle.get_facecolor())
        )
    keys = ["ego", "teammate", "overlap period", "tracked estimate", "estimate"]
    keys += ["reference line", "building"]
    assert colours == [PALETTE[k].lower() for k in keys]  # a tuple entry: its line first
    assert distinct(colours)


def test_track_scene_places_estimates_with_the_egos_true_pose(tracks_dataset):
    dataset = Dataset(tracks_dataset, "test")
    scene = load_track_scene(dataset, 1)
    assert len(scene.seconds) == 30 and scene.split == "test" and scene.index == 1
    assert np.allclose(scene.ego[0], 0.0)  # the frame of the ego at the track's start
    posed = np.isfinite(scene.tracked_pe)
    assert posed.any()
    gap = np.linalg.norm(scene.tracked[posed, :2] - scene.truth[posed, :2], axis=1)
    assert np.allclose(gap, scene.tracked_pe[posed], atol=0.05)  # the panel shows the error
    assert scene.buildings is not None and scene.buildings.shape[1:] == (4, 2)
    with pytest.raises(IndexError, match="track 3 out of range"):
        locate_track(dataset, 3)


def test_show_track_writes_the_figure_and_refuses_what_it_cannot_draw(
    tracks_dataset, small_dataset, tmp_path, capsys
):
    png = tmp_path / "track.png"
    assert cli.main(["show", str(tracks_dataset), "--track", "0", "--out", str(png)]) == 0
    assert cv2.imread(str(png)).shape == (TRACK_FIGURE_HEIGHT_PX, TRACK_FIGURE_WIDTH_PX, 3)
    assert "track 0: 30 frames" in capsys.readouterr().out
    assert cli.main(["show", str(tracks_dataset), "--track", "9", "--out", str(png)]) == 2
    assert "track 9 out of range: the test split has 3 tracks" in capsys.readouterr().err
    assert cli.main(["show", str(small_dataset), "--track", "0", "--out", str(png)]) == 2
    assert "holds pairs, not tracks" in capsys.readouterr().err
    bad = tmp_path / "track.gif"
    assert cli.main(["show", str(tracks_dataset), "--track", "0", "--out", str(bad)]) == 2
    assert not bad.exists()
