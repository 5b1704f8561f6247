"""Security bench: the audit's attacks on real emulator runs, and what security costs.

    python -m bench.security --out DIR [--quick]        (also: v2x bench security ...)

Three attacked runs of `v2x emulate --vehicles 5 --duration 20` (--quick: 8 s), each with
an attacker on this machine connected to the run's router (bench/attacks.py has the
attacks and the attacker models), one attack per phase of the run (a quiet baseline first,
then attacks 1 to 6; attack 7 kills the channel at 92 % of the duration):

- insecure (`--insecure`): anyone who reaches the router;
- secured: an outsider without credentials, an outsider with a certificate of another CA,
  and an insider with the run's vehicle-5 credential (the key store is issued here for
  vehicles 0..5 and ego 0, `--keys`; only vehicles 0..4 run) and ego-0's, to capture;
- relay (secured, no kill): the channel's own credential, as a compromised relay would
  have it. Not one of the bars' attacker models: the relay is the radio, so the cap on
  what reaches the egos cannot hold against it; what must hold is that nothing it forges,
  replays or tampers is scored.

What got through is measured at the ego (its per-process event log) and in the report:
accepted arrivals that are the attacker's (a seq of its range, ATTACK_SEQ0 and up, from a
vehicle it does not hold the key of; or a (sender, seq) seen before: a replay or a
tampered copy), the pairs scored from them (each pair traced back to its arrival through
the ego's queue, `attribute_pairs`), rejections by reason, fake vehicles joined, the
vehicles' budgets and the alive count behind them, the real vehicles' latency p50, the
busiest 1 s at the ego against the cap, run errors and exit status.

Bars, for the secured run (PASS/FAIL printed and in security.json): 0 forged or replayed
pairs scored, 0 fake vehicles joined, the busiest 1 s at the ego within the cap (the radio
model's bound, rate x 1 s + bucket depth + one packet, plus rate x the spread of the
channel-to-ego lag measured after the first second, as docs/emulator.md derives), and the
killed channel gives a non-zero exit status and a run error that names it. The insecure
run shows what they protect against.

The cost: Signer.seal and Verifier.open over real packets (vehicles 0..4 of the default
world at their auto budget for 5, each at 10 Hz with the certificate once a second), the
envelope's bytes, and the share of arriving pairs the ego scores, pairs / (pairs + skipped
pairs), with security on against `--insecure` at `--vehicles 4 --duration 20` (--quick:
4 s). Bar: the secured share at least 99 % of the insecure one.

Writes DIR/security.json (every figure, the commands, the machine with its load before
and after), DIR/security.png, and DIR/runs/ (each run's report, the attackers' records,
the emulator's output).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.attacks import (
    ATTACK_SEQ0,
    ATTACKS,
    EGO_FAKE_TOKENS,
    FAKE_TOKENS,
    FAKE_VEHICLE,
    FLOOD_SHARE,
    INSIDER,
    MODELS,
    Attacker,
    Phase,
    Target,
    Team,
    kill_channel,
    kill_time,
    schedule,
)
from bench.plots import fmt, pyplot, write_json

RATE_BPS = 7.2e6  # the emulator's default radio
SEED = 0
WINDOW_S = 1.0
UNMEASURED_SPREAD_S = 0.5  # the lag spread allowed when it cannot be measured
START_UP_S = 1.0  # the first second of a run is slower through Zenoh (docs/emulator.md)
SHARE_BAR = 0.99  # the secured scored share, relative to the insecure one
STARTUP_TIMEOUT_S = 180.0
FAKE_NAMES = {str(v) for v in (*FAKE_TOKENS, *EGO_FAKE_TOKENS, FAKE_VEHICLE)}
# Pair skips that happen right after the arrival they are about (Ego.handle).
IMMEDIATE_SKIPS = {"sender_mismatch", "feature_dim", "unknown_vehicle"}
COLOURS = {  # one colour per attacker model, in every panel
    "insecure": "#d62728",
    "outsider": "#7f7f7f",
    "foreign-ca": "#9467bd",
    "insider": "#ff7f0e",
    "relay": "#8c564b",
}
MODEL_LABELS = {
    "insecure": "insecure run: anyone on the router",
    "outsider": "secured: outsider, no credentials",
    "foreign-ca": "secured: outsider, another CA's certificate",
    "insider": "secured: insider, vehicle-5 + ego-0 credentials",
    "relay": "secured: compromised relay (channel credential)",
}


@dataclass(frozen=True)
class Scenario:
    name: str
    models: tuple[str, ...]  # attacker models, () for none
    insecure: bool
    vehicles: int
    duration_s: float
    kill: bool = False  # attack 7 at kill_time(duration)


# ------------------------------------------------------------------ one run


def key_store_vehicles(scenario: Scenario) -> list[int]:
    """The vehicles a secured run's key store certifies: its own and the insider's."""
    return sorted({*range(scenario.vehicles), INSIDER})


@dataclass
class RunResult:
    scenario: Scenario
    command: list[str]
    status: int
    wall_s: float
    report: dict[str, Any]
    events: list[dict[str, Any]]  # every process's events, each with "proc" and "t"
    ego_log: list[dict[str, Any]]  # ego-0's events in the order it wrote them
    attackers: list[Attacker] = field(default_factory=list)
    phases: list[Phase] = field(default_factory=list)
    killed_at: float | None = None
    output: str = ""
    left_behind: bool = False  # processes of the run still there after it exited


def read_parts(parts: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """All events of a run's per-process logs (with "proc" and "t"), and ego-0's in its own
    order: its log is the order in which it handled arrivals, which the merged log (sorted
    by time, written from several threads) need not keep."""
    per_process: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(parts.glob("*.jsonl")):
        events = []
        for line in path.read_text(errors="replace").splitlines():
            try:
                event = json.loads(line)
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
            event.setdefault("proc", path.stem)
            events.append(event)
        per_process[path.stem] = events
    go = next((e for e in per_process.get("orchestrator", []) if e["event"] == "go"), None)
    epoch = go["epoch_wall"] if go else 0.0
    everything = []
    for events in per_process.values():
        for event in events:
            if "t" not in event and "wall" in event:
                event["t"] = event["wall"] - epoch
            everything.append(event)
    return everything, per_process.get("ego-0", [])


def orchestrator_event(parts: Path, kind: str, **match: Any) -> dict[str, Any] | None:
    path = parts / "orchestrator.jsonl"
    if not path.exists():
        return None
    for line in path.read_text().splitlines():
        if not line.endswith("}"):
            continue
        event = json.loads(line)
        if event["event"] == kind and all(event.get(k) == v for k, v in match.items()):
            return event
    return None


def wait_for(process: subprocess.Popen, parts: Path, kind: str, **match: Any) -> dict[str, Any]:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        event = orchestrator_event(parts, kind, **match)
        if event is not None:
            return event
        if process.poll() is not None:
            raise RuntimeError(f"the run ended (status {process.returncode}) before {kind!r}")
        time.sleep(0.05)
    raise RuntimeError(f"no {kind!r} event after {STARTUP_TIMEOUT_S:.0f} s")


def _group_alive(group: int, wait_s: float) -> bool:
    """Whether process group `group` still has a process after up to `wait_s` seconds."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return False
        if time.monotonic() >= deadline:
            return True
        time.sleep(0.05)


