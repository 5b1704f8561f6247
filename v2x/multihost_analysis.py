"""What a multi-host lab run (v2x.multihost) shows: per host, its processes' figures
from their event logs; the intruder's attempts with the router's log of them; and
problems(), what a healthy secured run would not show.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from v2x.multihost import HostSpec
from v2x.multihost_intruder import _ANSI, INTRUDER_TOKEN, INTRUDER_VEHICLE


def load_events(path: Path) -> list[dict[str, Any]]:
    """A host's merged event log (`--events`); [] when it is missing."""
    if not path.exists():
        return []
    events = []
    for line in path.read_text(errors="replace").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            events.append(json.loads(line))
    return events


def percentiles_ms(seconds: Sequence[float]) -> dict[str, float | None]:
    import numpy as np

    if not seconds:
        return {"p50": None, "p95": None, "p99": None, "max": None, "count": 0}
    v = np.asarray(seconds) * 1e3
    p50, p95, p99 = np.percentile(v, [50, 95, 99])
    return {"p50": float(p50), "p95": float(p95), "p99": float(p99), "max": float(v.max()),
            "count": int(v.size)}  # fmt: skip


def analyse(work: Path, info: dict[str, Any]) -> dict[str, Any]:
    """The run's figures from the hosts' reports and event logs (the events, rather than
    each host's report, say which vehicle every packet came from on every host)."""
    host_of = {  # vehicle -> the host it ran on
        str(v): name for name, h in info["hosts"].items() for v in HostSpec(**_spec(h)).vehicle_ids
    }
    run_vehicles = set(host_of)
    sent: Counter[str] = Counter()
    offered: Counter[str] = Counter()
    delivered: Counter[str] = Counter()
    dropped: Counter[str] = Counter()
    verified: Counter[str] = Counter()  # an ego's arrivals: every check passed
    rejected: Counter[str] = Counter()  # sender -> refused by the ego's checks
    rejected_reasons: Counter[str] = Counter()
    decode_errors: Counter[str] = Counter()
    pairs: Counter[str] = Counter()  # mate -> scored pairs
    latency: dict[str, list[float]] = defaultdict(list)  # sender -> capture to arrival, s
    joined: set[str] = set()
    ego_stop: dict[str, Any] = {}
    hosts_out: dict[str, Any] = {}
    for name, host in info["hosts"].items():
        directory = work / name
        events = load_events(directory / "events.jsonl")
        report = None
        if (directory / "report.json").exists():
            with contextlib.suppress(json.JSONDecodeError):
                report = json.loads((directory / "report.json").read_text())
        go = next((e for e in events if e.get("event") == "go"), None)
        errors = (report or {}).get("run", {}).get("errors", [])
        lateness: list[float] = []
        for e in events:
            kind = e.get("event")
            if kind == "sent":
                sent[str(e["vehicle"])] += 1
                lateness.append(e["lateness_s"])
            elif e.get("proc") == "channel" and kind in ("offered", "delivered", "dropped"):
                {"offered": offered, "delivered": delivered, "dropped": dropped}[kind][
                    str(e["sender"])
                ] += 1
            elif kind == "arrival":
                verified[str(e["sender"])] += 1
                latency[str(e["sender"])].append(e["t_arrival"] - e["capture"])
            elif kind == "rejected" and e.get("proc", "").startswith("ego"):
                rejected[str(e["sender"])] += 1
                rejected_reasons[e.get("reason", "?")] += 1
            elif kind == "decode_error":
                decode_errors[str(e.get("sender"))] += 1
            elif kind == "pair":
                pairs[str(e["mate"])] += 1
            elif kind == "join":
                joined.add(str(e["vehicle"]))
            elif kind == "ego_stop":
                ego_stop = e
        hosts_out[name] = {
            **host,
            "exit": info.get("exit", {}).get(name),
            # The orchestrator's "go" comes when all its processes are ready: before the
            # epoch (a negative run time) unless the host was late for the start.
            "ready_before_epoch_s": None if go is None else -go["t"],
            "run_errors": errors,
            "security": (report or {}).get("security"),
            # Names that are not the run's vehicles, seen on a key or a token (its report).
            "unknown_names": (report or {}).get("membership", {}).get("unknown", {}),
            "cpu_s": (report or {}).get("cpu_s"),
            "vehicle_lateness_ms": percentiles_ms(lateness) if lateness else None,
            "report": str(directory / "report.json") if report is not None else None,
        }
    vehicles = {}
    for v in sorted(run_vehicles, key=int):
        vehicles[v] = {
            "host": host_of[v],
            "sent": sent[v],
            "offered": offered[v],
            "delivered": delivered[v],
            "dropped": dropped[v],
            "received": verified[v] + rejected[v] + decode_errors[v],  # at the ego
            "verified": verified[v],
            "rejected": rejected[v],
            "pairs": pairs[v],
            "latency_ms": percentiles_ms(latency[v]),
        }
    for name, host in hosts_out.items():
        mine = [v for v in vehicles if vehicles[v]["host"] == name]
        if mine:
            for key in (
                "sent",
                "offered",
                "delivered",
                "received",
                "verified",
                "rejected",
                "pairs",
            ):
                host[key] = sum(vehicles[v][key] for v in mine)
            host["latency_ms"] = percentiles_ms([x for v in mine for x in latency[v]])
    ego_host = next(n for n, h in info["hosts"].items() if h["spec"]["egos"])
    security = hosts_out[ego_host]["security"]
    if security is None and ego_stop:  # a report without its security section (yet)
        security = {
            "mode": "secure",
            "verified": ego_stop.get("verified"),
            "rejected": ego_stop.get("rejected", {}),
            "rejected_total": sum((ego_stop.get("rejected") or {}).values()),
            "source": "ego_stop",
        }
    strangers = lambda counter: {k: n for k, n in counter.items() if k not in run_vehicles}  # noqa: E731
    intruder = None
    intruder_path = work / "intruder" / "intruder.json"
    if intruder_path.exists():
        intruder = json.loads(intruder_path.read_text())
    elif info["config"].get("intruder"):
        intruder = {"error": "the intruder wrote no result", "attempts": []}
    if intruder is not None:
        intruder["exit"] = info.get("exit", {}).get("intruder")
        # What reached the run from outside it, seen by the run's own processes.
        intruder["at_the_run"] = {
            "offered_by_strangers": strangers(offered),  # tx/<not the run's> at the channel
            "verified_from_strangers": strangers(verified),
            "rejected_at_the_ego": dict(rejected),
            "decode_errors_at_the_ego": dict(decode_errors),
            "joined_strangers": sorted(joined - run_vehicles - {"channel"}),
            "unknown_in_reports": {
                name: h["unknown_names"] for name, h in hosts_out.items() if h["unknown_names"]
            },
            # rx/0 injected past the channel would make ego 0 get more of vehicle 0 than
            # the channel delivered.
            "own_beyond_delivered": max(0, verified["0"] - delivered["0"]),
        }
    return {
        "run": info["run"],
        "epoch": info.get("epoch"),
        "config": info["config"],
        "extra": info.get("extra", []),
        "commands": info.get("commands", {}),
        "namespaces": info.get("namespaces", {}),
        "addresses": info.get("addresses", {}),
        "wall_s": info.get("wall_s"),
        "router": {
            "exit": info.get("exit", {}).get("router"),
            "log": info.get("router_log"),
            **router_evidence(
                Path(info["router_log"]) if info["config"].get("router_log") else None, intruder
            ),
        },  # fmt: skip
        "hosts": hosts_out,
        "vehicles": vehicles,
        "ego": {
            "host": ego_host,
            "security": security,
            "pairs": sum(pairs.values()),
            "pairs_by_host": dict(_by_host(pairs, host_of)),
            "joined": sorted(joined, key=lambda x: (not x.isdigit(), x)),
            "decode_errors": sum(decode_errors.values()),
            "rejected_reasons": dict(rejected_reasons),
            "latency_ms": percentiles_ms([x for s in latency.values() for x in s]),
        },
        "intruder": intruder,
        # Every packet's capture to arrival at the ego, by the host of its vehicle.
        "latency_samples_ms": {
            name: [
                round(1e3 * x, 2)
                for v in sorted(latency)
                if host_of.get(v) == name
                for x in latency[v]
            ]
            for name in hosts_out
            if info["hosts"][name]["spec"]["vehicles"]
        },  # fmt: skip
    }


