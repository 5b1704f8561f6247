"""Running one emulation of `bench.security`: a scenario, its attackers, its logs.

Each scenario is one `v2x emulate` in a process group of its own, with the attackers of
bench/attacks.py connected to its router; `run_scenario` returns its report, the ego's
log and the orchestrator's, and what the attackers sent.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from bench.attack_plan import FLOOD_SHARE, INSIDER, Phase, Target, kill_channel, kill_time, schedule
from bench.attacks import Attacker, Team

RATE_BPS = 7.2e6  # the emulator's default radio


SEED = 0


STARTUP_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class Scenario:
    name: str
    models: tuple[str, ...]  # attacker models, () for none
    insecure: bool
    vehicles: int
    duration_s: float
    kill: bool = False  # attack 7 at kill_time(duration)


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