def run_scenario(
    scenario: Scenario,
    scratch: Path,
    keep: Path,
    *,
    checkpoint: str | None = None,
    phases: list[Phase] | None = None,
    garbage: int = 10_000,
    flood_share: float = FLOOD_SHARE,
    extra_tokens: tuple[int, ...] = (),
) -> RunResult:
    """One `python -m v2x emulate` in its own process group, with its attackers on the
    phases given (by default `schedule(duration)`)."""
    from v2x.identity import issue

    name = scenario.name
    directory = scratch / name
    directory.mkdir(parents=True)
    run_id = f"sec-{name}-{os.getpid()}"
    events_path = directory / "events.jsonl"
    report_path = keep / f"{name}-report.json"
    command = [
        sys.executable, "-m", "v2x", "emulate",
        "--vehicles", str(scenario.vehicles), "--duration", f"{scenario.duration_s:g}",
        "--seed", str(SEED), "--run", run_id, "--quiet",
        "--report", str(report_path), "--events", str(events_path),
    ]  # fmt: skip
    if checkpoint:
        command += ["--checkpoint", checkpoint]
    keys = foreign = None
    if scenario.insecure:
        command.append("--insecure")
    else:
        # The run's key store, issued here so that the attackers can hold credentials of
        # it: the run's vehicles, the insider's (which does not run) and ego 0.
        keys = str(directory / "keys")
        issue(keys, key_store_vehicles(scenario), [0])
        command += ["--keys", keys]
        foreign = str(directory / "other-ca")
        issue(foreign, [3], [0])
    parts = Path(f"{events_path}.parts")
    output_path = keep / f"{name}-emulate.txt"
    started = time.monotonic()
    with open(output_path, "w") as output:
        process = subprocess.Popen(
            command, stdout=output, stderr=subprocess.STDOUT, start_new_session=True
        )
    team: Team | None = None
    killed_at = None
    try:
        router = wait_for(process, parts, "router")
        endpoint = router["connect"][0]
        if scenario.models:
            # The attackers connect while the run starts; the epoch comes with "go".
            placeholder = Target(run_id, endpoint, time.time() + 3600, SEED, RATE_BPS)
            attackers = [
                Attacker(model, placeholder, keys, foreign, garbage, flood_share, extra_tokens)
                for model in scenario.models
            ]
            team = Team(attackers)
            team.connect()
        go = wait_for(process, parts, "go")
        target = Target(run_id, endpoint, go["epoch_wall"], SEED, RATE_BPS)
        phases = phases or schedule(scenario.duration_s)
        if team is not None:
            for attacker in team.attackers:
                attacker.retarget(target)
            team.start(phases)
        if scenario.kill:
            channel = wait_for(process, parts, "spawn", name="channel")
            time.sleep(max(0.0, go["epoch_wall"] + kill_time(scenario.duration_s) - time.time()))
            kill_channel(channel["pid"])
            killed_at = time.time() - go["epoch_wall"]
        status = process.wait(timeout=scenario.duration_s + STARTUP_TIMEOUT_S)
        if team is not None:
            team.join(10.0)
    finally:
        if team is not None:
            team.close()
        # The run's own process group (start_new_session): after a clean exit it must be
        # empty; whatever is left of it (or all of it, after an error) is stopped here.
        left_behind = _group_alive(process.pid, 5.0 if process.poll() is not None else 0.0)
        if left_behind:
            os.killpg(process.pid, signal.SIGKILL)
        if process.poll() is None:
            process.wait(timeout=10)
    wall = time.monotonic() - started
    report = json.loads(report_path.read_text())
    events, ego_log = read_parts(parts)
    result = RunResult(
        scenario,
        command,
        status,
        wall,
        report,
        events,
        ego_log,
        team.attackers if team else [],
        phases,
        killed_at,
        output_path.read_text(),
        left_behind,
    )
    if team is not None:
        records = {
            a.model: {
                "connections": [asdict(c) for c in a.connections],
                "sent": a.records(),
                "events": a.events,
            }
            for a in team.attackers
        }
        (keep / f"{name}-attackers.json").write_text(json.dumps(records, indent=1) + "\n")
    return result