_ACL = re.compile(r"^(\S+) on .*?CertCommonName\(([^)]*)\).* is (unauthorized|authorized) to (.+)$")


def router_evidence(log: Path | None, intruder: dict[str, Any] | None) -> dict[str, Any]:
    """From the router's Zenoh log (when it was on): its TLS and TCP link failures, each
    with how often, and its access control's decisions on what the intruder's opened
    session attacked (told apart by that session's Zenoh id, since the run's own vehicle
    holds a certificate of the same name): "denied" when every decision refused it."""
    if log is None or not log.exists():
        return {}
    attacks: dict[str, tuple[str, ...]] = {}  # attack -> the ACL's message names for it
    zids = set()
    for a in (intruder or {}).get("attempts", []):
        if a.get("zid"):
            zids.add(a["zid"])
            for key in a.get("put_keys", []):
                attacks[f"put {key}"] = (f"Put (ingress) on {key}",)
            if a.get("token"):
                attacks[f"liveliness token {a['token']}"] = (
                    f"Liveliness Token (ingress) on {a['token']}",
                    f"Declare/Undeclare Liveliness Token (ingress) on {a['token']}",
                )
            if a.get("subscribed"):
                attacks[f"subscribe {a['subscribed']}"] = (
                    f"Declare Subscriber (ingress) on {a['subscribed']}",
                )
    windows = [
        (a["wall_start"], a["wall_end"], a["name"])
        for a in (intruder or {}).get("attempts", [])
        if "wall_start" in a
    ]
    # Each failed link, with who was trying then: an intruder's attempt, or none.
    link_failures: dict[str, Counter[str]] = defaultdict(Counter)
    decisions: dict[str, set[str]] = defaultdict(set)
    lines = 0
    for line in _ANSI.sub("", log.read_text(errors="replace")).splitlines():
        lines += 1
        if " WARN " in line and "zenoh_link_" in line:
            when = _wall(line.split(" ", 1)[0])
            during = next((n for lo, hi, n in windows if when and lo <= when <= hi), "none")
            link_failures[during][line.split(": ", 1)[-1].split(". Hint:")[0]] += 1
            continue
        _, found, decision = line.partition("access_control: ")
        match = _ACL.match(decision.removeprefix("Using cached result: ")) if found else None
        if match and match.group(1) in zids:
            for attack, messages in attacks.items():
                if match.group(4) in messages:
                    decisions[attack].add(match.group(3))
    verdicts = {
        attack: "denied" if decisions[attack] == {"unauthorized"}
        else "allowed" if "authorized" in decisions[attack]
        else "no decision logged"
        for attack in attacks
    }  # fmt: skip
    return {
        "log_lines": lines,
        # attempt (or "none": no intruder attempt was under way) -> {message: count}
        "link_failures": {k: dict(v) for k, v in link_failures.items()},
        "acl_on_intruder": verdicts,
    }


