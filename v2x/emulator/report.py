"""The emulation's report: every process's event log in, one JSON report out.

Pure: LogReader reads the logs, Report folds their events into the report and the live
progress line, summary_text prints it. Nothing here starts a process or reads a clock, so
a report can be rebuilt from a run's logs at any time (docs/emulator.md lists the fields).

The report believes only what the run's own processes could know. Only the run's vehicles
(its team) are vehicles; any other name seen on a key or a liveliness token is counted
under membership.unknown. The run errors (v2x.emulator.run_checks) flag what cannot
have happened in a healthy run, and the security section (v2x.emulator.security_report)
what the egos refused.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from nope.metrics import MatchCounts
from v2x.emulator.options import EmulateOptions
from v2x.emulator.run_checks import (
    WINDOW_S,
    ChildExit,
    Sample,
    died,
    excess_throughput,
    impossible_counts,
    lag_spread,
    max_window_bytes,
    unheard,
    vehicle_order,
    world_agreement,
    world_disagrees,
)
from v2x.emulator.security_report import SecurityFold, security_line
from v2x.emulator.team_report import TeamFold
from v2x.emulator.track_report import TrackingFold
from v2x.runtime import RunClock

AOI_SAMPLE_S = 0.01  # age of information is sampled on this grid
CHANNEL_NAME = "channel"  # v2x.transport.CHANNEL_ID (not imported: that module loads Zenoh)


def fmt(value: Any, spec: str = ".1f") -> str:
    """A figure for a report line, "-" when it could not be measured."""
    return "-" if value is None else format(value, spec)


def parts_dir_for(events_path: str) -> Path:
    """Where the per-process logs of `--events OUT.jsonl` go: OUT.jsonl.parts/."""
    return Path(f"{events_path}.parts")


def normalize(proc: str, event: dict[str, Any], clock: RunClock) -> dict[str, Any]:
    """The event with its process's name and a "t" in run seconds.

    Every process logs run time (v2x.runtime.EventLog); events written before the epoch
    was known carry only "wall", which the epoch turns into run time.
    """
    event = dict(event)
    event.setdefault("proc", proc)
    if "t" not in event and "wall" in event:
        event["t"] = event["wall"] - clock.epoch_wall
    return event


class LogReader:
    """Reads the per-process logs incrementally: every poll returns the new complete lines."""

    def __init__(self, directory: Path, clock: RunClock):
        self.directory = directory
        self.clock = clock
        self.offsets: dict[Path, int] = {}
        self.partial: dict[Path, str] = {}

    def poll(self) -> list[dict[str, Any]]:
        events = []
        for path in sorted(self.directory.glob("*.jsonl")):
            with open(path, encoding="utf-8", errors="replace") as f:
                f.seek(self.offsets.get(path, 0))
                chunk = f.read()
                self.offsets[path] = f.tell()
            text = self.partial.pop(path, "") + chunk
            lines = text.split("\n")
            if lines[-1]:  # a line still being written: keep it for the next poll
                self.partial[path] = lines[-1]
            for line in lines[:-1]:
                if not line.strip():
                    continue
                try:
                    raw = json.loads(line)
                except json.JSONDecodeError:  # a line cut short by a kill mid-write
                    continue
                events.append(normalize(path.stem, raw, self.clock))
        return events


def merge_logs(directory: Path, out: Path, clock: RunClock) -> int:
    """All processes' events in one JSON-lines file, in order of run time; returns the count."""
    events = LogReader(directory, clock).poll()
    events.sort(key=lambda e: e.get("t", math.inf))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "w") as f:
        for e in events:
            f.write(json.dumps(e) + "\n")
    os.replace(tmp, out)
    return len(events)


def percentiles(values: Iterable[float], scale: float = 1.0) -> dict[str, float | None]:
    import numpy as np

    v = np.asarray(list(values), np.float64) * scale
    if not len(v):
        return {"p50": None, "p95": None, "p99": None, "max": None, "count": 0}
    p50, p95, p99 = np.percentile(v, [50, 95, 99])
    return {
        "p50": float(p50),
        "p95": float(p95),
        "p99": float(p99),
        "max": float(v.max()),
        "count": int(len(v)),
    }


def _median(values: list[float]) -> float | None:
    import numpy as np

    return float(np.median(values)) if values else None