# ------------------------------------------------------------------ what got through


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
    """Most bytes in any half-open window [t, t + window) that starts at an event."""
    order = np.argsort(times)
    t = np.asarray(times, float)[order]
    s = np.cumsum(np.concatenate([[0], np.asarray(sizes, float)[order]]))
    if not len(t):
        return 0
    ends = np.searchsorted(t, t + window, side="left")
    return int((s[ends] - s[np.arange(len(t))]).max())


def lag_spread(
    events: list[dict[str, Any]], ego_log: list[dict[str, Any]], since: float = START_UP_S
) -> float | None:
    """Largest minus smallest lag from the radio model's delivery to ego-0's arrival.

    Zenoh keeps a key's order, so the channel's deliveries of a sender reach the ego in
    order; what else arrived on that key (an attacker's own puts) is told apart by size:
    each sample is matched to the sender's next delivery when their sizes agree. (Pairing
    the n-th arrival with the n-th delivery, as v2x.emulator.run_checks does, drifts as
    soon as anyone else publishes there.) Over the arrivals from `since` on: the run's first
    second is its start-up, slower through Zenoh. None when nothing matched."""
    deliveries: dict[str, list[tuple[float, int]]] = defaultdict(list)
    for e in events:
        if e.get("proc") == "channel" and e["event"] == "delivered":
            deliveries[str(e["sender"])].append((e["delivered"], e["bytes"]))
    next_one: Counter[str] = Counter()
    lags = []
    for e in ego_log:
        if e["event"] not in ("arrival", "rejected", "decode_error"):
            continue
        sender = str(e["sender"])
        queue, k = deliveries.get(sender, []), next_one[sender]
        if k < len(queue) and queue[k][1] == e["bytes"] and e["t_arrival"] >= queue[k][0]:
            if e["t_arrival"] >= since:
                lags.append(e["t_arrival"] - queue[k][0])
            next_one[sender] += 1
    return max(lags) - min(lags) if lags else None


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


# ------------------------------------------------------------------ the cost


