"""The colours of the project's figures: one meaning per colour."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# One meaning per colour (Okabe-Ito, readable with the common colour-vision deficiencies).
PALETTE = {
    "true correspondence": "#CC79A7",  # reddish purple
    "correct match": "#009E73",  # bluish green
    "wrong match": "#D55E00",  # vermillion
    "missed match": "#F0E442",  # yellow, dashed
    "ego": "#0072B2",  # blue
    "teammate": "#000000",  # black: the teammate at its true pose
    "estimate": "#E69F00",  # orange: the teammate where the model puts it
    "building": "#D9D9D9",  # light grey
    "tracked estimate": "#882255",  # wine: the teammate where the tracker puts it
    "overlap period": "#56B4E9",  # sky blue: frames whose views truly overlap
    "reference line": "#7F7F7F",  # mid grey, dotted: a bound drawn for reference
    "team estimate": "#117733",  # green: the teammate where the team's pose graph puts it
    "own track": "#332288",  # indigo: an edge of the ego's own tracks
    "teammates' track": "#44AA99",  # teal: an edge between two teammates
    "removed edge": "#999933",  # olive, dashed: an edge the cycle check removed
}

LINE_EDGE = "#202020"  # a thin dark edge keeps every line visible on sky, road and white


def distinct(colours: Sequence[str], min_distance: float = 60.0) -> bool:
    """Are the '#rrggbb' colours pairwise at least `min_distance` apart in RGB (0-255)?"""
    rgb = np.array([[int(c[k : k + 2], 16) for k in (1, 3, 5)] for c in colours], float)
    gaps = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1)
    return bool(np.all(gaps[~np.eye(len(rgb), dtype=bool)] >= min_distance))