def _vehicle_figures() -> dict[str, Any]:
    return {
        "sent": 0,
        "sent_bytes": 0,
        "delivered": 0,
        "delivered_bytes": 0,
        "received": 0,
        "skipped_frames": 0,
        "encode_errors": 0,
        "budget": None,
        "cpu_s": None,
        "lateness": [],
    }


class Report:
    """Folds the events of a run into the report; also gives the live progress line.

    team: the vehicle ids of the run, by default the vehicles these options start. Only
    they are vehicles in the report; any other name, on a key or a liveliness token, is
    counted under membership.unknown (a forged token or packet must not make a vehicle).
    """

    def __init__(self, options: EmulateOptions, run: str, team: set[int] | None = None):
        self.options = options
        self.run = run
        first = options.first_vehicle
        # The vehicles that ran on this host: only their sent counts are in its logs.
        self.local_vehicles = {str(v) for v in range(first, first + options.vehicles)}
        self.team = {str(v) for v in team} if team is not None else set(self.local_vehicles)
        self.vehicles: dict[str, dict[str, Any]] = {}
        self.unknown: dict[str, dict[str, int]] = {}
        self.offered_packets = self.offered_bytes = 0
        self.delivered_packets = self.delivered_bytes = 0
        self.drops = {"queue": 0, "loss": 0, "decode": 0}
        self.channel_stats: dict[str, Any] | None = None
        self.departures: list[tuple[float, int]] = []  # (departure, payload bytes)
        # sender -> the radio model's (delivery time, bytes), in the channel's order
        self.delivery_times: dict[str, list[tuple[float, int]]] = defaultdict(list)
        # The ego whose arrivals measure the throughput: ego 0, the first one.
        self.receiver: str | None = "0" if options.egos else None
        self.samples: dict[str, list[Sample]] = defaultdict(list)  # ego -> all on rx/**
        # (ego, teammate) -> (arrival, capture) of every packet the ego accepted from it,
        # in the ego's order
        self.accepted: dict[tuple[str, str], list[tuple[float, float]]] = defaultdict(list)
        self.latencies: list[float] = []  # seconds, capture to arrival, teammates' packets
        self.pairs = self.overlap_correct = self.tp = self.fp = self.fn = 0
        self.pe: list[float] = []
        self.re: list[float] = []
        self.skipped_pairs: dict[str, int] = defaultdict(int)
        self.egos: dict[str, dict[str, Any]] = {}
        self.joined: list[dict[str, Any]] = []
        self.left: list[dict[str, Any]] = []
        self.processes: dict[str, dict[str, Any]] = {}
        self.exits: list[ChildExit] = []
        self.shutdown_begun = False  # the orchestrator's "shutdown" event has been read
        self.children_cpu_s: float | None = None
        self.errors: list[dict[str, Any]] = []  # logged by the processes themselves
        self.tracking = TrackingFold()  # the "tracking" section (v2x.emulator.track_report)
        self.team_layer = TeamFold()  # the "team" section (v2x.emulator.team_report)
        # (ego, teammate) -> the sensor noise the ego assumed last, from "noise" events
        self.assumed_noise: dict[str, dict[str, Any]] = {}
        self.security = SecurityFold(options.insecure)
        self.world_digests: dict[int, dict[str, str]] = defaultdict(dict)  # step -> proc

    def _ego(self, ego: Any) -> dict[str, Any]:
        return self.egos.setdefault(
            str(ego),
            {"received": 0, "decoded": 0, "decode_errors": 0, "pairs": 0, "skipped_pairs": 0},
        )

    def _teammate(self, vehicle: Any) -> dict[str, Any] | None:
        """The figures of a vehicle of the team; None for any other name."""
        name = str(vehicle)
        if name not in self.team:
            return None
        return self.vehicles.setdefault(name, _vehicle_figures())

    def _stranger(self, name: Any) -> dict[str, int]:
        """The counts of a name that is not the team's: joined and left (its liveliness
        token, as ego 0 saw it), offered (packets on tx/<name> at the channel), arrived
        (packets on rx/<name> at the egos, accepted or not)."""
        return self.unknown.setdefault(
            str(name), {"joined": 0, "left": 0, "offered": 0, "arrived": 0}
        )

    def add(self, e: dict[str, Any]) -> None:
        kind, t, proc = e.get("event"), e.get("t"), e.get("proc", "")
        if "ego" in e:
            self.tracking.add(e)
            self.team_layer.add(e)
        self.security.add(e)
        if kind == "error":  # from any process, the channel and the router included
            self.errors.append({"proc": proc, "kind": "reported", "error": e.get("error")})
        elif proc == "channel":
            self._channel(kind, e)
        elif kind in ("sent", "skipped", "encode_error", "budget"):
            self._vehicle(kind, e)
        elif kind in ("running", "vehicle_stop", "ego_stop"):
            # CPU seconds while the run ran: at the stop minus at step 0 (so the start-up,
            # imports and building the world, is left out).
            # An ego's inference worker reports its own, from its ready message to its stop.
            who = self._teammate(e["vehicle"]) if "vehicle" in e else self._ego(e["ego"])
            if who is None:
                return
            sign = -1.0 if kind == "running" else 1.0
            spent = e.get("cpu_s", 0.0) + e.get("worker_cpu_s", 0.0)
            who["cpu_s"] = (who.get("cpu_s") or 0.0) + sign * spent
            if kind == "ego_stop":
                who["ticks_skipped"] = e.get("ticks_skipped")
        elif kind in ("arrival", "decode_error", "rejected"):
            self._sample(kind, e)
        elif kind == "world_digest":
            self.world_digests[int(e["step"])][proc] = str(e["digest"])
        elif kind == "pair":
            self._pair(e)
        elif kind == "noise":
            self.assumed_noise[f"{e['ego']}<-{e['mate']}"] = {
                key: e.get(key) for key in ("step", "declared", "assumed", "samples")
            }
        elif kind == "pair_skipped":
            self.skipped_pairs[e["reason"]] += 1
            self._ego(e["ego"])["skipped_pairs"] += 1
        elif kind in ("join", "leave") and str(e["ego"]) == self.receiver:
            self._membership(kind, str(e["vehicle"]), t)
        elif kind == "spawn":
            self.processes[e["name"]] = {"pid": e["pid"], "exitcode": None}
        elif kind == "exit":
            self.processes.setdefault(e["name"], {})["exitcode"] = e["exitcode"]
            # Both events are in the orchestrator's log, which is read in order.
            self.exits.append(ChildExit(e["name"], e["exitcode"], t, not self.shutdown_begun))
        elif kind == "shutdown" and proc == "orchestrator":
            self.shutdown_begun = True
        elif kind == "stop" and proc == "orchestrator":
            self.children_cpu_s = e.get("children_cpu_s")

    def _vehicle(self, kind: str, e: dict[str, Any]) -> None:
        """An event of a vehicle process of this host (the orchestrator starts only team
        members, so others are not expected)."""
        v = self._teammate(e["vehicle"])
        if v is None:
            return
        if kind == "sent":
            v["sent"] += 1
            v["sent_bytes"] += e["bytes"]
            v["lateness"].append(e["lateness_s"])
        elif kind == "skipped":
            v["skipped_frames"] += e["frames"]
        elif kind == "encode_error":
            v["encode_errors"] += 1
        elif kind == "budget":
            v["budget"] = e["budget"]

    def _channel(self, kind: str | None, e: dict[str, Any]) -> None:
        sender = str(e.get("sender"))
        if kind in ("offered", "rejected") and sender not in self.team:
            self._stranger(sender)["offered"] += 1
        if kind == "offered":
            self.offered_packets += 1
            self.offered_bytes += e["bytes"]
        elif kind == "dropped":
            self.drops[e["reason"]] = self.drops.get(e["reason"], 0) + 1
        elif kind == "delivered":
            self.delivered_packets += 1
            self.delivered_bytes += e["bytes"]
            self.departures.append((e["departure"], e["bytes"]))
            # The model's delivery time; the publish time ("t") of a log without it.
            self.delivery_times[sender].append((e.get("delivered", e.get("t")), e["bytes"]))
            v = self._teammate(sender)
            if v is not None:
                v["delivered"] += 1
                v["delivered_bytes"] += e["bytes"]
        elif kind == "stats":
            self.channel_stats = e

    def _sample(self, kind: str, e: dict[str, Any]) -> None:
        """A packet that reached an ego on rx/<sender>: accepted and decoded ("arrival"),
        not decodable ("decode_error"), or refused by its checks ("rejected")."""
        ego_id, sender = str(e["ego"]), str(e["sender"])
        t_arrival = e.get("t_arrival", e.get("t"))
        ego = self._ego(ego_id)
        ego["received"] += 1
        self.samples[ego_id].append(Sample(t_arrival, e["bytes"], sender))
        teammate = self._teammate(sender)
        if teammate is None:
            self._stranger(sender)["arrived"] += 1
        if kind == "rejected":  # counted in the security section
            return
        if kind == "decode_error":
            ego["decode_errors"] += 1
            self.drops["decode"] += 1
            return
        ego["decoded"] += 1
        if teammate is None:  # whatever it claims, it is no teammate's
            return
        self.accepted[(ego_id, sender)].append((t_arrival, e["capture"]))
        self.latencies.append(t_arrival - e["capture"])
        if ego_id == self.receiver:
            teammate["received"] += 1

    def _membership(self, kind: str, name: str, t: float | None) -> None:
        """A liveliness token of `name` that ego 0 saw come or go."""
        if name not in self.team and name != CHANNEL_NAME:
            self._stranger(name)["joined" if kind == "join" else "left"] += 1
            return
        entry = {"vehicle": name, "t": t}
        if kind == "join":
            self.joined.append(entry)
        elif t is not None and t < self.options.duration_s:
            # Vehicles hold their token until the run's end: going earlier is leaving.
            self.left.append(entry)

    def _pair(self, e: dict[str, Any]) -> None:
        self.pairs += 1
        self._ego(e["ego"])["pairs"] += 1
        self.overlap_correct += e["overlap"] == e["overlap_true"]
        self.tp += e["tp"]
        self.fp += e["fp"]
        self.fn += e["fn"]
        if e["pe_m"] is not None:
            self.pe.append(e["pe_m"])
            self.re.append(e["re_deg"])

    # -- derived figures

    def f1(self) -> float | None:
        """None while no true correspondence has arrived: recall, hence F1, is undefined
        (small fleets may never see a common object)."""
        if self.tp + self.fn == 0:
            return None
        return MatchCounts(self.tp, self.fp, self.fn).f1

    def received_samples(self) -> list[Sample]:
        """Every packet that reached the receiver (ego 0)."""
        return self.samples.get(self.receiver, []) if self.receiver is not None else []

    def rx_bps(self, since: float, until: float) -> float:
        span = max(until - since, 1e-9)
        return 8 * sum(x.bytes for x in self.received_samples() if since <= x.t < until) / span

    def progress_line(self, now: float) -> str:
        sent = sum(v["sent"] for v in self.vehicles.values())
        skipped = sum(self.skipped_pairs.values())
        rejected = self.security.rejected_so_far()
        return (
            f"[{now:6.1f} s] sent {sent}  delivered {self.delivered_packets}  "
            f"drops q {self.drops['queue']} l {self.drops['loss']} "
            f"dec {self.drops['decode']}  rx {self.rx_bps(now - 1, now) / 1e6:.2f} Mbit/s  "
            f"pairs {self.pairs} (skipped {skipped})  F1 {fmt(self.f1(), '.3f')}"
            + (f"  rejected {rejected}" if rejected else "")
        )

    def age_of_information(self, end: float) -> list[float]:
        """now - capture time of the newest packet received, per (ego, teammate), on a grid.

        From a teammate's first arrival until it left or the last capture of the run.
        """
        import numpy as np

        left = {str(x["vehicle"]): x["t"] for x in self.left}
        ages: list[float] = []
        for (ego, sender), accepted in self.accepted.items():
            if sender == ego:
                continue
            items = sorted(accepted)
            arrived = np.array([a for a, _ in items])
            newest = np.maximum.accumulate(np.array([c for _, c in items]))
            stop = min(end, left.get(sender, end))
            grid = np.arange(arrived[0], stop, AOI_SAMPLE_S)
            if not len(grid):
                continue
            index = np.searchsorted(arrived, grid, side="right") - 1
            ages.extend((grid - newest[index]).tolist())
        return ages

    def run_errors(self, seconds: float) -> list[dict[str, Any]]:
        """The errors the processes logged, then those the checks find (run_checks)."""
        o = self.options
        killed = {x.name for x in self.exits if x.exitcode != 0}
        received = {ego_sender: len(x) for ego_sender, x in self.accepted.items()}
        counts = impossible_counts(
            {v: f["sent"] for v, f in self.vehicles.items()},
            {v: f["delivered"] for v, f in self.vehicles.items()},
            received,
            sent_known=self.local_vehicles & self.team,
            delivered_known=o.channel,
            killed=killed,
        )
        spreads: dict[str, float | None] = {}
        for ego in self.samples:
            if not o.channel:  # the model's delivery times are on another host
                spreads[ego] = None
                continue
            spreads[ego] = lag_spread(self.delivery_times, self.samples[ego])
        throughput = excess_throughput(self.samples, o.shaper_config(), spreads)
        sent_here = sum(f["sent"] for v, f in self.vehicles.items() if v in self.local_vehicles)
        silence = unheard(self.offered_packets, sent_here, o.channel, seconds)
        worlds = world_disagrees(self.world_digests)
        return self.errors + died(self.exits) + counts + throughput + silence + worlds

    def build(self, *, interrupted: bool, seconds: float) -> dict[str, Any]:
        o = self.options
        measured = max(min(seconds, o.duration_s + o.grace_s), 1e-9)
        at_receiver = self.received_samples()
        received = sum(x.bytes for x in at_receiver)
        window = max_window_bytes(
            [x.t for x in at_receiver], [x.bytes for x in at_receiver], WINDOW_S
        )
        departed = max_window_bytes(
            [t for t, _ in self.departures], [b for _, b in self.departures], WINDOW_S
        )
        vehicles = {}
        for vid in sorted(self.vehicles, key=vehicle_order):
            v = dict(self.vehicles[vid])
            lateness = v.pop("lateness")
            v["lateness_ms"] = percentiles(lateness, 1e3)
            vehicles[vid] = v
        lat = percentiles(self.latencies, 1e3)
        aoi = percentiles(self.age_of_information(min(seconds, o.duration_s)), 1e3)
        return {
            "run": {
                "id": self.run,
                "vehicles": o.vehicles,
                "first_vehicle": o.first_vehicle,
                "egos": o.egos,
                "duration_s": o.duration_s,
                "grace_s": o.grace_s,
                "seconds": seconds,
                "seed": o.seed,
                "mode": o.mode,
                "budget": o.budget if o.budget is not None else "auto",
                "drop_policy": o.drop_policy,
                "checkpoint": o.checkpoint,
                "alternatives": o.alternatives,
                "estimate_noise": o.estimate_noise,
                "decisions": o.decisions,
                "connect": o.connect,
                "interrupted": interrupted,
                "team": sorted(self.team, key=vehicle_order),
                "errors": self.run_errors(seconds),
            },
            "channel": {
                "rate_bps": o.rate_bps,
                "mode": o.mode,
                "offered_packets": self.offered_packets,
                "offered_bytes": self.offered_bytes,
                "delivered_packets": self.delivered_packets,
                "delivered_bytes": self.delivered_bytes,
                "receiver": self.receiver,
                "received_bytes": received,
                "throughput_bps": 8 * received / measured,
                "max_window_throughput_bps": 8 * window / WINDOW_S,
                "max_window_departed_bps": 8 * departed / WINDOW_S,
                "pending_at_stop": (self.channel_stats or {}).get("pending_at_stop"),
                "publish_lag_max_s": (self.channel_stats or {}).get("publish_lag_max_s"),
            },
            "drops": dict(self.drops),
            "latency_ms": lat,
            "age_of_information_ms": aoi,
            "ego": {
                "pairs": self.pairs,
                "overlap_accuracy": self.overlap_correct / self.pairs if self.pairs else None,
                "f1": self.f1(),
                "tp": self.tp,
                "fp": self.fp,
                "fn": self.fn,
                "pe_median_m": _median(self.pe),
                "re_median_deg": _median(self.re),
                "posed_pairs": len(self.pe),
                "skipped_pairs": dict(self.skipped_pairs),
                "per_ego": self.egos,
            },
            "tracking": self.tracking.build(),
            "team": self.team_layer.build(),
            "noise": dict(sorted(self.assumed_noise.items())),
            "security": self.security.build(),
            "world": {"backend": o.world or "builtin", **world_agreement(self.world_digests)},
            "vehicles": vehicles,
            "membership": {
                "joined": self.joined,
                "left": self.left,
                "unknown": dict(sorted(self.unknown.items(), key=lambda x: vehicle_order(x[0]))),
            },
            "processes": self.processes,
            "cpu_s": {
                # While the run ran (from step 0 to the stop).
                "vehicles": sum(v.get("cpu_s") or 0.0 for v in self.vehicles.values()),
                "egos": sum(v.get("cpu_s") or 0.0 for v in self.egos.values()),
                # Every child of the orchestrator, the channel and the router included,
                # start-up included.
                "all_processes": self.children_cpu_s,
            },
        }