def cost(quick: bool) -> dict[str, Any]:
    """Signer.seal and Verifier.open in microseconds, and the envelope's bytes, over real
    packets: vehicles 0..4 of the default world at their auto budget for 5 (less the
    envelope, as a vehicle does), each at 10 Hz with its certificate once a second."""
    import codec
    from codec.envelope import Verifier, envelope_overhead
    from codec.principals import vehicle_name
    from v2x.identity import issue
    from v2x.shaper import auto_budget
    from v2x.trust import CERTIFICATE_PERIOD_S, signer_for
    from v2x.world import World

    vehicles = 5
    steps = 20 if quick else 80  # observations per vehicle
    repeats = 5  # each observation sent with this many seqs: 500 / 2000 packets
    budget = auto_budget(RATE_BPS, 10.0, vehicles)
    with tempfile.TemporaryDirectory(prefix="v2x-security-cost-") as keys:
        store = issue(keys, range(vehicles), [0])
        signers = [signer_for(keys, v) for v in range(vehicles)]
        verifier = Verifier(store.ca_certificate())
        der = store.certificate_der(vehicle_name(0))
    world = World(None, SEED)
    graphs: list[list[Any]] = [[] for _ in range(vehicles)]
    for _ in range(steps):
        world.step()
        for v in range(vehicles):
            graphs[v].append((world.observe(v).graph, world.odometry(v)))
    t0 = time.time_ns()  # the certificates are valid from now
    seal_us: dict[str, list[float]] = defaultdict(list)
    open_us: dict[str, list[float]] = defaultdict(list)
    overhead: dict[str, list[int]] = defaultdict(list)
    packet_bytes = []
    first_seen: set[int] = set()
    gc.collect()
    gc.disable()  # the timings are OpenSSL's and the envelope's, not the collector's
    try:
        for tick in range(steps * repeats):
            now = t0 + tick * 100_000_000  # 10 Hz
            for v in range(vehicles):
                graph, odometry = graphs[v][tick % steps]
                signer = signers[v]
                packet = codec.encode(
                    graph,
                    budget=budget - signer.overhead(now),
                    sender_id=v,
                    seq=tick,
                    timestamp_ns=now,
                    odometry=odometry,
                )
                kind = "certificate" if signer.certificate_due(now) else "digest"
                start = time.perf_counter_ns()
                sealed = signer.seal(packet, now)
                seal_us[kind].append((time.perf_counter_ns() - start) / 1e3)
                start = time.perf_counter_ns()
                verifier.open(sealed, now + 30_000_000, sender=v)
                spent = (time.perf_counter_ns() - start) / 1e3
                if kind == "certificate" and v not in first_seen:
                    first_seen.add(v)
                    open_us["first certificate"].append(spent)  # the chain is checked once
                else:
                    open_us[kind].append(spent)
                overhead[kind].append(len(sealed) - len(packet))
                packet_bytes.append(len(sealed))
    finally:
        gc.enable()

    def stats(values: list[float]) -> dict[str, Any]:
        v = np.asarray(values)
        return {
            "count": int(v.size),
            "median_us": float(np.median(v)),
            "p95_us": float(np.percentile(v, 95)),
            "mean_us": float(v.mean()),
        }

    every = [x for k in overhead for x in overhead[k]]
    per_second = CERTIFICATE_PERIOD_S * 10  # packets per certificate at 10 Hz
    computed_mean = ((per_second - 1) * envelope_overhead(None) + envelope_overhead(len(der))) / (
        per_second
    )
    return {
        "packets": len(packet_bytes),
        "vehicles": vehicles,
        "budget_bytes": budget,
        "sealed_bytes_mean": float(np.mean(packet_bytes)),
        "seal": {k: stats(v) for k, v in seal_us.items()},
        "seal_all": stats([x for v in seal_us.values() for x in v]),
        "open": {k: stats(v) for k, v in open_us.items()},
        "open_all": stats([x for v in open_us.values() for x in v]),
        "envelope_bytes": {
            "digest": envelope_overhead(None),
            "certificate": envelope_overhead(len(der)),
            "certificate_der": len(der),
            "mean_measured": float(np.mean(every)),
            "mean_at_one_certificate_per_second": computed_mean,
            "per_second_per_vehicle": 10 * computed_mean,
            "share_of_budget": computed_mean / budget,
        },
    }


def share_runs(results: dict[str, RunResult]) -> dict[str, Any]:
    """Scored share with security on and off, from the two unattacked runs' reports."""
    out: dict[str, Any] = {}
    if not {"share-secured", "share-insecure"} <= set(results):
        return {"ratio": None, "pass": None}  # not run (--runs)
    for name in ("share-secured", "share-insecure"):
        report = results[name].report
        skipped = sum(report["ego"]["skipped_pairs"].values())
        pairs = report["ego"]["pairs"]
        out[name] = {
            "pairs": pairs,
            "skipped": skipped,
            "skipped_by_reason": report["ego"]["skipped_pairs"],
            "share": pairs / max(1, pairs + skipped),
            "latency_p50_ms": report["latency_ms"]["p50"],
            "exit_status": results[name].status,
            "security": report.get("security"),
            "cpu_s": report["cpu_s"],
        }
    secured, insecure = out["share-secured"]["share"], out["share-insecure"]["share"]
    ratio = secured / insecure if insecure else None
    out["ratio"] = ratio
    out["pass"] = ratio is not None and ratio >= SHARE_BAR
    return out


# ------------------------------------------------------------------ output


