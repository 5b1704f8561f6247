"""The multi-host recipe, secured, on namespaces that act as hosts; and an intruder.

docs/emulator.md ("A run over several hosts") spreads one run over machines: a router on
one, vehicles on others, the ego and the channel on another, every process holding a
certificate of the run's CA. This module runs that recipe for real on one machine, each
"host" a network namespace of its own with its own address, so every Zenoh link crosses a
veth with mutual TLS and the router's access control, as it would between machines:

    v2xmh-<pid>-<tag>-hostb     10.214.1.2 --veth-- 10.214.1.1 -+
    v2xmh-<pid>-<tag>-hostc     10.214.2.2 --veth-- 10.214.2.1 -+- v2xmh-<pid>-<tag>-router
    v2xmh-<pid>-<tag>-hostd     10.214.3.2 --veth-- 10.214.3.1 -+   `v2x router --listen
    v2xmh-<pid>-<tag>-intruder  10.214.4.2 --veth-- 10.214.4.1 -+    tls/0.0.0.0:7447`

- hostb: vehicles 0.., hostc: the next ones (`--egos 0 --no-channel`); hostd: the
  channel and ego 0 (`--vehicles 0 --egos 1`). Ego 0 is connected vehicle 0, whose
  packets come from hostb; its teammates are on hostb and hostc.
- The key store is issued once with `v2x keys --host <router address>` for each of the
  router's link addresses (the names clients check its certificate against), and each
  host gets a copy without ca-key.pem, as real hosts would.
- Every host runs `v2x emulate --connect tls/<router address on its link>:7447 --keys
  <its copy> --run --epoch --seed --duration`, with the same epoch a lead time ahead.
- The router is `v2x router --listen tls/0.0.0.0:7447 --keys --run`, run through
  `python -m v2x.multihost router` (the same v2x.cli code) so that Zenoh's log of its
  access control and TLS links is on, and so that it stops when the lab's process dies.
- The intruder (`python -m v2x.multihost intruder`, inside its namespace, bounded) tries a
  plain tcp/ session on the router's TLS port, TLS with a certificate of another CA, and
  with one of the run's vehicle certificates (copied from hostc) the publishing attacks:
  puts on v2x/<run>/rx/0 and v2x/<run>/tx/7, a liveliness token v2x/<run>/alive/9.
  Every session subscribes to v2x/<run>/** to see what it could get. What it got, what
  the run's processes logged (the ego's arrivals and rejections, the channel's offers,
  the ego's joins) and what the router's log says (its failed TLS links during each
  attempt, its ACL's decisions on that session) are all in the result.

The namespaces share the machine's clock, so the hosts' epochs are one instant (on real
hosts, NTP). Addresses live only inside the lab's namespaces (10.214.k.0/30, apart from
v2x.netns's 10.213.x.x); the host's interfaces are never touched. Teardown (from `finally`
and atexit) kills the processes the lab started, by their process groups, then any process
left in its namespaces, then deletes the namespaces with their veths; a lab killed with
SIGKILL leaves empty namespaces, which the next lab's setup deletes. Every wait is bounded.

run_recipe() runs it all and returns analyse()'s figures; problems() lists what a healthy
secured run would not show. tests/test_multihost.py and bench/multihost.py use them.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import json
import math
import os
import re
import secrets
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from v2x.netns import _run, existing_namespaces, unavailable_reason

PREFIX = "v2xmh"
SUBNET = "10.214"  # link k: 10.214.k.0/30, router side .1, host side .2
PORT = 7447
HOSTS = ("hostb", "hostc", "hostd", "intruder")
INTRUDER_VEHICLE = 7  # the intruder puts on tx/7 ...
INTRUDER_TOKEN = 9  # ... and declares alive/9: neither is in the run
INTRUDER_PAYLOAD = b"\x00intruder: not a packet of this run" * 8
# Zenoh's log filter for the router: every access-control decision (trace), TLS and TCP
# link failures (warn).
ROUTER_LOG = "error,zenoh::net::routing::interceptor::access_control=trace,zenoh_link_tls=warn"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # Zenoh colours its log even into a file
ROUTER_READY_S = 30.0  # `v2x router` must say it listens within this
SHUTDOWN_S = 10.0  # a process asked to stop gets this long before SIGKILL
PROJECT = Path(__file__).resolve().parents[1]

__all__ = [
    "HOSTS",
    "HostSpec",
    "MultiHostLab",
    "RecipeConfig",
    "analyse",
    "existing_namespaces",
    "problems",
    "run_recipe",
    "unavailable_reason",
]


@dataclass(frozen=True)
class HostSpec:
    """What one host namespace runs."""

    name: str
    first_vehicle: int
    vehicles: int
    egos: int
    channel: bool

    @property
    def vehicle_ids(self) -> list[int]:
        return list(range(self.first_vehicle, self.first_vehicle + self.vehicles))

    @property
    def role(self) -> str:
        parts = []
        if self.vehicles:
            last = self.first_vehicle + self.vehicles - 1
            parts.append(f"vehicles {self.first_vehicle}-{last}")
        if self.channel:
            parts.append("channel")
        parts += [f"ego {k}" for k in range(self.egos)]
        return ", ".join(parts)


@dataclass
class RecipeConfig:
    vehicles_b: int = 2  # hostb: vehicles 0 .. vehicles_b - 1
    vehicles_c: int = 2  # hostc: the next vehicles_c
    duration_s: float = 8.0
    seed: int = 0
    # Epoch = this long after the router listens: every host must be ready by then (the
    # ego loads torch and the model: 10 to 20 s on a busy 2-core machine).
    lead_s: float = 25.0
    intruder: bool = True
    run: str | None = None  # default: mh-<pid>-<random>
    extra: tuple[str, ...] = ()  # more `v2x emulate` flags, the same on every host
    intruder_timeout_ms: int = 1500  # a refused session gives up after this
    intruder_window_s: float = 1.5  # an opened session attacks and listens this long
    # Zenoh's log filter for the router (`python -m v2x.multihost router`, which is
    # `v2x router`): its own word on whom it refused what. None: no log.
    router_log: str | None = ROUTER_LOG
    # Each host gets every certificate but only its own processes' private keys (instead
    # of the whole store but ca-key.pem).
    own_keys_only: bool = False

    def __post_init__(self) -> None:
        if self.vehicles_b < 2 or self.vehicles_c < 1:
            raise ValueError(
                "hostb needs 2 vehicles or more (vehicle 0 is the ego's own, the others its "
                "teammates) and hostc at least 1"
            )
        if self.vehicles_b + self.vehicles_c > INTRUDER_VEHICLE:
            raise ValueError(
                f"at most {INTRUDER_VEHICLE} vehicles: the intruder's ids "
                f"{INTRUDER_VEHICLE} and {INTRUDER_TOKEN} must not be the run's"
            )
        if self.duration_s <= 0 or self.lead_s <= 0:
            raise ValueError("duration_s and lead_s must be positive")

    @property
    def vehicles(self) -> int:
        return self.vehicles_b + self.vehicles_c

    def hosts(self) -> list[HostSpec]:
        return [
            HostSpec("hostb", 0, self.vehicles_b, egos=0, channel=False),
            HostSpec("hostc", self.vehicles_b, self.vehicles_c, egos=0, channel=False),
            HostSpec("hostd", 0, 0, egos=1, channel=True),
        ]


class MultiHostLab:
    """A router namespace with a veth to each host namespace; a context manager."""

    def __init__(self, hosts: Sequence[str] = HOSTS):
        if len(hosts) > 250:
            raise ValueError("at most 250 hosts (one /30 each in 10.214.0.0/16)")
        self.prefix = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(2)}-"
        self.router = self.prefix + "router"
        self.links = {name: k for k, name in enumerate(hosts, start=1)}
        self.created: list[str] = []
        self.processes: list[subprocess.Popen] = []

    @property
    def namespaces(self) -> list[str]:
        return [self.router, *(self.namespace(h) for h in self.links)]

    def namespace(self, host: str) -> str:
        return self.router if host == "router" else self.prefix + host

    def router_address(self, host: str) -> str:
        """The router's address on `host`'s link: what `host` connects to."""
        return f"{SUBNET}.{self.links[host]}.1"

    def host_address(self, host: str) -> str:
        return f"{SUBNET}.{self.links[host]}.2"

    def __enter__(self) -> MultiHostLab:
        self.setup()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.teardown()

    def setup(self) -> None:
        reason = unavailable_reason()
        if reason:
            raise RuntimeError(f"network namespaces are unavailable: {reason}")
        remove_stale_labs()
        atexit.register(self.teardown)
        try:
            for ns in self.namespaces:
                _run(["ip", "netns", "add", ns])
                self.created.append(ns)
                _run(["ip", "-n", ns, "link", "set", "lo", "up"])
                self.exec(ns, ["sysctl", "-qw", "net.ipv6.conf.all.disable_ipv6=1"])
            for host in self.links:
                self._link(host)
        except BaseException:
            self.teardown()
            raise

    def _link(self, host: str) -> None:
        """eth0 in the host's namespace (.2/30) to <host> in the router's (.1/30)."""
        ns, subnet = self.namespace(host), f"{SUBNET}.{self.links[host]}"
        _run(["ip", "-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", host,
              "netns", self.router])  # fmt: skip
        for where, dev, end in ((ns, "eth0", ".2"), (self.router, host, ".1")):
            _run(["ip", "-n", where, "addr", "add", f"{subnet}{end}/30", "dev", dev])
            _run(["ip", "-n", where, "link", "set", dev, "up"])

    def exec(self, ns: str, argv: list[str]) -> str:
        return _run(["ip", "netns", "exec", ns, *argv])

    def start(self, host: str, argv: list[str], log: Path) -> subprocess.Popen:
        """argv inside `host`'s namespace ("router" for the router's), in a process group
        of its own (the group is how it is stopped), output to `log`."""
        with open(log, "w") as out:
            process = subprocess.Popen(
                ["ip", "netns", "exec", self.namespace(host), *argv],
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=PROJECT,
                start_new_session=True,
            )
        self.processes.append(process)
        return process

    def stop(self, process: subprocess.Popen, sig: int = signal.SIGTERM) -> int | None:
        """Signal the process's group, wait up to SHUTDOWN_S, then SIGKILL the group."""
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, sig)
            try:
                process.wait(timeout=SHUTDOWN_S)
            except subprocess.TimeoutExpired:
                pass
        with contextlib.suppress(ProcessLookupError):  # its children too, if any are left
            os.killpg(process.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=5)
        return process.returncode

    def teardown(self) -> None:
        """Stop what the lab started, then delete its namespaces (veths go with them)."""
        while self.processes:
            process = self.processes.pop()
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=5)
        for ns in self.created:
            # Anything still inside one of our namespaces was started by this lab.
            done = subprocess.run(
                ["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=10
            )
            for pid in done.stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
        while self.created:
            ns = self.created.pop()
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        atexit.unregister(self.teardown)


def remove_stale_labs() -> list[str]:
    """Delete the namespaces of labs whose process is gone (one killed by SIGKILL, which
    runs no cleanup) and that nothing runs in any more; returns their names."""
    removed = []
    for ns in existing_namespaces():
        parts = ns.split("-")
        if parts[0] != PREFIX or len(parts) < 4 or not parts[1].isdigit():
            continue
        try:
            os.kill(int(parts[1]), 0)
            continue  # its lab's process is alive
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True,
                              timeout=10).stdout.split()  # fmt: skip
        if not pids:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
            removed.append(ns)
    return removed