def _wall(stamp: str) -> float | None:
    """A Zenoh log line's UTC timestamp (2026-12-18T02:09:14.452233Z) as Unix seconds."""
    import datetime

    try:
        return datetime.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
    except ValueError:
        return None


def _by_host(counter: Counter[str], host_of: dict[str, str]) -> Counter[str]:
    out: Counter[str] = Counter()
    for key, n in counter.items():
        out[host_of.get(key, f"not the run's ({key})")] += n
    return out


def _spec(host: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in host["spec"].items() if k != "role"}


def problems(result: dict[str, Any]) -> list[str]:
    """Everything a healthy secured multi-host run with a refused intruder would not show."""
    found = []
    for name, host in result["hosts"].items():
        if host["exit"] != 0:
            found.append(f"{name} exited with status {host['exit']}")
        ahead = host["ready_before_epoch_s"]
        if ahead is None or ahead <= 0:
            found.append(f"{name} was not ready before the epoch (ahead by {ahead} s)")
        if host["run_errors"]:
            found.append(f"{name} reports run errors: {host['run_errors']}")
    if result["router"]["exit"] not in (0, None):
        found.append(f"the router exited with status {result['router']['exit']}")
    pairs_by_host = result["ego"]["pairs_by_host"]
    for name, host in result["hosts"].items():
        if host["spec"]["vehicles"] and not pairs_by_host.get(name):
            found.append(f"the ego scored no pair with a vehicle of {name}")
    security = result["ego"]["security"] or {}
    if not security.get("verified"):
        found.append(f"the ego verified no packet ({security})")
    rejected = security.get("rejected")
    total = sum(rejected.values()) if isinstance(rejected, dict) else rejected
    if total or result["ego"]["decode_errors"]:
        found.append(f"the ego rejected {total} and could not decode "
                     f"{result['ego']['decode_errors']} packets")  # fmt: skip
    for v, f in result["vehicles"].items():
        if not f["sent"]:
            found.append(f"vehicle {v} sent nothing")
        for key in ("offered", "delivered", "verified"):
            if f[key] != f["sent"]:
                found.append(f"vehicle {v}: sent {f['sent']} but {key} {f[key]}")
    intruder = result["intruder"]
    if intruder is not None:
        if intruder.get("error") or intruder.get("exit") != 0:
            found.append(
                f"the intruder failed: {intruder.get('error')} (exit {intruder.get('exit')})"
            )
        failures = result["router"].get("link_failures")
        for attempt in intruder.get("attempts", []):
            if attempt["expect"] != attempt["outcome"]:
                found.append(f"intruder {attempt['name']}: {attempt['outcome']}")
            if attempt["outcome"] == "refused" and failures is not None:
                # Refused by the router, not lost on the way: it logged the failed link.
                if not failures.get(attempt["name"]):
                    found.append(f"intruder {attempt['name']}: the router logged no failure")
            if attempt.get("data_samples"):
                found.append(f"intruder {attempt['name']}: got {attempt['data_samples']} samples")
        at_run = intruder.get("at_the_run", {})
        for key, value in at_run.items():
            if value:
                found.append(f"intruder: {key} = {value}")
        for forged in (str(INTRUDER_VEHICLE), str(INTRUDER_TOKEN)):
            if forged in result["ego"]["joined"]:
                found.append(f"vehicle {forged} joined the run")
        for attack, verdict in result["router"].get("acl_on_intruder", {}).items():
            if verdict != "denied":
                found.append(f"the router's ACL on the intruder's {attack}: {verdict}")
    return found