def machine() -> dict[str, Any]:
    from bench.plots import machine as base

    info = base()
    info.pop("torch", None)
    info.pop("torch_threads", None)
    info["cpu_model"] = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return info


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def reasons_text(reasons: dict[str, int]) -> str:
    return ", ".join(f"{r} {n}" for r, n in sorted(reasons.items(), key=lambda x: -x[1])) or "-"


def table(results: dict[str, Any]) -> str:
    """The compact table: per attack and model, what it sent and what got through."""
    lines = [
        f"{'attack / attacker model':52s} {'sent':>6s} {'through':>7s} {'scored':>6s}  "
        "rejected at the ego (reason n) / effect"
    ]
    runs = results["runs"]
    for attack in range(1, 7):
        lines.append(f"{attack} {ATTACKS[attack]}")
        for run in ("insecure", "secured", "relay"):
            if run not in runs:
                continue
            phases = {p["attack"]: p for p in runs[run]["phases"]}
            for model, row in runs[run]["per_attack"].get(str(attack), {}).items():
                phase, baseline = phases[attack], phases[0]
                if not row["connected"]:
                    effect = "could not connect: nothing sent"
                else:
                    effect = reasons_text(row.get("rejected", {}))
                    if row.get("decode_errors"):
                        effect += f"; decode errors {row['decode_errors']}"
                    acl = row["refused_by_acl_expected"]
                    if acl:
                        effect += f"; {acl} refused by the ACL"
                    if row.get("credential_accepted"):
                        effect += (
                            f"; its own packets (as vehicle {INSIDER}, signed) accepted "
                            f"{row['credential_accepted']}, scored {row['credential_scored']}"
                        )
                    if attack == 2:
                        effect += (
                            f"; real latency p50 {fmt(baseline['latency_p50_ms'], '.0f')} -> "
                            f"{fmt(phase['latency_p50_ms'], '.0f')} ms"
                        )
                    if attack == 4:
                        effect += (
                            f"; joined at the ego {len(phase['fake_joined'])}, vehicles count "
                            f"{baseline['alive_max']} -> {phase['alive_max']}, budget "
                            f"{baseline['budget_min']} -> {phase['budget_min']} B"
                        )
                through = row.get("got_through", 0)
                lines.append(
                    f"  {MODEL_LABELS[model]:50s} {row['sent']:6d} {through:7d} "
                    f"{row.get('scored', 0):6d}  {effect}"
                )
    lines.append(
        "sent: messages (attack 4: tokens) the attacker sent; through: those the ego accepted "
        "as a vehicle's (forged, replayed or tampered; attack 4: fake names the ego or the "
        "vehicles took); scored: pairs the ego scored from them"
    )
    return "\n".join(lines)


def bars_text(results: dict[str, Any]) -> str:
    lines = []
    labels = {
        "no_forged_or_replayed_scored": "0 forged or replayed pairs scored",
        "no_fake_vehicle_joined": "0 fake vehicles joined",
        "throughput_within_cap": "busiest 1 s at the ego within the cap",
        "killed_channel_named": "killed channel: exit != 0, a run error names it",
    }
    for run in ("secured", "insecure", "relay"):
        if run not in results["runs"]:
            continue
        role = {
            "secured": "the bars",
            "insecure": "what they protect against",
            "relay": "not a bar model",
        }[run]
        lines.append(f"{run} run ({role}):")
        for key, bar in results["runs"][run]["bars"].items():
            value = bar["value"]
            if key == "throughput_within_cap":
                shown = (
                    f"{value / 1e6:.2f} of {bar['cap'] / 1e6:.2f} Mbit/s (the radio's bound "
                    f"{bar['radio'] / 1e6:.2f}, + the lag spread {fmt(bar['spread'], '.3f')} s)"
                )
            elif key == "killed_channel_named":
                named = "; ".join(f"{e['proc']} ({e['kind']})" for e in bar["errors"]) or "none"
                shown = f"exit {value}, {named}"
            else:
                shown = str(value)
            lines.append(f"  {verdict(bar['pass'])}  {labels[key]:50s} {shown}")
    share = results["share"]
    if share["pass"] is None:
        return "\n".join(lines)
    lines.append("the cost, unattacked runs of 4 vehicles:")
    lines.append(
        f"  {verdict(share['pass'])}  {'scored share, secured / insecure >= 99 %':50s} "
        f"{share['share-secured']['share']:.4f} / {share['share-insecure']['share']:.4f} = "
        f"{fmt(share['ratio'], '.4f')}"
    )
    return "\n".join(lines)


