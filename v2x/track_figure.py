"""The track figure of `v2x show DIR --track K`: one teammate followed through a track.

The bird's-eye panel is the ego's frame at the track's first step (metres, ahead to the
right, left up). It shows the ego's true path, the teammate's true path with the frames
whose views truly overlap marked under it, the tracked estimate (nope.tracking through
nope.tracking.decisions.TrackedEgo) with its 2-sigma position ellipse every second, and
the single-frame method's poses as dots. An estimate, made in the ego's frame of its own
step, is placed with the ego's true pose of that step, so its distance from the truth on
the panel is its position error. A close-up at one scale shows the largest ellipse drawn.
Below, the position error of both methods over time (v2x.track_timeline.pe_over_time,
which bench.tracking draws too), with the overlap periods shaded.

Every colour means one thing (v2x.palette.PALETTE); the figure is drawn with matplotlib
(Agg, no display) into a canvas of TRACK_FIGURE_WIDTH_PX x TRACK_FIGURE_HEIGHT_PX.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch, Polygon, Rectangle

from nope.dataset import SEQUENCE_FORMAT_VERSION, Dataset, DatasetError
from nope.odometry import compose, inverse, se2_from_pose
from nope.sequence_metrics import GOOD_POSE_M, sequence_metrics
from v2x.birds_eye import birds_eye_limits, buildings_in_ego_frame
from v2x.palette import LINE_EDGE, PALETTE
from v2x.track_timeline import overlap_periods, pe_over_time

TRACK_FIGURE_WIDTH_PX = 1600
TRACK_FIGURE_HEIGHT_PX = 1080
DPI = 100
ELLIPSE_EVERY_STEPS = 10  # one covariance ellipse per second at 10 Hz
ELLIPSE_SIGMAS = 2.0
TIME_LABEL_EVERY_S = 5.0
VEHICLE_PX = 26.0  # a vehicle glyph's length on screen

# pixel rectangles (left, top, width, height) from the figure's top-left corner
BIRDS_EYE_RECT = (90, 130, 1020, 560)
LEGEND_RECT = (1150, 130, 430, 290)
ZOOM_RECT = (1210, 480, 370, 240)
TIMELINE_RECT = (90, 820, 1020, 190)
TABLE_RECT = (1150, 830, 430, 180)
ZOOM_MIN_HALF_M = 4.0  # the zoom shows at least 8 m across


# --- what is drawn -----------------------------------------------------------------------


@dataclass(frozen=True)
class TrackScene:
    """One track, planar (x, y, yaw) in the ego's frame at the track's first step.
    NaN rows where a method has no pose."""

    split: str
    index: int  # within the split
    ego_vehicle: int
    mate_vehicle: int
    seconds: np.ndarray  # [L] since the track's first step
    overlap: np.ndarray  # [L] bool: the views truly overlap
    ego: np.ndarray  # [L x 3] the ego's true pose
    truth: np.ndarray  # [L x 3] the teammate's true pose
    tracked: np.ndarray  # [L x 3] the tracked method's pose
    tracked_covariance: np.ndarray  # [L x 2 x 2] its position covariance, this frame's axes
    tracked_confident: np.ndarray  # [L] bool: from a confirmed or coasting track
    single: np.ndarray  # [L x 3] the single-frame method's pose
    single_pe: np.ndarray  # [L] position errors (m)
    tracked_pe: np.ndarray  # [L]
    metrics: dict[str, dict[str, Any]]  # {"single_frame": ..., "tracked": ...} of this track
    buildings: np.ndarray | None = None  # [B x 4 x 2] footprints in this frame

    @property
    def duration_s(self) -> float:
        return float(self.seconds[-1] - self.seconds[0]) + 0.1


def locate_track(dataset: Dataset, k: int) -> tuple[int, int]:
    """(shard index, track index in that shard) of track k of the split."""
    if dataset.version != SEQUENCE_FORMAT_VERSION:
        raise DatasetError(
            f"{dataset.path} holds pairs, not tracks (format version {dataset.version}); "
            "make one with `v2x dataset --sequences`"
        )
    total = 0
    for index in range(len(dataset.shard_entries)):
        count = dataset.shard(index).num_tracks
        if 0 <= k - total < count:
            return index, k - total
        total += count
    raise IndexError(f"track {k} out of range: the {dataset.split} split has {total} tracks")


def scene_of(
    run: Any, ego_in_town: np.ndarray, split: str, buildings: np.ndarray | None = None
) -> TrackScene:
    """A TrackScene from a v2x.track_evaluation.TrackRun and the ego's true [L x 7] poses
    in the town (the dataset's view_pose), buildings already in the start frame."""
    from nope.sequence_metrics import pose_errors
    from v2x.track_evaluation import frames_of

    start = se2_from_pose(ego_in_town[0])
    ego = np.array([compose(inverse(start), se2_from_pose(p)) for p in ego_in_town])
    length = len(run.steps)
    truth, tracked, single = (np.full((length, 3), np.nan) for _ in range(3))
    covariance = np.full((length, 2, 2), np.nan)
    confident = np.zeros(length, dtype=bool)
    single_pe, tracked_pe = np.full(length, np.nan), np.full(length, np.nan)
    for k, s in enumerate(run.steps):
        truth[k] = compose(ego[k], se2_from_pose(s.pair.relative_pose))
        if s.single_pose is not None and np.all(np.isfinite(s.single_pose)):
            single[k] = compose(ego[k], se2_from_pose(s.single_pose))
            single_pe[k] = pose_errors(s.single_pose, s.pair.relative_pose)[0]
        if s.decision.pose is not None:
            tracked[k] = compose(ego[k], se2_from_pose(s.decision.pose))
            tracked_pe[k] = pose_errors(s.decision.pose, s.pair.relative_pose)[0]
            confident[k] = s.decision.confident
            if s.decision.estimate is not None:
                c, n = np.cos(ego[k, 2]), np.sin(ego[k, 2])
                turn = np.array([[c, -n], [n, c]])
                covariance[k] = turn @ s.decision.estimate.covariance[:2, :2] @ turn.T
    one, many = frames_of(run.index, run.steps)
    return TrackScene(
        split=split,
        index=run.index,
        ego_vehicle=run.track.ego_vehicle,
        mate_vehicle=run.track.mate_vehicle,
        seconds=np.array([s.seconds for s in run.steps]),
        overlap=np.array([s.pair.overlap for s in run.steps], dtype=bool),
        ego=ego,
        truth=truth,
        tracked=tracked,
        tracked_covariance=covariance,
        tracked_confident=confident,
        single=single,
        single_pe=single_pe,
        tracked_pe=tracked_pe,
        metrics={"single_frame": sequence_metrics(one), "tracked": sequence_metrics(many)},
        buildings=buildings,
    )


def load_track_scene(
    dataset: Dataset, k: int, checkpoint: str | None = None, budget: int | None = None
) -> TrackScene:
    """Track k of the split through the codec, the model (default: the shipped one) and
    the tracked method, with the town's buildings."""
    from v2x.figures import rebuild_world
    from v2x.track_evaluation import evaluate_track, load

    shard_index, t = locate_track(dataset, k)
    shard = dataset.shard(shard_index)
    track = shard.track(t)
    rows = range(int(shard.arrays["track_offsets"][t]), int(shard.arrays["track_offsets"][t + 1]))
    ego_views = shard.arrays["pair_views"][list(rows)][:, 0]
    ego_in_town = np.asarray(shard.arrays["view_pose"][ego_views], dtype=np.float64)
    model, book = load(checkpoint)
    run = evaluate_track(model, book, k, track, budget)
    try:
        town = rebuild_world(dataset, shard_index, 0).town
        buildings = buildings_in_ego_frame(town.footprints()[0], ego_in_town[0])
    except DatasetError:  # a dataset that names no town: no buildings
        buildings = None
    return scene_of(run, ego_in_town, dataset.split, buildings)


# --- the figure ----------------------------------------------------------------------------


@dataclass
class TrackFigure:
    """A drawn track figure and its parts (tests read positions from these)."""

    figure: Figure
    birds_eye: Axes
    zoom: Axes | None  # the close-up around the largest ellipse
    timeline: Axes
    legend: Legend
    artists: dict[str, Any]  # "ego", "truth", "tracked", "overlap", "ellipses", "single"
    header: tuple[str, str]
    off_panel: int  # single-frame poses too far off to show

    def render(self) -> np.ndarray:
        """The figure as a [H x W x 3] uint8 BGR image."""
        canvas = FigureCanvasAgg(self.figure)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., 2::-1])


