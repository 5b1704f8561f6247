"""Figures of a dataset pair: both camera views with the correspondences drawn between them,
a bird's-eye view of the ego, the teammate's true pose and (when given) its estimate, a
legend, and the result written above.

Every colour means one thing (PALETTE): the match lines are coloured by what they are
(true correspondence; a model's correct, wrong or missed match), the vehicles by who they
are (ego, teammate at its true pose, teammate at the estimated pose). The figure is drawn
with matplotlib (Agg, no display) into a fixed-size canvas of FIGURE_WIDTH_PX pixels.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from nope import geometry
from nope.dataset import Dataset, DatasetError, PairRecord
from v2x.birds_eye import birds_eye, buildings_in_ego_frame, yaw_of
from v2x.palette import LINE_EDGE, PALETTE
from v2x.world import DatasetConfig, World
from v2x.world.render import render_view
from v2x.world.sensor import Camera

SUPPORTED_EXTENSIONS = (".png", ".jpg", ".jpeg")  # what write_png (cv2.imwrite) writes

FIGURE_WIDTH_PX = 1800
DPI = 100
MARGIN_PX = 20
HEADER_PX = 96  # two lines of result text
TITLE_PX = 34  # above each panel
VIEW_GAP_PX = 40  # between the ego and teammate views
BEV_HEIGHT_PX = 460
BEV_LEFT_PX = 80  # room for the y tick labels and axis label
BEV_BOTTOM_PX = 64  # room for the x tick labels and axis label
LEGEND_WIDTH_PX = 500


def rebuild_world(dataset: Dataset, shard_index: int, step: int) -> World:
    """Replay the town a shard came from up to `step` (the world is deterministic)."""
    entry = dataset.shard_entries[shard_index]
    if "town_seed" not in entry or "config" not in dataset.meta:
        raise DatasetError(
            f"{dataset.path}: shard {entry['file']} names no town_seed, so its "
            "world cannot be rendered (datasets converted from recordings)"
        )
    config = DatasetConfig.from_dict(dataset.meta["config"])
    world = World(config.world, int(entry["town_seed"]))
    world.step(step)
    return world


# --- what the figure says -------------------------------------------------------------------


@dataclass(frozen=True)
class MatchSets:
    """The lines between the views, by kind: [K x 2] (ego node, mate node) each."""

    true: np.ndarray  # every true correspondence
    correct: np.ndarray  # claimed and true
    wrong: np.ndarray  # claimed, not true
    missed: np.ndarray  # true, not claimed

    @classmethod
    def of(cls, truth: np.ndarray, claimed: np.ndarray | None) -> MatchSets:
        truth = np.asarray(truth, dtype=np.int64).reshape(-1, 2)
        if claimed is None:
            empty = np.zeros((0, 2), dtype=np.int64)
            return cls(truth, empty, empty, empty)
        claimed = np.asarray(claimed, dtype=np.int64).reshape(-1, 2)
        true_set = {tuple(m) for m in truth.tolist()}
        claimed_set = {tuple(m) for m in claimed.tolist()}
        is_true = np.array([tuple(m) in true_set for m in claimed.tolist()], dtype=bool)
        was_claimed = np.array([tuple(m) in claimed_set for m in truth.tolist()], dtype=bool)
        return cls(
            truth,
            claimed[is_true].reshape(-1, 2),
            claimed[~is_true].reshape(-1, 2),
            truth[~was_claimed].reshape(-1, 2),
        )


def yes_no(value: bool) -> str:
    return "yes" if value else "no"


def truth_summary(pair: PairRecord) -> str:
    """Where the teammate really is and what the two vehicles see, in one line."""
    ahead, left = (float(v) for v in pair.relative_pose[:2])
    heading = float(np.degrees(yaw_of(pair.relative_pose)))
    if abs(heading) < 0.5:
        facing = "facing the ego's way"
    else:
        facing = f"turned {abs(heading):.0f}° {'left' if heading > 0 else 'right'} of the ego"
    return (
        f"teammate {abs(ahead):.1f} m {'ahead' if ahead >= 0 else 'behind'}, "
        f"{abs(left):.1f} m to the {'left' if left >= 0 else 'right'}, {facing}; "
        f"{len(pair.ego.positions)} ego detections, {len(pair.mate.positions)} teammate detections"
    )


def result_lines(
    pair: PairRecord,
    claimed: np.ndarray | None,
    estimate: np.ndarray | None,
    model_overlap: bool | None = None,
) -> tuple[str, str]:
    """The two header lines: the model's result (or the truth, without a model).

    model_overlap is the model's overlap decision; None infers it from `estimate` (the
    CLI passes a pose exactly when the model declares overlap)."""
    sets = MatchSets.of(pair.correspondences(), claimed)
    if claimed is None:
        first = (
            f"ground truth: overlap {yes_no(pair.overlap)}, {len(sets.true)} true correspondences"
        )
        return first, truth_summary(pair)
    claimed_count = len(sets.correct) + len(sets.wrong)
    first = (
        f"NOPE model: {claimed_count} matches, {len(sets.correct)} correct of "
        f"{claimed_count} claimed ({len(sets.true)} true)"
    )
    decided = estimate is not None if model_overlap is None else bool(model_overlap)
    verdict = "right" if decided == pair.overlap else "wrong"
    second = f"overlap: model says {yes_no(decided)}, truth {yes_no(pair.overlap)} ({verdict})"
    if estimate is not None:
        position_error = float(geometry.translation_error(estimate, pair.relative_pose))
        rotation_error = float(geometry.rotation_error_deg(estimate, pair.relative_pose))
        second += f";  pose error: position {position_error:.2f} m, rotation {rotation_error:.1f}°"
    else:
        second += ";  no pose estimated"
    return first, second


# --- layout ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """Pixel rectangles (left, top, width, height from the figure's top-left corner)."""

    width: int
    height: int
    ego_view: tuple[float, float, float, float]
    mate_view: tuple[float, float, float, float]
    birds_eye: tuple[float, float, float, float]
    legend: tuple[float, float, float, float]

    @classmethod
    def for_camera(cls, camera: Camera) -> Layout:
        view_width = (FIGURE_WIDTH_PX - 2 * MARGIN_PX - VIEW_GAP_PX) / 2
        view_height = view_width * camera.height / camera.width
        view_top = HEADER_PX + TITLE_PX
        bev_top = view_top + view_height + TITLE_PX + 24
        bev_width = FIGURE_WIDTH_PX - BEV_LEFT_PX - LEGEND_WIDTH_PX - 2 * MARGIN_PX
        height = int(round(bev_top + BEV_HEIGHT_PX + BEV_BOTTOM_PX))
        return cls(
            FIGURE_WIDTH_PX,
            height,
            (MARGIN_PX, view_top, view_width, view_height),
            (MARGIN_PX + view_width + VIEW_GAP_PX, view_top, view_width, view_height),
            (BEV_LEFT_PX, bev_top, bev_width, BEV_HEIGHT_PX),
            (
                FIGURE_WIDTH_PX - MARGIN_PX - LEGEND_WIDTH_PX,
                bev_top,
                LEGEND_WIDTH_PX,
                BEV_HEIGHT_PX + BEV_BOTTOM_PX - MARGIN_PX,
            ),
        )

    def axes(self, figure: Figure, rect: tuple[float, float, float, float]) -> Axes:
        left, top, width, height = rect
        return figure.add_axes(
            (
                left / self.width,
                1 - (top + height) / self.height,
                width / self.width,
                height / self.height,
            )
        )


# --- the figure -----------------------------------------------------------------------------


@dataclass
class PairFigure:
    """A drawn pair figure and its parts (tests and callers read positions from these)."""

    figure: Figure
    ego_view: Axes
    mate_view: Axes
    birds_eye: Axes
    legend: Legend
    lines: dict[str, list[Line2D]]  # match lines by PALETTE key
    header: tuple[str, str]

    def render(self) -> np.ndarray:
        """The figure as a [H x W x 3] uint8 BGR image."""
        canvas = FigureCanvasAgg(self.figure)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., 2::-1])