# ------------------------------------------------------------------ the recipe


def _python(*args: str) -> list[str]:
    return [sys.executable, "-m", *args]


def _copy_store(
    source: Path, target: Path, names: Sequence[str] | None = None, own_keys_only: bool = False
) -> Path:
    """A host's copy of the key store: everything but ca-key.pem; with `own_keys_only`,
    every certificate but only the private keys of `names` (the principals it runs: the
    run's names come from the certificates' files, a process signs with its own key);
    without that, `names` alone (ca.pem and their certificates and keys)."""
    target.mkdir(parents=True)
    own = {f"{n}-key.pem" for n in names or ()}
    for path in sorted(source.glob("*.pem")):
        if path.name == "ca-key.pem":
            continue
        is_key = path.name.endswith("-key.pem")
        if own_keys_only:
            keep = not is_key or path.name in own
        elif names is not None:
            keep = path.name in {"ca.pem"} | {f"{n}.pem" for n in names} | own
        else:
            keep = True
        if keep:
            shutil.copy2(path, target / path.name)
    return target


def _wait_for_line(process: subprocess.Popen, log: Path, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _shell(argv: Sequence[str]) -> str:
    return " ".join(shlex.quote(a) for a in argv)


def run_recipe(
    config: RecipeConfig, work: str | Path, printer: Callable[[str], None] = print
) -> dict[str, Any]:
    """Build the lab, run the secured recipe and the intruder in it, tear it down; the
    figures of analyse(). Every file of the run stays in `work` (one directory per host)."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    with MultiHostLab() as lab:
        return _run_in(lab, config, work, printer)


def _run_in(
    lab: MultiHostLab, config: RecipeConfig, work: Path, printer: Callable[[str], None]
) -> dict[str, Any]:
    from codec.principals import CHANNEL, ROUTER, ego_name, vehicle_name
    from v2x.identity import issue

    run = config.run or f"mh-{os.getpid()}-{secrets.token_hex(2)}"
    hosts = config.hosts()
    router_hosts = [lab.router_address(h) for h in lab.links]
    started_s = time.monotonic()
    info: dict[str, Any] = {
        "run": run,
        "config": {k: v for k, v in vars(config).items() if k != "extra"},
        "extra": list(config.extra),
        "namespaces": {h: lab.namespace(h) for h in ("router", *lab.links)},
        "addresses": {h: [lab.host_address(h), lab.router_address(h)] for h in lab.links},
        "commands": {},
        "hosts": {h.name: {"spec": vars(h) | {"role": h.role}} for h in hosts},
    }

    # Keys, issued once on "the machine that issues them" (outside every namespace).
    issuer = work / "issuer" / "keys"
    host_flags = [a for h in router_hosts for a in ("--host", h)]
    keys_argv = _python(
        "v2x", "keys", "--out", str(issuer), "--vehicles", str(config.vehicles), "--egos", "1",
        *host_flags,
    )  # fmt: skip
    info["commands"]["keys"] = _shell(keys_argv)
    done = subprocess.run(keys_argv, capture_output=True, text=True, timeout=60, cwd=PROJECT)
    if done.returncode != 0:
        raise RuntimeError(f"v2x keys failed: {done.stderr.strip() or done.stdout.strip()}")
    principals = {"router": [ROUTER]} | {
        h.name: [*map(vehicle_name, h.vehicle_ids), *([CHANNEL] if h.channel else []),
                 *(ego_name(k) for k in range(h.egos))]
        for h in hosts
    }  # fmt: skip
    stores = {
        h: _copy_store(issuer, work / h / "keys", names, own_keys_only=config.own_keys_only)
        for h, names in principals.items()
    }

    # The router, listening on every address of its namespace.
    listen = f"tls/0.0.0.0:{PORT}"
    router_args = ["--listen", listen, "--keys", str(stores["router"]), "--run", run]
    # `v2x router` itself, stopped when this process dies (a router runs until told to).
    router_argv = _python("v2x.multihost", "router", "--parent", str(os.getpid()),
                          *(["--log", config.router_log] if config.router_log else []),
                          "--", *router_args)  # fmt: skip
    info["commands"]["router"] = _shell(["ip", "netns", "exec", lab.router, *router_argv])
    router_log = work / "router" / "router.log"
    router = lab.start("router", router_argv, router_log)
    if not _wait_for_line(router, router_log, "listening", ROUTER_READY_S):
        raise RuntimeError(f"the router did not listen: {router_log.read_text()[-2000:]}")
    epoch = float(math.ceil(time.time() + config.lead_s))
    info["epoch"] = epoch
    printer(f"multihost: run {run}, router listening in {lab.router}; epoch in "
            f"{epoch - time.time():.1f} s")  # fmt: skip

    processes: dict[str, subprocess.Popen] = {}
    for host in sorted(hosts, key=lambda h: not h.egos):  # the slowest to start first
        directory = work / host.name
        argv = _python(
            "v2x", "emulate",
            "--connect", f"tls/{lab.router_address(host.name)}:{PORT}",
            "--keys", str(stores[host.name]),
            "--run", run, "--epoch", f"{epoch:.0f}", "--seed", str(config.seed),
            "--duration", f"{config.duration_s:g}",
            "--first-vehicle", str(host.first_vehicle), "--vehicles", str(host.vehicles),
            "--egos", str(host.egos), *([] if host.channel else ["--no-channel"]),
            "--report", str(directory / "report.json"),
            "--events", str(directory / "events.jsonl"),
            *config.extra,
        )  # fmt: skip
        info["commands"][host.name] = _shell(
            ["ip", "netns", "exec", lab.namespace(host.name), *argv]
        )
        processes[host.name] = lab.start(host.name, argv, directory / "emulate.log")

    intruder = None
    if config.intruder:
        directory = work / "intruder"
        stolen_vehicle = hosts[1].vehicle_ids[-1]  # one of hostc's
        stolen = _copy_store(stores["hostc"], directory / "stolen", [vehicle_name(stolen_vehicle)])
        foreign = directory / "foreign"  # another CA's certificates, with the run's names
        issue(foreign, vehicles=[1], egos=[0], hosts=router_hosts)
        at = epoch + 0.5  # while the run runs: the ego and the channel are listening
        argv = _python(
            "v2x.multihost", "intruder",
            "--router", f"{lab.router_address('intruder')}:{PORT}", "--run", run,
            "--stolen", str(stolen), "--stolen-name", vehicle_name(stolen_vehicle),
            "--foreign", str(foreign), "--foreign-name", vehicle_name(1),
            "--at", repr(at), "--out", str(directory / "intruder.json"),
            "--timeout-ms", str(config.intruder_timeout_ms),
            "--window", str(config.intruder_window_s),
        )  # fmt: skip
        info["commands"]["intruder"] = _shell(
            ["ip", "netns", "exec", lab.namespace("intruder"), *argv]
        )
        intruder = lab.start("intruder", argv, directory / "intruder.log")

    # Bounded: every host is done a little after the run's end, or it is stopped.
    deadline = time.monotonic() + (epoch - time.time()) + config.duration_s + 60.0
    for name, process in [*processes.items(), *([("intruder", intruder)] if intruder else [])]:
        try:
            process.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            printer(f"multihost: {name} still running at the deadline; stopping it")
            lab.stop(process)
    info["exit"] = {name: p.returncode for name, p in processes.items()}
    if intruder is not None:
        info["exit"]["intruder"] = intruder.returncode
    info["exit"]["router"] = lab.stop(router)
    info["router_log"] = str(router_log)
    info["wall_s"] = time.monotonic() - started_s
    (work / "multihost-info.json").write_text(json.dumps(info, indent=2))  # analyse() again
    result = analyse(work, info)
    (work / "multihost-run.json").write_text(json.dumps(result, indent=2))
    return result


# ------------------------------------------------------------------ the figures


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


# ------------------------------------------------------------------ the intruder


def _attempt(
    name: str,
    expect: str,
    what: str,
    make_config: Callable[[], Any],
    run: str,
    timeout_ms: int,
    window_s: float,
    log: Path,
) -> dict[str, Any]:
    """Open a client session; if it opens, attack for `window_s` and listen. A refusal
    comes with Zenoh's reasons for each failed try, from its log (in `log`)."""
    import zenoh

    from v2x.transport import alive_all, alive_key, rx_key, tx_key, zenoh_error_text

    out: dict[str, Any] = {"name": name, "expect": expect, "what": what}
    try:
        config = make_config()
    except ValueError as error:  # our own code refused to build it
        return {**out, "outcome": "refused", "error": f"config: {error}", "open_s": 0.0}
    config.insert_json5("connect/timeout_ms", str(timeout_ms))
    started = time.monotonic()
    try:
        with _zenoh_log(log) as why:
            session = zenoh.open(config)
    except zenoh.ZError as error:
        out.update(outcome="refused", error=zenoh_error_text(error), why=why)
        out["open_s"] = time.monotonic() - started
        return out
    out.update(outcome="opened", open_s=time.monotonic() - started)
    data: list[str] = []
    tokens: list[str] = []
    own_token = alive_key(run, str(INTRUDER_TOKEN))
    try:
        out["zid"] = str(session.info.zid())
        out["routers"] = len(list(session.info.routers_zid()))
        out["subscribed"] = f"v2x/{run}/**"
        session.declare_subscriber(
            out["subscribed"],
            lambda sample: data.append(str(sample.key_expr)),
            allowed_origin=zenoh.Locality.REMOTE,  # not its own puts
        )
        session.liveliness().declare_subscriber(
            alive_all(run), lambda sample: tokens.append(str(sample.key_expr)), history=True
        )
        token = session.liveliness().declare_token(own_token)
        puts = 0
        end = time.monotonic() + window_s
        while time.monotonic() < end and puts < 100:  # bounded either way
            session.put(rx_key(run, "0"), INTRUDER_PAYLOAD)
            session.put(tx_key(run, str(INTRUDER_VEHICLE)), INTRUDER_PAYLOAD)
            puts += 2
            time.sleep(0.2)
        time.sleep(0.3)  # for anything the router would pass back
        token.undeclare()
        out.update(
            puts=puts,
            put_keys=[rx_key(run, "0"), tx_key(run, str(INTRUDER_VEHICLE))],
            token=own_token,
            data_samples=len(data),
            data_keys=sorted(set(data)),
            # Its own token may come back to it locally; the others are the run's.
            tokens_seen=sorted(set(tokens) - {own_token}),
        )
    finally:
        session.close()
    return out


@contextlib.contextmanager
def _zenoh_log(path: Path) -> Iterator[list[str]]:
    """Zenoh's log lines (its tracing writes to standard output) into `path` while the
    block runs; yields the list that then gets why each connection try failed, in Zenoh's
    words ("invalid peer certificate: BadSignature", "early eof"), each once."""
    why: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield why
    finally:
        for target, fd in enumerate(saved, start=1):
            os.dup2(fd, target)
            os.close(fd)
        for line in _ANSI.sub("", path.read_text(errors="replace")).splitlines():
            _, found, reason = line.partition("Unable to connect to configured peer ")
            if found:
                reason = reason.partition("! ")[2].split(" at /")[0].strip()
                reason = re.sub(r"(\d+\.\d+\.\d+\.\d+):\d+ =>", r"\1 =>", reason)  # client port
                if reason and reason not in why:
                    why.append(reason)


def intruder_main(args: argparse.Namespace) -> int:
    """`python -m v2x.multihost intruder`: every attempt once, inside the intruder's
    namespace; the outcomes as JSON in --out."""
    import dataclasses

    import zenoh

    from v2x.identity import KeyStore
    from v2x.transport import session_config

    stolen = KeyStore(args.stolen).credentials(args.stolen_name)
    foreign = KeyStore(args.foreign).credentials(args.foreign_name)
    tls, tcp = f"tls/{args.router}", f"tcp/{args.router}"
    attempts = [
        (
            "stolen-vehicle-certificate",
            "opened",
            f"TLS with {args.stolen_name}'s certificate of the run, copied from its host: "
            "the ACL lets it use only that vehicle's keys",
            lambda: session_config("client", connect=[tls], credentials=stolen),
        ),
        (
            "plain-tcp",
            "refused",
            "a plain tcp/ session without TLS on the router's TLS port",
            lambda: session_config("client", connect=[tcp]),
        ),
        (
            "other-ca",
            "refused",
            "TLS with a certificate of another CA, trusting only that CA",
            lambda: session_config("client", connect=[tls], credentials=foreign),
        ),
        (
            "other-ca-trusting-the-run",
            "refused",
            "TLS with a certificate of another CA, trusting the run's CA (so only the router "
            "can refuse)",
            lambda: session_config(
                "client", connect=[tls], credentials=dataclasses.replace(foreign, ca=stolen.ca)
            ),
        ),
    ]
    # Zenoh logs why each connection try failed at debug level; nothing else is needed.
    zenoh.init_log_from_env_or("error,zenoh::net::runtime::orchestrator=debug")
    logs = Path(args.out).with_suffix(".zenoh")
    logs.mkdir(exist_ok=True)
    wait = args.at - time.time()
    time.sleep(min(max(0.0, wait), 120.0))
    started = time.time()
    results = []
    for name, expect, what, make in attempts:
        begun = time.time()
        result = _attempt(name, expect, what, make, args.run, args.timeout_ms, args.window,
                          logs / f"{name}.log")  # fmt: skip
        results.append(result | {"wall_start": begun, "wall_end": time.time()})
    Path(args.out).write_text(
        json.dumps({"router": args.router, "started_wall": started, "attempts": results}, indent=2)
    )
    for r in results:
        why = "; ".join(r.get("why") or [])
        print(f"{r['name']}: {r['outcome']} {why}".rstrip(), flush=True)
    return 0


def router_main(args: argparse.Namespace) -> int:
    """`v2x router` itself (v2x.cli), with Zenoh's log on (it goes to stdout) when --log
    is given, and stopped like by Ctrl-C when process --parent is gone."""
    import threading

    from v2x.cli import main as v2x_main

    if args.log:
        import zenoh

        zenoh.init_log_from_env_or(args.log)
    if args.parent:

        def watch() -> None:
            while os.getppid() == args.parent:
                time.sleep(0.5)
            os.kill(os.getpid(), signal.SIGTERM)  # `v2x router` stops cleanly on it

        threading.Thread(target=watch, daemon=True).start()
    return v2x_main(["router", *[a for a in args.rest if a != "--"]])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m v2x.multihost")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("intruder", help="the intruder's attempts (inside its namespace)")
    p.add_argument("--router", required=True, help="HOST:PORT of the router's TLS listener")
    p.add_argument("--run", required=True)
    p.add_argument("--stolen", required=True, help="a key store with a stolen certificate")
    p.add_argument("--stolen-name", required=True)
    p.add_argument("--foreign", required=True, help="a key store of another CA")
    p.add_argument("--foreign-name", required=True)
    p.add_argument("--at", type=float, required=True, help="wall-clock time to start at")
    p.add_argument("--out", required=True)
    p.add_argument("--timeout-ms", type=int, default=1500)
    p.add_argument("--window", type=float, default=1.5)
    p.set_defaults(run_command=intruder_main)
    p = sub.add_parser("router", help="`v2x router ARGS`, stopped with its parent")
    p.add_argument("--log", help="Zenoh's log filter, e.g. ROUTER_LOG (RUST_LOG wins)")
    p.add_argument("--parent", type=int, help="stop when this process is no longer the parent")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="-- then `v2x router`'s flags")
    p.set_defaults(run_command=router_main)
    args = parser.parse_args(argv)
    return args.run_command(args)


if __name__ == "__main__":
    sys.exit(main())