def _axes(figure: Figure, rect: tuple[float, float, float, float]) -> Axes:
    left, top, width, height = rect
    w, h = TRACK_FIGURE_WIDTH_PX, TRACK_FIGURE_HEIGHT_PX
    return figure.add_axes((left / w, 1 - (top + height) / h, width / w, height / h))


def _share(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f} %"


def _metres(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} m"


def header_lines(scene: TrackScene) -> tuple[str, str]:
    single, tracked = scene.metrics["single_frame"], scene.metrics["tracked"]
    first = (
        f"{scene.split} track {scene.index} · ego vehicle {scene.ego_vehicle} and teammate "
        f"vehicle {scene.mate_vehicle} for {scene.duration_s:.1f} s · views truly overlap in "
        f"{_share(float(np.mean(scene.overlap)))} of the frames"
    )
    second = (
        "pose within 2 m and 5° after the first fix: tracked "
        f"{_share(tracked['pose_availability'])} of the frames, single frame "
        f"{_share(single['pose_availability'])} · PE median: tracked "
        f"{_metres(tracked['pe_median_m'])}, single frame {_metres(single['pe_median_m'])}"
    )
    return first, second


def metric_rows(scene: TrackScene) -> list[tuple[str, str, str]]:
    """(figure, single frame, tracked) of this track, for the table under the legend."""
    single, tracked = scene.metrics["single_frame"], scene.metrics["tracked"]

    def seconds(value: float | None) -> str:
        return "-" if value is None else f"{value:.1f} s"

    def degrees(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}°"

    rows = [
        ("overlap accuracy", "overlap_accuracy", _share),
        ("pose availability", "pose_availability", _share),
        ("PE median", "pe_median_m", _metres),
        ("RE median", "re_median_deg", degrees),
        ("time to first fix", "time_to_first_fix_s", seconds),
    ]
    return [(name, form(single[key]), form(tracked[key])) for name, key, form in rows]