def pair_figure(
    dataset: Dataset,
    k: int,
    matches: np.ndarray | None = None,
    estimate: np.ndarray | None = None,
    model_overlap: bool | None = None,
) -> np.ndarray:
    """A BGR image of pair k: header, ego view | teammate view, bird's-eye view and legend.

    matches [K x 2] (ego node, mate node) are a model's claims, drawn by whether they are
    true, next to the true matches they missed; without them the true correspondences are
    drawn. estimate [7] is the model's teammate pose in the ego frame (None: no overlap)."""
    return draw_pair(dataset, k, matches, estimate, model_overlap).render()


def draw_pair(
    dataset: Dataset,
    k: int,
    matches: np.ndarray | None = None,
    estimate: np.ndarray | None = None,
    model_overlap: bool | None = None,
) -> PairFigure:
    """pair_figure's drawing, before rendering."""
    shard_index, local = dataset.locate(k)
    shard = dataset.shard(shard_index)
    pair = shard.pair(local)
    ego_view, mate_view = (int(v) for v in shard.arrays["pair_views"][local])
    world = rebuild_world(dataset, shard_index, int(shard.arrays["view_step"][ego_view]))
    camera = world.camera
    ego_vehicle, mate_vehicle = (
        int(shard.arrays["view_vehicle"][v]) for v in (ego_view, mate_view)
    )
    ego_true, mate_true = (
        np.asarray(shard.arrays["true_positions"][shard.view_slice(v)], dtype=np.float64)
        for v in (ego_view, mate_view)
    )
    layout = Layout.for_camera(camera)
    figure = Figure(figsize=(layout.width / DPI, layout.height / DPI), dpi=DPI)
    figure.patch.set_facecolor("white")

    header = result_lines(pair, matches, estimate, model_overlap)
    figure.text(
        MARGIN_PX / layout.width,
        1 - 14 / layout.height,
        f"{dataset.split} pair {k} · {header[0]}",
        fontsize=19,
        fontweight="bold",
        va="top",
    )
    figure.text(MARGIN_PX / layout.width, 1 - 56 / layout.height, header[1], fontsize=15, va="top")

    ego_axes = view_panel(layout, figure, layout.ego_view, render_view(world, ego_vehicle))
    ego_axes.set_title(
        f"ego view (vehicle {ego_vehicle})",
        loc="left",
        fontsize=14,
        fontweight="bold",
        color=PALETTE["ego"],
    )
    mate_axes = view_panel(layout, figure, layout.mate_view, render_view(world, mate_vehicle))
    mate_axes.set_title(
        f"teammate view (vehicle {mate_vehicle})",
        loc="left",
        fontsize=14,
        fontweight="bold",
        color=PALETTE["teammate"],
    )
    sets = MatchSets.of(pair.correspondences(), matches)
    pixels = (camera.project(ego_true), camera.project(mate_true))
    lines = {
        key: match_lines(figure, layout, camera, pixels, getattr(sets, kind), key, zorder)
        for key, kind, zorder in (
            ("missed match", "missed", 3),
            ("true correspondence", "true", 4),
            ("correct match", "correct", 5),
            ("wrong match", "wrong", 6),
        )
        if (matches is None) == (kind == "true")
    }

    bev_axes = layout.axes(figure, layout.birds_eye)
    ego_pose_in_town = shard.arrays["view_pose"][ego_view]
    birds_eye(
        bev_axes,
        ego_true,
        mate_true,
        pair.relative_pose,
        estimate,
        camera,
        buildings=buildings_in_ego_frame(world.town.footprints()[0], ego_pose_in_town),
        view_range_m=float(world.config.max_range_m),
    )
    bev_axes.set_title(
        "bird's-eye view in the ego frame (metres)", loc="left", fontsize=14, fontweight="bold"
    )
    legend = legend_panel(layout, figure, sets, matches is not None, estimate)
    if matches is not None:  # the header holds the model's result; the truth goes here
        legend.axes.text(
            0.025,
            0.02,
            "truth: " + textwrap.fill(truth_summary(pair), 46, subsequent_indent="  "),
            fontsize=12,
            va="bottom",
            transform=legend.axes.transAxes,
        )
    return PairFigure(figure, ego_axes, mate_axes, bev_axes, legend, lines, header)


