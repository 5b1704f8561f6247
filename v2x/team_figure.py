"""`v2x show EVENTS.jsonl --team`: one team frame of an emulation, from above.

The ego frame of one "team" event (v2x.ego_team): the ego at the origin; every teammate at
its true pose (black outline) and, when the team gave it one, where the team's pose graph
puts it (green, with its 2-sigma position ellipse; a thin line joins the two); the frame's
edges between the estimates, coloured by source (the ego's own tracks, tracks between
teammates), and the edges the cycle check removed, dashed. A teammate without a pose is
drawn at its truth only, its label saying so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from v2x.palette import PALETTE

FIGURE_INCHES = (9.0, 8.0)
DPI = 110
ARROW_M = 6.0  # length of a heading arrow
SOURCES = {"direct": "own track", "teammates": "teammates' track"}


class TeamLogError(ValueError):
    """The events log cannot give a team frame: one line saying why."""


def team_events(path: str | Path) -> list[dict[str, Any]]:
    """Every "team" event of an emulation's JSONL log, in file order."""
    path = Path(path)
    if not path.is_file():
        raise TeamLogError(f"{path}: no such file (give the --events log of a run with --team)")
    events = []
    with path.open() as lines:
        for number, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                raise TeamLogError(f"{path}:{number}: not a JSON line") from None
            if isinstance(event, dict) and event.get("event") == "team":
                events.append(event)
    if not events:
        raise TeamLogError(f"{path}: no team events (was the run made with --team?)")
    return events


def pick(events: list[dict[str, Any]], step: int | None) -> dict[str, Any]:
    """The event of `step`; by default the one with the most teammates posed through
    others (then the most posed, then the latest)."""
    if step is not None:
        found = [e for e in events if int(e["step"]) == step]
        if not found:
            steps = sorted(int(e["step"]) for e in events)
            raise TeamLogError(
                f"no team frame at step {step} (the log has {steps[0]} .. {steps[-1]})"
            )
        return found[0]

    def interest(e: dict[str, Any]) -> tuple[int, int, int]:
        posed = [t for t in e["teammates"] if t.get("pose") is not None]
        return sum(not t["direct"] for t in posed), len(posed), int(e["step"])

    return max(events, key=interest)


def _ellipse(covariance: np.ndarray, sigmas: float = 2.0, points: int = 48) -> np.ndarray:
    values, vectors = np.linalg.eigh(covariance[:2, :2])
    circle = np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, points)), np.sin(np.linspace(0, 2 * np.pi, points))]
    )
    return (vectors @ (np.sqrt(np.maximum(values, 0))[:, None] * circle) * sigmas).T


def team_figure(event: dict[str, Any], path: str | Path) -> Path:
    """Draw one team event to `path` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ego = int(event["ego"])
    estimate = {ego: np.zeros(3)}
    truth = {ego: np.zeros(3)}
    for t in event["teammates"]:
        truth[int(t["teammate"])] = np.asarray(t["truth"], float)
        if t.get("pose") is not None:
            estimate[int(t["teammate"])] = np.asarray(t["pose"], float)
    fig, ax = plt.subplots(figsize=FIGURE_INCHES)
    drawn: set[str] = set()

    def once(label: str) -> str | None:
        if label in drawn:
            return None
        drawn.add(label)
        return label

    def at(member: int) -> np.ndarray:
        return estimate.get(member, truth.get(member, np.zeros(3)))

    for a, b, source in event.get("edges", []):
        pa, pb = at(a), at(b)
        name = SOURCES.get(source, source)
        ax.plot(
            [pa[0], pb[0]],
            [pa[1], pb[1]],
            color=PALETTE[name],
            linewidth=2.2,
            zorder=2,
            label=once(f"edge: {name}"),
        )
    for a, b, _ in event.get("removed", []):
        pa, pb = at(a), at(b)
        ax.plot(
            [pa[0], pb[0]],
            [pa[1], pb[1]],
            color=PALETTE["removed edge"],
            linewidth=2,
            linestyle="--",
            zorder=2,
            label=once("edge removed by the cycle check"),
        )
    for t in event["teammates"]:
        member, true = int(t["teammate"]), truth[int(t["teammate"])]
        ax.scatter(
            *true[:2],
            s=90,
            facecolors="none",
            edgecolors=PALETTE["teammate"],
            linewidths=1.6,
            zorder=3,
            label=once("teammate, true pose"),
        )
        ax.annotate(
            "",
            true[:2] + ARROW_M * np.array([np.cos(true[2]), np.sin(true[2])]),
            true[:2],
            arrowprops={"arrowstyle": "->", "color": PALETTE["teammate"]},
        )
        if member in estimate and member != ego:
            p = estimate[member]
            ring = _ellipse(np.asarray(t["covariance"], float).reshape(3, 3)) + p[:2]
            ax.plot(*ring.T, color=PALETTE["team estimate"], linewidth=1, alpha=0.8, zorder=3)
            ax.plot(
                [true[0], p[0]],
                [true[1], p[1]],
                color=PALETTE["team estimate"],
                linewidth=0.8,
                zorder=3,
            )
            ax.scatter(
                *p[:2],
                s=60,
                color=PALETTE["team estimate"],
                zorder=4,
                label=once("team estimate (2-sigma ellipse)"),
            )
            how = "direct" if t["direct"] else "via " + str(t["path"][-2])
            text = (
                f"{member} ({how}, {t['pe_m']:.1f} m off)" if t["pe_m"] is not None else str(member)
            )
        else:
            text = f"{member} (no pose)"
        ax.annotate(text, true[:2], xytext=(6, 6), textcoords="offset points", fontsize=9)
    ax.scatter([0], [0], marker="^", s=160, color=PALETTE["ego"], zorder=5, label="ego")
    ax.annotate(f"ego {ego}", (0, 0), xytext=(6, -12), textcoords="offset points", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x ahead of the ego (m)")
    ax.set_ylabel("y left of the ego (m)")
    posed = [t for t in event["teammates"] if t.get("pose") is not None]
    through = sum(not t["direct"] for t in posed)
    ax.set_title(
        f"team of ego {ego} at step {event['step']} ({event['step'] / 10:.1f} s): "
        f"{len(posed)} of {len(event['teammates'])} teammates posed, {through} through others;"
        f"\n{len(event.get('edges', []))} edges, {len(event.get('removed', []))} removed, "
        f"{event.get('loops', 0)} loops checked",
        fontsize=11,
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