def ellipse_steps(has_pose: np.ndarray, every: int = ELLIPSE_EVERY_STEPS) -> list[int]:
    """Frames that get a covariance ellipse: every `every` frames from the first pose on."""
    posed = np.flatnonzero(has_pose)
    if not posed.size:
        return []
    return [k for k in range(int(posed[0]), len(has_pose), every) if has_pose[k]]


def covariance_ellipse(
    centre: np.ndarray, covariance: np.ndarray, sigmas: float = ELLIPSE_SIGMAS
) -> Ellipse:
    """The `sigmas` ellipse of a [2 x 2] position covariance around `centre`."""
    values, vectors = np.linalg.eigh(covariance)
    values = np.maximum(values, 0.0)
    angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
    return Ellipse(
        (float(centre[0]), float(centre[1])),
        width=2 * sigmas * float(np.sqrt(values[1])),
        height=2 * sigmas * float(np.sqrt(values[0])),
        angle=angle,
        facecolor=to_rgba(PALETTE["tracked estimate"], 0.25),
        edgecolor=PALETTE["tracked estimate"],
        linewidth=1.5,
        zorder=5,
    )


def _vehicle(axes: Axes, pose: np.ndarray, length_m: float, key: str) -> None:
    half = 0.45 * length_m / 2
    shape = np.array(
        [[length_m / 2, 0], [length_m / 4, half], [-length_m / 2, half], [-length_m / 2, -half],
         [length_m / 4, -half]]
    )  # fmt: skip
    c, s = np.cos(pose[2]), np.sin(pose[2])
    outline = pose[:2] + shape @ np.array([[c, s], [-s, c]])
    axes.add_patch(
        Polygon(outline, closed=True, facecolor=PALETTE[key], edgecolor="white", zorder=7)
    )


