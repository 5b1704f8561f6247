"""The position error of both methods over a track's frames: one panel, shared by the track
figure of `v2x show --track` (v2x.track_figure) and the tracking bench (bench.tracking).

The single-frame method's poses are dots, the tracked method's a line with gaps where it
has no pose, the frames whose views truly overlap are shaded, and the 2 m bound of pose
availability is dotted; the error axis is logarithmic. Colours: v2x.palette.PALETTE.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from nope.sequence_metrics import GOOD_POSE_M
from v2x.palette import PALETTE


def overlap_periods(seconds: np.ndarray, overlap: np.ndarray) -> list[tuple[int, int]]:
    """[(first, last)] frame indices of each run of consecutive overlapping frames."""
    flags = np.asarray(overlap, dtype=bool)
    periods, start = [], None
    for k, flag in enumerate(flags.tolist()):
        if flag and start is None:
            start = k
        if not flag and start is not None:
            periods.append((start, k - 1))
            start = None
    if start is not None:
        periods.append((start, len(flags) - 1))
    return periods


def pe_over_time(
    axes: Axes,
    seconds: np.ndarray,
    overlap: np.ndarray,
    single_pe: np.ndarray,
    tracked_pe: np.ndarray,
    fontsize: float = 10,
    ylim: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Position error against time on a log axis: the single-frame method's poses as dots,
    the tracked method's as a line (gaps where it has none), the frames whose views truly
    overlap shaded, and the 2 m bound of pose availability dotted. Returns the artists."""
    seconds = np.asarray(seconds, dtype=np.float64)
    single = np.asarray(single_pe, dtype=np.float64)
    tracked = np.asarray(tracked_pe, dtype=np.float64)
    half = 0.05  # half a frame at 10 Hz
    shaded = [
        axes.axvspan(
            seconds[a] - half,
            seconds[b] + half,
            color=PALETTE["overlap period"],
            alpha=0.3,
            linewidth=0,
            zorder=0,
        )
        for a, b in overlap_periods(seconds, overlap)
    ]
    bound = axes.axhline(
        GOOD_POSE_M, color=PALETTE["reference line"], linestyle=":", linewidth=1.4, zorder=1
    )
    (line,) = axes.plot(
        seconds, tracked, color=PALETTE["tracked estimate"], linewidth=2.0, zorder=3
    )
    dots = axes.scatter(
        seconds, single, s=16, color=PALETTE["estimate"], edgecolors="none", zorder=4
    )
    axes.set_yscale("log")
    if ylim is None:
        values = np.concatenate([single[np.isfinite(single)], tracked[np.isfinite(tracked)]])
        values = values[values > 0]
        low = min(0.1, float(values.min()) / 1.5) if values.size else 0.1
        high = max(5.0, float(values.max()) * 1.5) if values.size else 10.0
        ylim = (low, high)
    axes.set_ylim(*ylim)
    axes.set_xlim(seconds[0] - half, seconds[-1] + half)
    axes.set_xlabel("time since the track's start (s)", fontsize=fontsize)
    axes.set_ylabel("position error (m, log)", fontsize=fontsize)
    axes.tick_params(labelsize=fontsize - 1)
    axes.grid(True, which="major", color="#E8E8E8", linewidth=0.8)
    axes.set_axisbelow(True)
    return {"overlap": shaded, "bound": bound, "tracked": line, "single": dots}


def pe_legend_handles() -> list[Line2D | Patch]:
    """The legend of pe_over_time: one entry per colour."""
    return [
        Line2D([], [], color=PALETTE["tracked estimate"], linewidth=2.0, label="tracked"),
        Line2D(
            [],
            [],
            color=PALETTE["estimate"],
            linestyle="none",
            marker="o",
            markersize=5,
            label="single frame",
        ),
        Patch(facecolor=PALETTE["overlap period"], alpha=0.3, label="views truly overlap"),
        Line2D(
            [],
            [],
            color=PALETTE["reference line"],
            linestyle=":",
            linewidth=1.4,
            label=f"{GOOD_POSE_M:g} m: the pose-availability bound",
        ),
    ]