def view_panel(
    layout: Layout, figure: Figure, rect: tuple[float, float, float, float], bgr: np.ndarray
) -> Axes:
    """One camera image filling `rect`, framed by a border."""
    axes = layout.axes(figure, rect)
    axes.imshow(bgr[..., ::-1], aspect="auto", interpolation="antialiased")
    axes.set_xticks([])
    axes.set_yticks([])
    for spine in axes.spines.values():
        spine.set_linewidth(1.5)
        spine.set_color("#404040")
    return axes


def view_pixel_to_figure(
    layout: Layout, rect: tuple[float, float, float, float], camera: Camera, uv: np.ndarray
) -> tuple[float, float]:
    """A pixel of a camera image to figure fractions (0..1, origin bottom-left)."""
    left, top, width, height = rect
    x = left + float(uv[0]) / camera.width * width
    y = top + float(uv[1]) / camera.height * height
    return x / layout.width, 1 - y / layout.height


def match_lines(
    figure: Figure,
    layout: Layout,
    camera: Camera,
    pixels: tuple[np.ndarray, np.ndarray],
    pairs: np.ndarray,
    key: str,
    zorder: float,
) -> list[Line2D]:
    """Lines from ego node to mate node across both views, one colour per kind."""
    drawn = []
    for i, j in np.asarray(pairs).reshape(-1, 2).tolist():
        a = view_pixel_to_figure(layout, layout.ego_view, camera, pixels[0][i])
        b = view_pixel_to_figure(layout, layout.mate_view, camera, pixels[1][j])
        line = Line2D(
            [a[0], b[0]],
            [a[1], b[1]],
            transform=figure.transFigure,
            color=PALETTE[key],
            linewidth=3.0,
            linestyle=(0, (4, 2)) if key == "missed match" else "-",
            marker="o",
            markersize=9,
            markeredgecolor=LINE_EDGE,
            markeredgewidth=1.2,
            zorder=zorder,
            path_effects=[patheffects.withStroke(linewidth=5.0, foreground=LINE_EDGE)],
        )
        figure.add_artist(line)
        drawn.append(line)
    return drawn