def panel_spots(scene: TrackScene) -> tuple[np.ndarray, int]:
    """The points the bird's-eye panel must show, and how many single-frame poses lie too
    far off to be shown without shrinking the rest (more than the scene's own extent
    away from its centre)."""
    base = np.concatenate([scene.ego[:, :2], scene.truth[:, :2]])
    centre = (base.min(0) + base.max(0)) / 2
    reach = max(float(np.ptp(base, axis=0).max()), 50.0)
    spots = [base]
    tracked = scene.tracked[np.all(np.isfinite(scene.tracked), axis=1), :2]
    spots.append(tracked[np.all(np.abs(tracked - centre) < reach, axis=1)])
    for k in ellipse_steps(np.all(np.isfinite(scene.tracked), axis=1)):
        sigma = ELLIPSE_SIGMAS * np.sqrt(max(np.linalg.eigvalsh(scene.tracked_covariance[k])))
        if sigma < reach:
            spots.append(scene.tracked[k, :2] + sigma * np.array([[1, 1], [-1, -1.0]]))
    single = scene.single[np.all(np.isfinite(scene.single), axis=1), :2]
    near = np.all(np.abs(single - centre) < reach, axis=1)
    spots.append(single[near])
    return np.concatenate(spots), int(np.sum(~near))


def _draw_scene(axes: Axes, scene: TrackScene) -> dict[str, Any]:
    """Buildings, the overlap periods, both true paths, the tracked estimate with its
    ellipses, and the single-frame poses; returns the artists."""
    if scene.buildings is not None:
        for footprint in scene.buildings:
            axes.add_patch(
                Polygon(footprint, closed=True, facecolor=PALETTE["building"], edgecolor="none")
            )
    artists: dict[str, Any] = {"overlap": []}
    for a, b in overlap_periods(scene.seconds, scene.overlap):
        (band,) = axes.plot(
            *scene.truth[a : b + 1, :2].T,
            color=PALETTE["overlap period"],
            linewidth=11,
            solid_capstyle="round",
            zorder=2,
        )
        artists["overlap"].append(band)
    (artists["ego"],) = axes.plot(*scene.ego[:, :2].T, color=PALETTE["ego"], lw=2.0, zorder=3)
    (artists["truth"],) = axes.plot(
        *scene.truth[:, :2].T, color=PALETTE["teammate"], lw=2.0, zorder=4
    )
    steps = list(range(0, len(scene.seconds), ELLIPSE_EVERY_STEPS))
    axes.scatter(*scene.truth[steps, :2].T, s=14, color=PALETTE["teammate"], zorder=4.5)
    (artists["tracked"],) = axes.plot(
        *scene.tracked[:, :2].T, color=PALETTE["tracked estimate"], lw=2.0, zorder=6
    )
    artists["ellipses"] = []
    for k in ellipse_steps(np.all(np.isfinite(scene.tracked), axis=1)):
        if np.all(np.isfinite(scene.tracked_covariance[k])):
            ellipse = covariance_ellipse(scene.tracked[k], scene.tracked_covariance[k])
            axes.add_patch(ellipse)
            artists["ellipses"].append(ellipse)
    artists["single"] = axes.scatter(
        scene.single[:, 0],
        scene.single[:, 1],
        s=22,
        color=PALETTE["estimate"],
        edgecolors="white",
        linewidths=0.4,
        zorder=6.5,
    )
    axes.grid(True, color="#E8E8E8", linewidth=0.8)
    axes.set_axisbelow(True)
    return artists


def zoom_region(scene: TrackScene) -> tuple[int, np.ndarray, float] | None:
    """(frame, centre [2], half width in metres) around the largest ellipse drawn of a
    confident track (of any track if none is), and the truth of the same frame; None
    without an ellipse."""
    steps = [
        k
        for k in ellipse_steps(np.all(np.isfinite(scene.tracked), axis=1))
        if np.all(np.isfinite(scene.tracked_covariance[k]))
    ]
    if not steps:
        return None
    steps = [k for k in steps if scene.tracked_confident[k]] or steps
    sigmas = [float(np.sqrt(np.linalg.eigvalsh(scene.tracked_covariance[k]).max())) for k in steps]
    k = steps[int(np.argmax(sigmas))]
    gap = float(np.linalg.norm(scene.tracked[k, :2] - scene.truth[k, :2]))
    half = max(ZOOM_MIN_HALF_M, 1.3 * (ELLIPSE_SIGMAS * max(sigmas) + gap))
    return k, (scene.tracked[k, :2] + scene.truth[k, :2]) / 2, half