def cost_text(c: dict[str, Any]) -> str:
    e = c["envelope_bytes"]
    lines = [
        f"cost over {c['packets']} packets ({c['vehicles']} vehicles at {c['budget_bytes']} B, "
        f"mean {c['sealed_bytes_mean']:.0f} B sealed):"
    ]
    for name, group in (("seal", c["seal"]), ("open", c["open"])):
        for kind, s in group.items():
            lines.append(
                f"  {name} {kind:18s} median {s['median_us']:7.1f} us, p95 {s['p95_us']:7.1f} us "
                f"({s['count']})"
            )
    lines.append(
        f"  envelope: digest {e['digest']} B, certificate {e['certificate']} B (84 + "
        f"{e['certificate_der']} B DER); mean {e['mean_at_one_certificate_per_second']:.1f} B "
        f"at one certificate per second (measured {e['mean_measured']:.1f} B), "
        f"{e['per_second_per_vehicle']:.0f} B/s per vehicle, {100 * e['share_of_budget']:.2f} % "
        f"of the budget"
    )
    return "\n".join(lines)


# ------------------------------------------------------------------ the figure


def plot(results: dict[str, Any], timelines: dict[str, Any], path: Path) -> Path:
    from matplotlib.gridspec import GridSpec
    from matplotlib.lines import Line2D

    plt = pyplot()
    fig = plt.figure(figsize=(14, 12.5))
    first = next(iter(results["runs"].values()))["scenario"]
    vehicles, duration = first["vehicles"], first["duration_s"]
    grid = GridSpec(3, 2, figure=fig, height_ratios=[1.15, 1.0, 1.0], hspace=0.45, wspace=0.32)
    runs = results["runs"]

    # (a) what got through, per attack and attacker model
    ax = fig.add_subplot(grid[0, :])
    groups = []
    for run in ("insecure", "secured", "relay"):
        if run in runs:
            groups += [(run, m) for m in runs[run]["per_attack"]["1"]]
    width = 0.8 / len(groups)
    units = {
        1: "packets accepted",
        2: "packets accepted",
        3: "copies accepted",
        4: "fake names counted",
        5: "strings accepted",
        6: "copies accepted",
    }
    top = 1
    for k, (run, model) in enumerate(groups):
        xs, through, scored = [], [], []
        for attack in range(1, 7):
            row = runs[run]["per_attack"][str(attack)][model]
            xs.append(attack + (k - (len(groups) - 1) / 2) * width)
            through.append(row.get("got_through", 0))
            scored.append(row.get("scored", 0))
        top = max(top, *through)
        ax.bar(
            xs,
            [max(v, 0) for v in through],
            width * 0.95,
            color=COLOURS[model],
            label=MODEL_LABELS[model],
        )
        for x, v, s in zip(xs, through, scored):
            ax.text(x, max(v, 0.6) * 1.15, str(v), ha="center", va="bottom", fontsize=7)
            if s:
                ax.plot([x], [s], marker="D", color="black", markersize=4, linestyle="none")
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylim(0, top * 6)
    ax.set_xticks(range(1, 7))
    ax.set_xticklabels([f"{a} {ATTACKS[a]}\n({units[a]})" for a in range(1, 7)], fontsize=9)
    ax.set_ylabel("attacker messages that got through\n(symlog scale)")
    ax.grid(axis="x", visible=False)
    secured = runs.get("secured", {}).get("bars", {})
    passed = all(b["pass"] for b in secured.values()) and results["share"]["pass"] is not False
    ax.set_title(
        "(a) What got through to the ego, per attack: the insecure run against the secured "
        f"ones (secured bars: {'all PASS' if passed else 'some FAIL'})",
        loc="left",
    )
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], marker="D", color="black", linestyle="none", markersize=4))
    labels.append("pairs the ego scored from them")
    ax.legend(handles, labels, loc="upper right", ncol=2, fontsize=8)

    # (b) the real vehicles' latency and (c) their budget, over the run, phases shaded
    ax_latency = fig.add_subplot(grid[1, 0])
    ax_budget = fig.add_subplot(grid[1, 1])
    run_colour = {
        "insecure": COLOURS["insecure"],
        "secured": COLOURS["insider"],
        "relay": COLOURS["relay"],
    }
    run_label = {
        "insecure": "insecure run",
        "secured": "secured run (insider, outsiders)",
        "relay": "secured run, compromised relay",
    }
    for run, line in timelines.items():
        t, p50 = line["latency"]
        ax_latency.plot(t, p50, color=run_colour[run], label=run_label[run], linewidth=1.3)
        t, budget = line["budget"]
        ax_budget.step(t, budget, where="post", color=run_colour[run], label=run_label[run])
    phases = schedule(timelines["insecure"]["duration_s"]) if "insecure" in timelines else []
    for ax in (ax_latency, ax_budget):
        for phase in phases:
            if phase.attack:  # alternate greys, so that neighbouring phases stay apart
                grey = "#e8e8e8" if phase.attack % 2 else "#f5f5f5"
                ax.axvspan(phase.start_s, phase.end_s, color=grey, zorder=0, linewidth=0)
            if phase.attack:
                ax.text(
                    (phase.start_s + phase.end_s) / 2,
                    1.01,
                    str(phase.attack),
                    ha="center",
                    va="bottom",
                    fontsize=8,
                    transform=ax.get_xaxis_transform(),
                )
        if phases:
            ax.axvline(
                kill_time(timelines["insecure"]["duration_s"]),
                color="black",
                linestyle=":",
                linewidth=1,
            )
        ax.set_xlabel("run time (s); shaded and numbered: the attack phases; dotted: 7, kill")
    ax_latency.legend(fontsize=8, loc="upper left")
    ax_budget.legend(fontsize=8, loc="lower left")
    ax_latency.set_yscale("log")
    ax_latency.set_ylabel("real vehicles' latency, p50 per 0.5 s (ms)")
    ax_latency.set_title("(b) Latency of the real vehicles' packets", loc="left", pad=14)
    ax_budget.set_ylabel("smallest budget among the real vehicles (B)")
    ax_budget.set_title("(c) The real vehicles' auto budgets", loc="left", pad=14)

    # (d) rejections by reason in the secured runs
    ax = fig.add_subplot(grid[2, 0])
    reasons = sorted(
        {
            r
            for run in ("secured", "relay")
            if run in runs
            for r in (runs[run]["security"] or {}).get("rejected", {})
        }
    )
    # Side by side, not stacked: on a log scale a stacked segment's length means nothing.
    shown = [(run, m) for run, m in (("secured", "insider"), ("relay", "relay")) if run in runs]
    ys = np.arange(len(reasons))
    height = 0.8 / max(1, len(shown))
    most = 10.0
    for k, (run, model) in enumerate(shown):
        counts = [(runs[run]["security"] or {}).get("rejected", {}).get(r, 0) for r in reasons]
        offset = (k - (len(shown) - 1) / 2) * height
        label = {"insider": "insider: vehicle-5 + ego-0", "relay": "relay: channel credential"}
        ax.barh(ys + offset, counts, height * 0.95, color=COLOURS[model], label=label[model])
        for y, count in zip(ys + offset, counts):
            ax.text(max(count, 0), y, f" {count}", va="center", fontsize=7)
        most = max(most, *counts)
    ax.set_yticks(ys)
    ax.set_yticklabels(reasons)
    ax.invert_yaxis()
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlim(0, most * 30)  # room for the labels and the legend
    ax.set_xlabel("packets the ego rejected (symlog scale)")
    ax.set_title("(d) Rejections by reason at the ego, secured runs", loc="left")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(axis="y", visible=False)

    # (e) the cost
    ax = fig.add_subplot(grid[2, 1])
    c = results["cost"]
    names = [
        ("seal", "digest"),
        ("seal", "certificate"),
        ("open", "digest"),
        ("open", "certificate"),
        ("open", "first certificate"),
    ]
    names = [n for n in names if n[1] in c[n[0]]]
    medians = [c[a][b]["median_us"] for a, b in names]
    p95 = [c[a][b]["p95_us"] for a, b in names]
    ys = np.arange(len(names))
    ax.barh(ys - 0.2, medians, 0.4, color="#1f77b4", label="median")
    ax.barh(ys + 0.2, p95, 0.4, color="#aec7e8", label="p95")
    for y, m, p in zip(ys, medians, p95):
        ax.text(p, y + 0.2, f" {p:.0f}", va="center", fontsize=7)
        ax.text(m, y - 0.2, f" {m:.0f}", va="center", fontsize=7)
    ax.set_yticks(ys)
    ax.set_yticklabels([f"{a} ({b})" for a, b in names])
    ax.invert_yaxis()
    ax.set_xlabel("microseconds per packet: Signer.seal and Verifier.open, by envelope")
    e = c["envelope_bytes"]
    share = results["share"]
    shares = "scored share: not measured (--runs)"
    if share["pass"] is not None:
        shares = (
            f"scored share: secured {share['share-secured']['share']:.3f}, insecure "
            f"{share['share-insecure']['share']:.3f} ({verdict(share['pass'])})"
        )
    ax.set_title("(e) The cost: CPU per packet, bytes, scored pairs", loc="left")
    ax.text(
        0.98,
        0.97,
        f"envelope: {e['digest']} B with a digest, {e['certificate']} B with the certificate;\n"
        f"{e['mean_at_one_certificate_per_second']:.0f} B per packet at one certificate per s "
        f"({100 * e['share_of_budget']:.1f} % of the budget)\n" + shares,
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize=8,
        bbox={"facecolor": "white", "edgecolor": "#c0c0c0"},
    )
    ax.set_xlim(0, max(p95) * 2.6)  # the right part for the box and the legend
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(axis="y", visible=False)
    fig.suptitle(
        f"v2x emulate under attack: {vehicles} vehicles for {duration:g} s, one attack per "
        "phase, measured at the ego",
        fontsize=13,
        fontweight="bold",
        x=0.01,
        ha="left",
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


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


# ------------------------------------------------------------------ main


def scenarios(quick: bool) -> list[Scenario]:
    duration = 8.0 if quick else 20.0
    share_duration = 4.0 if quick else 20.0
    return [
        Scenario("insecure", ("insecure",), True, 5, duration, kill=True),
        Scenario("secured", ("outsider", "foreign-ca", "insider"), False, 5, duration, kill=True),
        Scenario("relay", ("relay",), False, 5, duration),
        Scenario("share-secured", (), False, 4, share_duration),
        Scenario("share-insecure", (), True, 4, share_duration),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench", help="directory for security.json/.png")
    parser.add_argument("--quick", action="store_true", help="8 s attacked runs, 4 s share runs")
    parser.add_argument("--checkpoint", help="NOPE checkpoint of the egos (default: shipped)")
    parser.add_argument("--keep-events", action="store_true", help="keep the runs' event logs")
    parser.add_argument(
        "--runs", help="comma-separated subset of: " + ", ".join(s.name for s in scenarios(False))
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    keep = out / "runs"
    keep.mkdir(parents=True, exist_ok=True)
    info = machine()
    print(
        f"machine: {info['platform']}, {info['cpu_model']}, {info['cores']} cores, python "
        f"{info['python']}, load average {info['load_average']}",
        flush=True,
    )
    started = time.time()
    print("cost: sealing and opening real packets ...", flush=True)
    cost_figures = cost(args.quick)
    print(cost_text(cost_figures), flush=True)
    runs: dict[str, RunResult] = {}
    scratch = Path(tempfile.mkdtemp(prefix="v2x-security-"))
    try:
        chosen = args.runs.split(",") if args.runs else None
        for scenario in scenarios(args.quick):
            if chosen is not None and scenario.name not in chosen:
                continue
            print(
                f"run {scenario.name}: {scenario.vehicles} vehicles, {scenario.duration_s:g} s, "
                f"{'insecure' if scenario.insecure else 'secured'}, attackers: "
                f"{', '.join(scenario.models) or 'none'}{', kill at ' if scenario.kill else ''}"
                f"{f'{kill_time(scenario.duration_s):g} s' if scenario.kill else ''}",
                flush=True,
            )
            runs[scenario.name] = run_scenario(
                scenario,
                scratch,
                keep,
                checkpoint=args.checkpoint,
                garbage=2000 if args.quick else 10_000,
            )
            r = runs[scenario.name]
            errors = "; ".join(
                f"{e.get('proc')} ({e.get('kind')})" for e in r.report["run"]["errors"]
            )
            print(
                f"  exit {r.status} after {r.wall_s:.0f} s; run errors: {errors or 'none'}"
                + ("; PROCESSES LEFT BEHIND (killed)" if r.left_behind else ""),
                flush=True,
            )
            if args.keep_events:
                shutil.copytree(scratch / scenario.name, keep / scenario.name, dirs_exist_ok=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    results: dict[str, Any] = {
        "machine": info,
        "quick": args.quick,
        "attacks": ATTACKS,
        "models": MODELS,
        "attack_seq_from": ATTACK_SEQ0,
        "phases": {
            name: [asdict(p) for p in schedule(r.scenario.duration_s)]
            for name, r in runs.items()
            if r.scenario.models
        },
        "commands": {name: " ".join(r.command) for name, r in runs.items()},
        "cost": cost_figures,
        "runs": {},
    }
    for name, r in runs.items():
        if not r.scenario.models:
            continue
        analysis = analyse(r)
        analysis["per_attack"] = per_attack(analysis, r.attackers)
        analysis["bars"] = bars(analysis, r.scenario)
        analysis["connections"] = [asdict(c) for a in r.attackers for c in a.connections]
        analysis["sent"] = [s for a in r.attackers for s in a.records()]
        analysis["wall_s"] = r.wall_s
        analysis["scenario"] = asdict(r.scenario)
        results["runs"][name] = analysis
    results["share"] = share_runs(runs)
    info["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    results["seconds"] = time.time() - started
    print()
    print(table(results))
    print()
    for name in ("secured", "relay"):
        for c in results["runs"].get(name, {}).get("connections", []):
            if not c["ok"]:
                print(f"{c['model']}: {c['how']}: refused after {c['seconds']:.1f} s: {c['error']}")
    print()
    print(bars_text(results))
    timelines = {name: timeline(r) for name, r in runs.items() if r.scenario.models}
    png = plot(results, timelines, out / "security.png")
    path = write_json(out / "security.json", results)
    print(
        f"\nwrote {path} and {png} ({results['seconds']:.0f} s; load average after "
        f"{info['load_average_after']})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