# --- legend ---------------------------------------------------------------------------------


def legend_handles(
    sets: MatchSets, with_model: bool, estimate: np.ndarray | None
) -> list[Line2D | Patch]:
    """One entry per colour on the figure, with counts for the match lines."""

    def line(key: str, label: str, dashed: bool = False) -> Line2D:
        return Line2D(
            [],
            [],
            color=PALETTE[key],
            linewidth=3,
            linestyle="--" if dashed else "-",
            marker="o",
            markersize=8,
            markeredgecolor=LINE_EDGE,
            label=label,
            path_effects=[patheffects.withStroke(linewidth=5.0, foreground=LINE_EDGE)],
        )

    def vehicle(key: str, label: str) -> Line2D:
        return Line2D(
            [],
            [],
            color=PALETTE[key],
            linestyle="none",
            marker=">",
            markersize=14,
            markeredgecolor="white",
            label=label,
        )

    if with_model:
        handles = [
            line("correct match", f"correct predicted match ({len(sets.correct)})"),
            line("wrong match", f"wrong predicted match ({len(sets.wrong)})"),
            line("missed match", f"missed true match ({len(sets.missed)})", dashed=True),
        ]
    else:
        handles = [line("true correspondence", f"true correspondence ({len(sets.true)})")]
    handles += [
        vehicle(
            "ego", "ego vehicle, its camera's field of view\nand the objects it detects (dots)"
        ),
        vehicle(
            "teammate",
            "teammate at its true pose, its field of view\nand the objects it detects (rings)",
        ),
    ]
    if with_model:
        none = "" if estimate is not None else " (none)"
        handles.append(vehicle("estimate", f"teammate at the model's estimated pose{none}"))
    handles.append(Patch(facecolor=PALETTE["building"], label="buildings"))
    return handles


def legend_panel(
    layout: Layout,
    figure: Figure,
    sets: MatchSets,
    with_model: bool,
    estimate: np.ndarray | None,
) -> Legend:
    axes = layout.axes(figure, layout.legend)
    axes.set_axis_off()
    legend = axes.legend(
        handles=legend_handles(sets, with_model, estimate),
        loc="upper left",
        fontsize=13,
        title="legend",
        title_fontproperties={"size": 14, "weight": "bold"},
        alignment="left",
        frameon=True,
        borderpad=0.8,
        labelspacing=0.9,
        handlelength=2.6,
    )
    return legend


def legend_colours(legend: Legend) -> list[str]:
    """The colour of each legend entry, as '#rrggbb'."""
    colours = []
    for handle in legend.legend_handles:
        if isinstance(handle, Line2D):
            colours.append(to_hex(handle.get_color()))
        else:
            colours.append(to_hex(handle.get_facecolor()))
    return colours


# --- output ---------------------------------------------------------------------------------


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write a BGR image; the extension (one of SUPPORTED_EXTENSIONS) picks the format."""
    path = Path(path)
    if path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        raise ValueError(
            f"{path}: cannot write '{path.suffix}' images (use {', '.join(SUPPORTED_EXTENSIONS)})"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    options = [cv2.IMWRITE_PNG_COMPRESSION, 9] if path.suffix.lower() == ".png" else []
    if not cv2.imwrite(str(path), image, options):
        raise OSError(f"could not write {path}")