def draw_track(scene: TrackScene) -> TrackFigure:
    """The track figure, before rendering."""
    w, h = TRACK_FIGURE_WIDTH_PX, TRACK_FIGURE_HEIGHT_PX
    figure = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    figure.patch.set_facecolor("white")
    header = header_lines(scene)
    figure.text(20 / w, 1 - 14 / h, header[0], fontsize=17, fontweight="bold", va="top")
    figure.text(20 / w, 1 - 56 / h, header[1], fontsize=14, va="top")

    axes = _axes(figure, BIRDS_EYE_RECT)
    spots, off_panel = panel_spots(scene)
    xlim, ylim = birds_eye_limits(spots, BIRDS_EYE_RECT[2:])
    length_m = max(4.5, VEHICLE_PX * (xlim[1] - xlim[0]) / BIRDS_EYE_RECT[2])
    artists = _draw_scene(axes, scene)
    for pose in (scene.ego[0], scene.ego[-1]):
        _vehicle(axes, pose, length_m, "ego")
    for pose in (scene.truth[0], scene.truth[-1]):
        _vehicle(axes, pose, length_m, "teammate")
    _time_labels(axes, scene)
    axes.set_xlim(*xlim)
    axes.set_ylim(*ylim)
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_xlabel("metres ahead of the ego at the track's start", fontsize=12)
    axes.set_ylabel("metres to its left", fontsize=12)
    axes.tick_params(labelsize=11)
    axes.set_title(
        "bird's-eye view in the ego's frame at the track's start (metres)",
        loc="left",
        fontsize=14,
        fontweight="bold",
    )
    zoom = _zoom(figure, axes, scene)

    timeline = _axes(figure, TIMELINE_RECT)
    pe_over_time(
        timeline, scene.seconds, scene.overlap, scene.single_pe, scene.tracked_pe, fontsize=12
    )
    timeline.set_title("position error over time", loc="left", fontsize=14, fontweight="bold")
    legend = _legend(figure, scene, off_panel)
    _table(figure, scene)
    return TrackFigure(figure, axes, zoom, timeline, legend, artists, header, off_panel)


def _zoom(figure: Figure, main: Axes, scene: TrackScene) -> Axes | None:
    """A close-up at one scale around the largest ellipse, outlined on the main panel."""
    region = zoom_region(scene)
    if region is None:
        return None
    k, centre, half = region
    axes = _axes(figure, ZOOM_RECT)
    _draw_scene(axes, scene)
    metres_per_px = 2 * half / min(ZOOM_RECT[2:])
    dx, dy = (np.array(ZOOM_RECT[2:]) * metres_per_px / 2).tolist()
    axes.set_xlim(centre[0] - dx, centre[0] + dx)
    axes.set_ylim(centre[1] - dy, centre[1] + dy)
    axes.set_aspect("equal", adjustable="datalim")
    axes.tick_params(labelsize=10)
    sigma = float(np.sqrt(np.linalg.eigvalsh(scene.tracked_covariance[k]).max()))
    axes.set_title(
        f"zoom at {scene.seconds[k]:.1f} s, the largest ellipse (σ {sigma:.2f} m)",
        loc="right",
        fontsize=12,
        fontweight="bold",
    )
    outline = Rectangle(
        (centre[0] - dx, centre[1] - dy), 2 * dx, 2 * dy, fill=False, edgecolor=LINE_EDGE,
        linestyle="--", linewidth=1.0, zorder=8,
    )  # fmt: skip
    main.add_patch(outline)
    main.annotate("zoom", (centre[0] + dx, centre[1] + dy), xytext=(3, 3), fontsize=10,
                  textcoords="offset points", color=LINE_EDGE, zorder=8)  # fmt: skip
    return axes


