"""The report's "team" section: the team layer's frames (`v2x emulate --team`).

Pure, like v2x.emulator.report, which feeds it every event. Each "team" event
(v2x.ego_team) is one team frame of one ego: every teammate's pose or none, whether a path
of truly overlapping views joined it to the ego, and the frame's pairs and edges. The
figures are nope.team.metrics' (the definitions of `v2x bench team`), pooled over the egos:
pose_availability over the frames where a teammate was joined to the ego, the
false-pose rate, the shares of poses direct and through others, and per teammate
("<ego>/<teammate>"). `pairs_decided` were decided in time for their frame,
`pairs_decided_late` after it (only later frames have them), and `pairs_unscored` is what
the compute budget planned and the ego never decided, the target being under 5 % of those
planned. Without team events (a run without --team) the section is {"enabled": false}.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nope.team.metrics import MemberFrame, team_metrics


class TeamFold:
    """Folds the team events of a run; build() gives the report's "team" section."""

    def __init__(self) -> None:
        self.frames: list[MemberFrame] = []
        self.planned = 0
        self.decided = 0
        self.decided_late = 0
        self.edges = 0
        self.removed = 0
        self.loops = 0
        self.inconsistent = 0
        self.team_ms: list[float] = []
        self.errors = 0
        self.events = 0
        self.egos: dict[str, int] = {}

    def add(self, e: dict[str, Any]) -> None:
        kind = e.get("event")
        if kind == "team_error":
            self.errors += 1
        if kind != "team":
            return
        self.events += 1
        ego = int(e["ego"])
        scene = self.egos.setdefault(str(ego), len(self.egos))
        for t in e.get("teammates", []):
            self.frames.append(
                MemberFrame(
                    scene,
                    int(t["teammate"]),
                    int(e["step"]),
                    bool(t["joined"]),
                    t.get("pe_m"),
                    t.get("re_deg"),
                    bool(t.get("direct")),
                )
            )
        self.planned += int(e.get("pairs_planned", 0))
        self.decided += int(e.get("pairs_decided", 0))
        self.decided_late += int(e.get("pairs_decided_late", 0))
        self.edges += len(e.get("edges", []))
        self.removed += len(e.get("removed", []))
        self.loops += int(e.get("loops", 0))
        self.inconsistent += int(e.get("inconsistent", 0))
        self.team_ms.append(float(e.get("team_ms", 0.0)))

    def build(self) -> dict[str, Any]:
        if not self.events:
            return {"enabled": False}
        metrics = team_metrics(self.frames)
        # keyed "<ego>/<teammate>", as the tracking section's
        by_index = {index: ego for ego, index in self.egos.items()}
        per = {
            f"{by_index[int(k.split('/')[0])]}/{k.split('/')[1]}": v
            for k, v in metrics.pop("per_teammate").items()
        }
        unscored = self.planned - self.decided - self.decided_late
        return {
            "enabled": True,
            **metrics,
            "per_teammate": per,
            "team_frames": self.events,
            "pairs_planned": self.planned,
            "pairs_decided": self.decided,
            "pairs_decided_late": self.decided_late,
            "pairs_unscored": unscored,
            "unscored_share": unscored / self.planned if self.planned else None,
            "edges_per_frame": self.edges / self.events,
            "edges_removed": self.removed,
            "loops": self.loops,
            "inconsistent_loops": self.inconsistent,
            "team_ms_mean": float(np.mean(self.team_ms)),
            "team_ms_p95": float(np.percentile(self.team_ms, 95)),
            "errors": self.errors,
        }
