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

run_recipe() runs it all and returns the figures of v2x.multihost_analysis.analyse();
problems() there lists what a healthy secured run would not show; the intruder's code is
v2x.multihost_intruder. tests/test_multihost.py and bench/multihost.py use them.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import json
import math
import os
import secrets
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from v2x.multihost_intruder import INTRUDER_TOKEN, INTRUDER_VEHICLE, intruder_main
from v2x.netns import _run, add_namespace, existing_namespaces, unavailable_reason

PREFIX = "v2xmh"
SUBNET = "10.214"  # link k: 10.214.k.0/30, router side .1, host side .2
PORT = 7447
HOSTS = ("hostb", "hostc", "hostd", "intruder")
# Zenoh's log filter for the router: every access-control decision (trace), TLS and TCP
# link failures (warn).
ROUTER_LOG = "error,zenoh::net::routing::interceptor::access_control=trace,zenoh_link_tls=warn"
ROUTER_READY_S = 30.0  # `v2x router` must say it listens within this
SHUTDOWN_S = 10.0  # a process asked to stop gets this long before SIGKILL
PROJECT = Path(__file__).resolve().parents[1]
__all__ = [
    "HOSTS",
    "INTRUDER_TOKEN",
    "INTRUDER_VEHICLE",
    "HostSpec",
    "MultiHostLab",
    "RecipeConfig",
    "existing_namespaces",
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
                add_namespace(ns, self.created)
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
    from v2x.multihost_analysis import analyse  # it reads this module's HostSpec

    result = analyse(work, info)
    (work / "multihost-run.json").write_text(json.dumps(result, indent=2))
    return result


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
