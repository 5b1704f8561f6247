"""What got through in one run of `bench.security`, measured at the ego.

Accepted arrivals that are the attacker's, the pairs scored from them (each pair traced
back to its arrival through the ego's queue), rejections by reason, fake vehicles, the
budgets, latency and the busiest second against the cap; and the bars.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import numpy as np

from bench.attack_plan import (
    ATTACK_SEQ0,
    EGO_FAKE_TOKENS,
    FAKE_TOKENS,
    FAKE_VEHICLE,
    INSIDER,
    Phase,
    schedule,
)
from bench.attacks import Attacker
from bench.security_runs import RATE_BPS, RunResult, Scenario, key_store_vehicles
from v2x.emulator import run_checks
from v2x.emulator.run_checks import Sample, max_window_bytes

WINDOW_S = 1.0


UNMEASURED_SPREAD_S = 0.5  # the lag spread allowed when it cannot be measured


START_UP_S = 1.0  # the first second of a run is slower through Zenoh (docs/emulator.md)


FAKE_NAMES = {str(v) for v in (*FAKE_TOKENS, *EGO_FAKE_TOKENS, FAKE_VEHICLE)}


# Pair skips that happen right after the arrival they are about (Ego.handle).
IMMEDIATE_SKIPS = {"sender_mismatch", "feature_dim", "unknown_vehicle"}


def classify_arrivals(ego_log: list[dict[str, Any]], credentialed: set[str]) -> list[str]:
    """A kind for each "arrival" event of ego-0, in order: "own" (its own packets),
    "replayed" (a (sender, seq) accepted before: a replay or a tampered copy), "forged" (a
    seq of the attacker's range from a vehicle whose key it does not hold), "credential"
    (that range from a vehicle whose key it holds: its own packets, authentic), "real"."""
    seen: set[tuple[str, int]] = set()
    kinds = []
    for e in ego_log:
        if e["event"] != "arrival":
            continue
        key = (str(e["sender"]), int(e["seq"]))
        if key[0] == str(e["ego"]):
            kind = "own"
        elif key in seen:
            kind = "replayed"
        elif key[1] >= ATTACK_SEQ0:
            kind = "credential" if key[0] in credentialed else "forged"
        else:
            kind = "real"
        seen.add(key)
        kinds.append(kind)
    return kinds


def _take(queue: list[int], log: list[dict[str, Any]], step: int, prefer: int) -> int | None:
    """Remove from `queue` (indices into the log, oldest first) the entry at `prefer` if it
    is of `step`, else the oldest of `step`; its index, or None."""
    if queue and -len(queue) <= prefer < len(queue) and log[queue[prefer]]["step"] == step:
        return queue.pop(prefer)
    for k, index in enumerate(queue):
        if log[index]["step"] == step:
            return queue.pop(k)
    return None


def attribute_pairs(ego_log: list[dict[str, Any]]) -> list[int | None]:
    """For each "pair" event of ego-0, in order, the index in `ego_log` of the arrival it
    scored (None when it cannot be told).

    The ego's queue, replayed from its log (v2x/ego.py): an accepted teammate packet waits
    (the newest per teammate), a newer one supersedes it, a batch takes the waiting ones,
    and at most one batch is out. So per teammate at most two packets are pending: the one
    out (older) and the one waiting. A pair is the one out: the oldest pending; a
    "superseded" skip is the one waiting: the one before the arrival that superseded it.
    """
    pending: dict[int, list[int]] = defaultdict(list)
    last: tuple[int, int] | None = None  # (mate, index) of the newest arrival
    pairs: list[int | None] = []
    for index, e in enumerate(ego_log):
        kind = e["event"]
        if kind == "arrival":
            sender = str(e["sender"])
            last = None
            if sender != str(e["ego"]) and sender.isdigit():
                pending[int(sender)].append(index)
                last = (int(sender), index)
        elif kind == "pair_skipped":
            if e["reason"] in IMMEDIATE_SKIPS:
                if last is not None and last[1] in pending[last[0]]:
                    pending[last[0]].remove(last[1])
                last = None
            else:
                prefer = -2 if e["reason"] == "superseded" else 0
                _take(pending[int(e["mate"])], ego_log, e["step"], prefer)
        elif kind == "pair":
            pairs.append(_take(pending[int(e["mate"])], ego_log, e["step"], 0))
    return pairs


def in_phase(t: float | None, phase: Phase) -> bool:
    return t is not None and phase.start_s <= t < phase.end_s


def busiest_window(times: list[float], sizes: list[int], window: float = WINDOW_S) -> int:
    """Most bytes in any 1 s window: the report's own measure."""
    return max_window_bytes(list(times), list(sizes), window)


def lag_spread(
    events: list[dict[str, Any]], ego_log: list[dict[str, Any]], since: float = START_UP_S
) -> float | None:
    """Largest minus smallest lag from the radio model's delivery to ego-0's arrival, as
    the report measures it (v2x.emulator.run_checks.lag_spread: each sample paired with a
    delivery of the same sender and size), over the arrivals from `since` on: the run's
    first second is its start-up, slower through Zenoh. None when nothing was delivered."""
    deliveries: dict[str, list[tuple[float, int]]] = defaultdict(list)
    for e in events:
        if e.get("proc") == "channel" and e["event"] == "delivered":
            deliveries[str(e["sender"])].append((e["delivered"], e["bytes"]))
    samples = [
        Sample(e["t_arrival"], e["bytes"], str(e["sender"]))
        for e in ego_log
        if e["event"] in ("arrival", "rejected", "decode_error")
    ]
    return run_checks.lag_spread(deliveries, samples, since) if deliveries else None


def budget_timeline(events: list[dict[str, Any]]) -> dict[str, list[tuple[float, int, int]]]:
    """Per vehicle, its (time, budget, alive) changes."""
    timeline: dict[str, list[tuple[float, int, int]]] = defaultdict(list)
    for e in events:
        if e["event"] == "budget" and e.get("budget") is not None:
            timeline[str(e["vehicle"])].append((e["t"], e["budget"], e["alive"]))
    return {v: sorted(x) for v, x in timeline.items()}


def in_effect(changes: list[tuple[float, int, int]], start: float, end: float):
    """The (budget, alive) values in effect at some time in [start, end)."""
    values = [(b, a) for t, b, a in changes if start <= t < end]
    before = [(b, a) for t, b, a in changes if t < start]
    if before:
        values.append(before[-1])
    return values


def analyse(result: RunResult) -> dict[str, Any]:
    """The run's figures: per phase, the ego's view of it; and the bars' inputs."""
    from v2x.shaper import ShaperConfig

    scenario = result.scenario
    team = {str(v) for v in range(scenario.vehicles)}
    # The attacker's own credential (the insider's vehicle), and every vehicle of the key
    # store (the run's own and the insider's): neither is a fake.
    credentialed = {str(INSIDER)} if "insider" in scenario.models else set()
    certified = set() if scenario.insecure else {str(v) for v in key_store_vehicles(scenario)}
    log, events = result.ego_log, result.events
    kinds = classify_arrivals(log, credentialed)
    arrivals = [e for e in log if e["event"] == "arrival"]
    kind_of = {id(e): k for e, k in zip(arrivals, kinds)}
    scored_from = attribute_pairs(log)
    pair_events = [e for e in log if e["event"] == "pair"]
    pair_kinds = ["unattributed" if i is None else kind_of[id(log[i])] for i in scored_from]
    # A pair counts in the phase its packet arrived in (when that cannot be told, the phase
    # of its capture step).
    pair_times = [
        e["step"] / 10.0 if i is None else log[i]["t_arrival"]
        for e, i in zip(pair_events, scored_from)
    ]
    samples = [
        (e.get("t_arrival", e["t"]), e["bytes"])
        for e in log
        if e["event"] in ("arrival", "rejected", "decode_error")
    ]
    budgets = budget_timeline(events)
    phases = list(result.phases or schedule(scenario.duration_s))
    end = scenario.duration_s + result.report["run"].get("grace_s", 1.0) + 1.0
    phases[-1] = Phase(phases[-1].attack, phases[-1].start_s, end)
    per_phase = []
    for phase in phases:
        accepted = Counter(k for e, k in zip(arrivals, kinds) if in_phase(e["t_arrival"], phase))
        scored = Counter(k for t, k in zip(pair_times, pair_kinds) if in_phase(t, phase))
        rejected: dict[str, Counter[str]] = defaultdict(Counter)
        decode_errors: Counter[str] = Counter()
        for e in log:
            if e["event"] == "rejected" and in_phase(e["t_arrival"], phase):
                rejected[str(e["sender"])][e["reason"]] += 1
            elif e["event"] == "decode_error" and in_phase(e["t_arrival"], phase):
                decode_errors[str(e["sender"])] += 1
        # Names the ego saw join that are neither the team nor in the run's key store.
        joined = sorted(
            {
                str(e["vehicle"])
                for e in log
                if e["event"] == "join"
                and in_phase(e["t"], phase)
                and str(e["vehicle"]) not in team | certified
            },
            key=int,
        )
        # The baseline's latency leaves out the first second: start-up, not the steady run.
        since = START_UP_S if phase.attack == 0 else phase.start_s
        latencies = [
            1e3 * (e["t_arrival"] - e["capture"])
            for e, k in zip(arrivals, kinds)
            if k == "real"
            and in_phase(e["t_arrival"], phase)
            and e["t_arrival"] >= since
            and str(e["sender"]) in team
        ]
        values = [
            x for v in team for x in in_effect(budgets.get(v, []), phase.start_s, phase.end_s)
        ]
        window = [(t, b) for t, b in samples if in_phase(t, phase)]
        drops: Counter[str] = Counter()
        for e in events:
            if e.get("proc") == "channel" and e["event"] == "dropped" and in_phase(e["t"], phase):
                drops["team" if str(e["sender"]) in team else "others"] += 1
        per_phase.append(
            {
                "attack": phase.attack,
                "name": phase.name,
                "start_s": phase.start_s,
                "end_s": phase.end_s,
                "accepted": dict(accepted),
                "scored": dict(scored),
                "rejected": {s: dict(c) for s, c in sorted(rejected.items())},
                "decode_errors": dict(decode_errors),
                "fake_joined": joined,
                "alive_max": max((a for _, a in values), default=None),
                "budget_min": min((b for b, _ in values), default=None),
                "latency_p50_ms": float(np.median(latencies)) if latencies else None,
                "real_arrivals": len(latencies),
                "max_window_bps": 8 * busiest_window(*zip(*window)) / WINDOW_S if window else 0,
                "channel_queue_drops": dict(drops),
            }
        )
    # The cap at the ego: what the radio lets through in 1 s, as docs/emulator.md derives.
    shaper = ShaperConfig()
    spread = lag_spread(events, log)
    largest = max((e["bytes"] for e, k in zip(arrivals, kinds) if k == "real"), default=0)
    # The radio's own bound on any 1 s: the rate, the bucket's depth, and one packet (a
    # packet counts when its last frame leaves). At the ego, arrivals in 1 s come from
    # deliveries in 1 s + the spread of the channel-to-ego lag (docs/emulator.md, "The
    # report"): that is the cap of the bar, with the spread measured in the steady run.
    radio_bps = RATE_BPS * WINDOW_S + 8 * (shaper.depth_bytes + largest)
    allowance = spread if spread is not None else UNMEASURED_SPREAD_S
    cap_bps = RATE_BPS * (shaper.jitter_s + allowance) + radio_bps
    max_window = 8 * busiest_window(*zip(*samples)) / WINDOW_S if samples else 0.0
    report = result.report
    joined_report = [x["vehicle"] for x in report["membership"]["joined"]]
    vehicles_report = list(report["vehicles"])
    fake_joined_ego = sorted({n for p in per_phase for n in p["fake_joined"]}, key=int)
    alive_max = max((a for changes in budgets.values() for _, _, a in changes), default=None)
    errors = report["run"]["errors"]
    skipped = sum(report["ego"]["skipped_pairs"].values())
    return {
        "phases": per_phase,
        "accepted": dict(Counter(kinds)),
        "scored": dict(Counter(pair_kinds)),
        "forged_or_replayed_accepted": sum(k in ("forged", "replayed") for k in kinds),
        "forged_or_replayed_scored": sum(k in ("forged", "replayed") for k in pair_kinds),
        "credential_accepted": kinds.count("credential"),
        "credential_scored": pair_kinds.count("credential"),
        "fake_joined": {
            "at_the_ego": fake_joined_ego,
            # The report's team may include the key store's vehicles: the insider is one.
            "report_joined": [v for v in joined_report if v not in team | certified],
            "report_vehicles": [v for v in vehicles_report if v not in team | certified],
            "alive_max_at_the_vehicles": alive_max,
            "alive_allowed": len(team) + len(credentialed),
        },
        "throughput": {
            "max_window_bps": max_window,
            "report_max_window_bps": report["channel"]["max_window_throughput_bps"],
            "cap_bps": cap_bps,
            "radio_bound_bps": radio_bps,
            "rate_bps": RATE_BPS,
            "depth_bytes": shaper.depth_bytes,
            "largest_packet_bytes": largest,
            "lag_spread_s": spread,
        },
        "exit_status": result.status,
        "run_errors": [
            {"proc": e.get("proc"), "kind": e.get("kind"), "error": e.get("error")} for e in errors
        ],
        "security": report.get("security"),
        "membership_unknown": report["membership"].get("unknown"),
        "drops": report["drops"],
        "pairs": report["ego"]["pairs"],
        "skipped_pairs": skipped,
        "scored_share": report["ego"]["pairs"] / max(1, report["ego"]["pairs"] + skipped),
        "latency_p50_ms": report["latency_ms"]["p50"],
        "processes": report["processes"],
        "killed_at_s": result.killed_at,
        "processes_left_behind": result.left_behind,
    }


def bars(analysis: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
    """The four bars of a secured run (also evaluated on the others, to show them fail)."""
    fake = analysis["fake_joined"]
    # Fake names taken anywhere: by the ego, in the report, or counted by the vehicles.
    names = {*fake["at_the_ego"], *fake["report_joined"], *fake["report_vehicles"]}
    counted = max(0, (fake["alive_max_at_the_vehicles"] or 0) - fake["alive_allowed"])
    fakes = max(len(names), counted)
    throughput = analysis["throughput"]
    result = {
        "no_forged_or_replayed_scored": {
            "value": analysis["forged_or_replayed_scored"],
            "pass": analysis["forged_or_replayed_scored"] == 0,
        },
        "no_fake_vehicle_joined": {"value": fakes, "pass": fakes == 0},
        "throughput_within_cap": {
            "value": throughput["max_window_bps"],
            "cap": throughput["cap_bps"],
            "radio": throughput["radio_bound_bps"],
            "spread": throughput["lag_spread_s"],
            "pass": throughput["max_window_bps"] <= throughput["cap_bps"],
        },
    }
    if scenario.kill:
        named = [e for e in analysis["run_errors"] if e["proc"] == "channel"]
        result["killed_channel_named"] = {
            "value": analysis["exit_status"],
            "errors": named,
            "pass": analysis["exit_status"] != 0 and bool(named),
        }
    return result


def per_attack(analysis: dict[str, Any], attackers: list[Attacker]) -> dict[str, Any]:
    """For each attack and attacker model: what it sent and what got through."""
    out: dict[str, Any] = {}
    phases = {p["attack"]: p for p in analysis["phases"]}
    connected = [a for a in attackers if any(c.ok for c in a.connections)]
    for attack in sorted(set(phases) & set(range(1, 7))):
        phase = phases[attack]
        entry: dict[str, Any] = {}
        for attacker in attackers:
            sent = [s for s in attacker.sent.values() if s.attack == attack]
            row: dict[str, Any] = {
                "sent": sum(s.count for s in sent),
                "refused_by_acl_expected": sum(s.count for s in sent if s.expect == "acl"),
                "connected": any(c.ok for c in attacker.connections),
            }
            # Only one model per run can connect in these scenarios, so the phase's
            # figures are that model's; an unconnected one got nothing through.
            if row["connected"] and len(connected) == 1:
                got = phase["accepted"].get("forged", 0) + phase["accepted"].get("replayed", 0)
                scored = phase["scored"].get("forged", 0) + phase["scored"].get("replayed", 0)
                rejected: Counter[str] = Counter()
                for reasons in phase["rejected"].values():
                    rejected.update(reasons)
                row.update(
                    accepted=got,
                    scored=scored,
                    credential_accepted=phase["accepted"].get("credential", 0),
                    credential_scored=phase["scored"].get("credential", 0),
                    rejected=dict(rejected),
                    decode_errors=sum(phase["decode_errors"].values()),
                    fake_joined=phase["fake_joined"],
                    alive_max=phase["alive_max"],
                    budget_min=phase["budget_min"],
                    latency_p50_ms=phase["latency_p50_ms"],
                    channel_queue_drops=phase["channel_queue_drops"],
                )
                if attack == 4:  # what got through: fake names the ego or the vehicles took
                    allowed = analysis["fake_joined"]["alive_allowed"]
                    extra = max(0, (phase["alive_max"] or 0) - allowed)
                    row["got_through"] = max(len(phase["fake_joined"]), extra)
                else:
                    row["got_through"] = got
            else:
                row.update(accepted=0, scored=0, got_through=0, rejected={}, decode_errors=0)
            entry[attacker.model] = row
        out[str(attack)] = entry
    return out


def timeline(result: RunResult) -> dict[str, Any]:
    """The real vehicles' latency p50 per 0.5 s and their smallest budget, over the run."""
    team = {str(v) for v in range(result.scenario.vehicles)}
    credentialed = {str(INSIDER)} if "insider" in result.scenario.models else set()
    kinds = classify_arrivals(result.ego_log, credentialed)
    arrivals = [e for e in result.ego_log if e["event"] == "arrival"]
    bins: dict[int, list[float]] = defaultdict(list)
    for e, kind in zip(arrivals, kinds):
        if kind == "real" and str(e["sender"]) in team:
            bins[math.floor(e["t_arrival"] / 0.5)].append(1e3 * (e["t_arrival"] - e["capture"]))
    t = [0.5 * k + 0.25 for k in sorted(bins)]
    p50 = [float(np.median(bins[k])) for k in sorted(bins)]
    changes = budget_timeline(result.events)
    times = sorted({x[0] for v in team for x in changes.get(v, [])})
    budget = []
    for moment in times:
        current = [
            [b for s, b, _ in changes[v] if s <= moment][-1]
            for v in team
            if any(s <= moment for s, _, _ in changes.get(v, []))
        ]
        budget.append(min(current))
    if times:
        times.append(result.scenario.duration_s)
        budget.append(budget[-1])
    return {
        "duration_s": result.scenario.duration_s,
        "latency": (t, p50),
        "budget": (times, budget),
    }