def team_lines(t: dict[str, Any]) -> list[str]:
    """The summary's team line: none for a run without the team layer."""
    if not t.get("enabled"):
        return []
    return [
        f"  team      pose availability {fmt(t['pose_availability'], '.3f')} over "
        f"{t['teammates']} teammates joined to the ego ({fmt(t['poses_through'], '.3f')} "
        f"through others), false poses {fmt(t['false_pose_rate'], '.4f')}; "
        f"{t['pairs_decided']} of {t['pairs_planned']} teammate pairs decided in time, "
        f"{t.get('pairs_decided_late', 0)} late; team layer "
        f"{fmt(t['team_ms_mean'], '.1f')} ms per frame"
    ]


def summary_text(r: dict[str, Any]) -> str:
    """The human summary printed at the end of a run; its run errors come first."""

    c, d, e, lat = r["channel"], r["drops"], r["ego"], r["latency_ms"]
    k = r["tracking"]
    left = ", ".join(f"{x['vehicle']} at {x['t']:.1f} s" for x in r["membership"]["left"])
    unknown = r["membership"]["unknown"]
    skipped = sum(v["skipped_frames"] for v in r["vehicles"].values())
    unsent = sum(v["encode_errors"] for v in r["vehicles"].values())
    errors = r["run"]["errors"]
    lines = [
        f"run {r['run']['id']}: {r['run']['vehicles']} vehicles, {r['run']['egos']} ego(s), "
        f"{r['run']['seconds']:.1f} s{' (interrupted)' if r['run']['interrupted'] else ''}"
        f"{f'; {len(errors)} RUN ERROR(S)' if errors else ''}",
    ]
    for error in errors:
        lines.append(f"  ERROR     {error['proc']} ({error.get('kind')}): {error['error']}")
    lines += [
        f"  channel   {c['rate_bps'] / 1e6:.3g} Mbit/s {c['mode']}: offered "
        f"{c['offered_packets']} packets / {c['offered_bytes']} B, delivered "
        f"{c['delivered_packets']} / {c['delivered_bytes']} B",
        f"  receiver  ego {c['receiver']}: {c['throughput_bps'] / 1e6:.3f} Mbit/s mean, "
        f"{c['max_window_throughput_bps'] / 1e6:.3f} Mbit/s in the busiest 1 s",
        f"  drops     queue {d['queue']}, loss {d['loss']}, decode {d['decode']}",
        security_line(r["security"]),
        f"  latency   p50 {fmt(lat['p50'])} ms, p95 {fmt(lat['p95'])} ms, "
        f"p99 {fmt(lat['p99'])} ms; age of information p50 "
        f"{fmt(r['age_of_information_ms']['p50'])} ms",
        f"  ego       {e['pairs']} pairs scored (skipped {sum(e['skipped_pairs'].values())}), "
        f"overlap accuracy {fmt(e['overlap_accuracy'], '.3f')}, F1 {fmt(e['f1'], '.3f')}, "
        f"PE median {fmt(e['pe_median_m'], '.2f')} m, RE median "
        f"{fmt(e['re_median_deg'], '.2f')} deg",
        f"  tracking  pose availability {fmt(k['pose_availability'], '.3f')} (lowest "
        f"{fmt(k['pose_availability_min'], '.3f')}, {k['teammates_fixed']} of "
        f"{k['teammates_overlapped']} overlapping teammates fixed; "
        f"{fmt(k['pose_availability_after_overlap'], '.3f')} from the first overlap), "
        f"overlap accuracy {fmt(k['overlap_accuracy'], '.3f')}, NDA {fmt(k['nda'], '.3f')}, "
        f"false tracks {fmt(k['false_track_rate'], '.3f')}; {k['tracks_started']} tracks "
        f"started, {sum(k['tracks_dropped'].values())} dropped; tracker "
        f"{fmt(k['tracker_ms']['mean'], '.1f')} ms per frame",
        *team_lines(r["team"]),
        f"  world     {r['world']['backend']}: the processes' copies agree at "
        f"{r['world']['checked_steps'] - len(r['world']['disagreeing_steps'])} of "
        f"{r['world']['checked_steps']} checked steps",
        f"  vehicles  {len(r['vehicles'])} seen, {skipped} frames skipped (late), {unsent} "
        f"not encodable; left during the run: {left or 'none'}"
        + (f"; unknown names: {', '.join(unknown)}" if unknown else ""),
    ]
    return "\n".join(lines)