def _time_labels(axes: Axes, scene: TrackScene) -> None:
    """The teammate's time labelled at the start, every 5 s and at the end, and the ego's."""
    steps = list(range(0, len(scene.seconds), ELLIPSE_EVERY_STEPS))
    last = len(scene.seconds) - 1
    labelled = [k for k in steps if scene.seconds[k] % TIME_LABEL_EVERY_S < 1e-6] + [last]
    box = {"boxstyle": "round,pad=0.1", "facecolor": "white", "alpha": 0.8, "lw": 0}
    style = {"textcoords": "offset points", "fontsize": 11, "bbox": box, "zorder": 8}
    for k in labelled:
        name = "teammate, " if k == 0 else ""
        text = f"{name}{scene.seconds[k]:.1f} s" if k == last else f"{name}{scene.seconds[k]:.0f} s"
        axes.annotate(text, scene.truth[k, :2], xytext=(8, 8), color=PALETTE["teammate"], **style)
    axes.annotate("ego, 0 s", scene.ego[0, :2], xytext=(8, -18), color=PALETTE["ego"], **style)
    axes.annotate(
        f"{scene.seconds[last]:.1f} s",
        scene.ego[last, :2],
        xytext=(8, -18),
        color=PALETTE["ego"],
        **style,
    )


def legend_entries(scene: TrackScene, off_panel: int) -> list[tuple[Any, str]]:
    """(handle, label) pairs: one entry per colour of the figure."""
    frames = len(scene.seconds)
    fixes = int(np.sum(np.all(np.isfinite(scene.single), axis=1)))
    tracked = int(np.sum(np.all(np.isfinite(scene.tracked), axis=1)))
    line = lambda key, width=2.0: Line2D([], [], color=PALETTE[key], linewidth=width)  # noqa: E731
    ellipse = Patch(
        facecolor=to_rgba(PALETTE["tracked estimate"], 0.25), edgecolor=PALETTE["tracked estimate"]
    )
    off = f";\n{off_panel} too far off to show" if off_panel else ""
    return [
        (line("ego"), "ego's true path"),
        (line("teammate"), "teammate's true path, a dot per second"),
        (line("overlap period", 8), "frames whose views truly overlap"),
        (
            (line("tracked estimate"), ellipse),
            f"tracked estimate ({tracked} of {frames} frames),\n"
            f"its {ELLIPSE_SIGMAS:g}σ position ellipse every second",
        ),
        (
            Line2D([], [], color=PALETTE["estimate"], linestyle="none", marker="o", markersize=7),
            f"single-frame pose: NOPE on that\nframe alone ({fixes} of {frames} frames){off}",
        ),
        (
            Line2D([], [], color=PALETTE["reference line"], linestyle=":", linewidth=1.6),
            f"{GOOD_POSE_M:g} m, the pose-availability bound",
        ),
        (Patch(facecolor=PALETTE["building"]), "buildings"),
    ]


def _legend(figure: Figure, scene: TrackScene, off_panel: int) -> Legend:
    axes = _axes(figure, LEGEND_RECT)
    axes.set_axis_off()
    handles, labels = zip(*legend_entries(scene, off_panel))
    return axes.legend(
        handles,
        labels,
        handler_map={tuple: HandlerTuple(ndivide=None)},
        loc="upper left",
        fontsize=12,
        title="legend",
        title_fontproperties={"size": 14, "weight": "bold"},
        alignment="left",
        frameon=True,
        borderpad=0.6,
        labelspacing=0.55,
        handlelength=2.6,
    )


def _table(figure: Figure, scene: TrackScene) -> None:
    """This track's figures for both methods."""
    axes = _axes(figure, TABLE_RECT)
    axes.set_axis_off()
    table = axes.table(
        cellText=[list(r) for r in metric_rows(scene)],
        colLabels=["", "single frame", "tracked"],
        colWidths=[0.46, 0.27, 0.27],
        bbox=(0.0, 0.0, 1.0, 1.0),
        cellLoc="center",
    )
    table.auto_set_font_size(False)
    table.set_fontsize(12)
    for (row, col), cell in table.get_celld().items():
        cell.set_edgecolor("#C0C0C0")
        if row == 0 or col == 0:
            cell.set_text_props(fontweight="bold")
        if col == 0:
            cell.set_text_props(ha="left")
            cell.PAD = 0.04
    axes.set_title("this track", loc="left", fontsize=14, fontweight="bold")


def track_figure(scene: TrackScene) -> np.ndarray:
    """A BGR image of the track figure."""
    return draw_track(scene).render()
