"""The report's "tracking" section: the egos' tracked decisions, from their events.

Pure, like v2x.emulator.report (which feeds it every event): "pair" events carry each
scored pair's tracked decision, "track" events every tracked teammate at every ego step
(v2x.ego_tracking), "track_frame" events the ego's steps. The figures are
nope.sequence_metrics' (the definitions of `v2x evaluate --sequences`), on two kinds of
frames:

- the scored pairs, for the overlap decision: overlap_accuracy and nda, tracked and
  single-frame on the same pairs;
- every ego step of every teammate from its first track event on (a step without one is a
  step without a pose), until the teammate left: pose_availability (the share of steps
  after its first fix, its first step with a pose, that have a pose within 2 m and
  5 deg), the PE/RE medians over the steps with a pose, and the false-track rate (a
  confident pose more than 5 m off). A step has a pose when the ego gives one
  (the track event's `posed`: a confirmed or coasting track).

pose_availability counts the teammates that overlapped the ego at least once (truth, over
the scored pairs): the target is that each of them keeps a pose for 90 % of the rest
of the run. Every tracked teammate is in `per_teammate`, keyed "<ego>/<teammate>".
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np

from nope.sequence_metrics import Frame, sequence_metrics

CONFIDENT = ("confirmed", "coasting")
DEFAULT_HZ = 10.0


@dataclass
class TrackStep:
    """What the track events of one teammate say about one ego step."""

    posed: bool
    confident: bool
    pe_m: float | None
    re_deg: float | None


def _mean(flags: list[bool]) -> float | None:
    return float(np.mean(flags)) if flags else None


def _ms_stats(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"mean": None, "p50": None, "p95": None, "p99": None, "max": None, "count": 0}
    v = np.asarray(values, np.float64)
    p50, p95, p99 = np.percentile(v, [50, 95, 99])
    return {
        "mean": float(v.mean()),
        "p50": float(p50),
        "p95": float(p95),
        "p99": float(p99),
        "max": float(v.max()),
        "count": len(v),
    }


class TrackingFold:
    """Folds the tracking events of a run; build() gives the report's "tracking" section."""

    def __init__(self) -> None:
        self.hz: dict[str, float] = {}
        self.pairs: list[dict[str, Any]] = []
        # (ego, teammate) -> step -> what its track events say
        self.steps: dict[tuple[str, str], dict[int, TrackStep]] = defaultdict(dict)
        self.frames: dict[str, list[tuple[int, float]]] = defaultdict(list)  # (step, t)
        self.left: dict[tuple[str, str], float] = {}
        self.tracker_ms: list[float] = []  # per frame, wall time
        self.tracker_cpu_ms: list[float] = []  # per frame, CPU time
        self.dropped: Counter[str] = Counter()
        self.errors = 0

    def add(self, e: dict[str, Any]) -> None:
        kind = e.get("event")
        if kind == "ego_start":
            self.hz[str(e["ego"])] = float(e.get("hz") or DEFAULT_HZ)
        elif kind == "pair" and "track_outcome" in e:
            self.pairs.append(e)
        elif kind == "track":
            self._track(e)
        elif kind == "track_frame":
            self.frames[str(e["ego"])].append((int(e["step"]), float(e.get("t", math.inf))))
            self.tracker_ms.append(float(e["tracker_ms"]))
            self.tracker_cpu_ms.append(float(e.get("tracker_cpu_ms", math.nan)))
        elif kind == "leave":
            who = (str(e["ego"]), str(e["vehicle"]))
            self.left.setdefault(who, float(e.get("t", math.inf)))
        elif kind == "tracking_error":
            self.errors += 1

    def _track(self, e: dict[str, Any]) -> None:
        if e["state"] == "dropped":
            self.dropped[str(e.get("drop_reason"))] += 1
        steps = self.steps[(str(e["ego"]), str(e["teammate"]))]
        step = int(e["step"])
        here = TrackStep(bool(e["posed"]), e["state"] in CONFIDENT, e.get("pe_m"), e.get("re_deg"))
        before = steps.get(step)  # a track that ended and one that started at one step
        if before is None or (here.posed and not before.posed):
            steps[step] = here

    # -- the section

    def _teammate_frames(
        self, who: tuple[str, str], index: int, since: int | None
    ) -> list[tuple[int, Frame]]:
        """(step, frame) of every ego step of a teammate from its first track event (or
        `since`, its first true overlap, when that is earlier) until it left."""
        ego, _ = who
        hz = self.hz.get(ego, DEFAULT_HZ)
        steps = self.steps.get(who, {})
        starts = ([min(steps)] if steps else []) + ([since] if since is not None else [])
        if not starts:
            return []
        first, left = min(starts), self.left.get(who, math.inf)
        frame_steps = sorted({s for s, t in self.frames.get(ego, []) if s >= first and t < left})
        frame_steps = frame_steps or sorted(steps)  # logs without track_frame events
        frames = []
        for s in frame_steps:
            found = steps.get(s)
            posed = found is not None and found.posed and found.pe_m is not None
            frame = Frame(
                index,
                s / hz,
                overlap_true=False,  # not judged here: the scored pairs judge the overlap
                overlap=False,
                pe_m=found.pe_m if posed else None,
                re_deg=found.re_deg if posed else None,
                confident=posed and found.confident,
            )
            frames.append((s, frame))
        return frames

    def _pair_frames(self, index: dict[tuple[str, str], int]) -> tuple[list[Frame], list[Frame]]:
        """The scored pairs the tracker took, as (tracked, single-frame) frames."""
        tracked, single = [], []
        for p in self.pairs:
            if p["tracked_overlap"] is None:  # older than the ego's odometry, or an error
                continue
            who = (str(p["ego"]), str(p["mate"]))
            seconds = p["step"] / self.hz.get(who[0], DEFAULT_HZ)
            truth = bool(p["overlap_true"])
            # A couple never tracked and never overlapping still has its scored pairs.
            track = index.setdefault(who, len(index))
            tracked.append(Frame(track, seconds, truth, p["tracked_overlap"], None, None))
            single.append(Frame(track, seconds, truth, bool(p["overlap"]), None, None))
        return tracked, single

    def build(self) -> dict[str, Any]:
        first_overlap: dict[tuple[str, str], int] = {}
        for p in self.pairs:
            if p["overlap_true"]:
                who = (str(p["ego"]), str(p["mate"]))
                first_overlap[who] = min(first_overlap.get(who, p["step"]), p["step"])
        teammates = sorted(
            {w for w, steps in self.steps.items() if steps} | set(first_overlap),
            key=lambda w: (w[0].zfill(6), w[1].zfill(6)),
        )
        index = {who: k for k, who in enumerate(teammates)}
        per_teammate: dict[str, dict[str, Any]] = {}
        all_frames, overlapped_frames, after_overlap = [], [], []
        availability, to_fix = [], []
        for who in teammates:
            overlap = first_overlap.get(who)
            stepped = self._teammate_frames(who, index[who], overlap)
            frames = [f for _, f in stepped]
            figures = sequence_metrics(frames)
            fix = next((s for s, f in stepped if f.has_pose), None)
            hz = self.hz.get(who[0], DEFAULT_HZ)
            # From the first true overlap to the first pose at or after it (a pose before
            # it came from a wrong fix).
            found = None
            if overlap is not None:
                found = next((s for s, f in stepped if s >= overlap and f.has_pose), None)
            seconds = None if found is None else (found - overlap) / hz
            since_overlap = [
                f.good_pose for s, f in stepped if overlap is not None and s >= overlap
            ]
            per_teammate["/".join(who)] = {
                "overlapped": overlap is not None,
                "first_overlap_step": overlap,
                "first_fix_step": fix,
                "time_to_first_fix_s": seconds,
                "frames_after_first_fix": sum(
                    1 for s, _ in stepped if fix is not None and s >= fix
                ),
                "pose_availability": figures["pose_availability"],
                "pose_availability_after_overlap": _mean(since_overlap),
                "pe_median_m": figures["pe_median_m"],
                "re_median_deg": figures["re_median_deg"],
                "false_track_rate": figures["false_track_rate"],
            }
            all_frames.extend(frames)
            if overlap is not None:
                overlapped_frames.extend(frames)
                after_overlap.extend(since_overlap)
                if figures["pose_availability"] is not None:
                    availability.append(figures["pose_availability"])
                if seconds is not None:
                    to_fix.append(seconds)
        overall = sequence_metrics(all_frames)
        tracked_pairs, single_pairs = self._pair_frames(index)
        tracked, single = sequence_metrics(tracked_pairs), sequence_metrics(single_pairs)
        outcomes = Counter(str(p["track_outcome"]) for p in self.pairs)
        return {
            "frames": sum(len(v) for v in self.frames.values()),
            "teammates_tracked": sum(1 for w in teammates if self.steps.get(w)),
            "teammates_overlapped": len(first_overlap),
            "teammates_fixed": len(availability),  # of those that overlapped
            "pose_availability": sequence_metrics(overlapped_frames)["pose_availability"],
            "pose_availability_min": min(availability) if availability else None,
            "pose_availability_after_overlap": _mean(after_overlap),
            "pe_median_m": overall["pe_median_m"],
            "re_median_deg": overall["re_median_deg"],
            "false_track_rate": overall["false_track_rate"],
            "posed_frames": sum(1 for f in all_frames if f.has_pose),
            "time_to_first_fix_s": float(np.median(to_fix)) if to_fix else None,
            "pairs": len(tracked_pairs),
            "overlap_accuracy": tracked["overlap_accuracy"],
            "nda": tracked["nda"],
            "single_frame": {
                "overlap_accuracy": single["overlap_accuracy"],
                "nda": single["nda"],
            },
            "guided_overlaps": sum(1 for p in self.pairs if p.get("guided")),
            "outcomes": dict(sorted(outcomes.items())),
            "tracks_started": outcomes.get("started", 0),
            "tracks_dropped": dict(sorted(self.dropped.items())),
            "tracker_ms": _ms_stats(self.tracker_ms),
            "tracker_cpu_ms": _ms_stats([v for v in self.tracker_cpu_ms if not math.isnan(v)]),
            "errors": self.errors,
            "per_teammate": per_teammate,
        }
