"""Kernel shaping cross-check: vehicles in network namespaces behind Linux `tc tbf`.

The project's radio model (v2x/shaper.py) is a token bucket written in Python. Linux has
one too, the tbf queueing discipline. This module builds a small network out of namespaces
that it creates itself and always deletes again, sends the same traffic through it as
UDP, and records when every packet left and arrived, so bench/netns_bench.py can put the
two shapers side by side.

    v2xns-<pid>-<tag>-v1 --veth--+
    v2xns-<pid>-<tag>-v2 --veth--+-- v2xns-<pid>-<tag>-hub --veth-- v2xns-<pid>-<tag>-rx
    ...                          |   (forwards)                     (the receiver)
    v2xns-<pid>-<tag>-vN --veth--+

- Every address lives only inside these namespaces (vehicle k: 10.213.k.1/30, its hub
  side 10.213.k.2/30; receiver 10.213.0.1/30, hub side 10.213.0.2/30): the host's own
  interfaces, routes and addresses are never touched. Deleting a namespace deletes the
  veth ends in it, so teardown is `ip netns del` of each namespace, run from `finally` and
  from atexit.
- mode "shared": one tbf on the hub's link to the receiver, the shared medium; mode
  "per-sender": a tbf on each vehicle's own link, a radio each. Same rate, burst (the
  shaper's depth) and queue limit (the shaper's queue) as the project's ShaperConfig.
- Framing. A packet of S bytes is sent as its radio frames: ceil(S / 1400) UDP datagrams,
  each carrying at most 1400 bytes of IP payload (UDP header, a 20-byte frame header, the
  data), so it fits the links' MTU of 1420 and costs 34 bytes more at the qdisc (Ethernet
  14 + IP 20). A packet therefore costs S + ceil(S / 1400) * 34 bytes: exactly the
  shaper's on_air_size(S) with mtu_bytes=1400 and frame_overhead_bytes=34
  (`matching_shaper_config`). The receiver reassembles: a packet arrives with its last
  frame and is lost when any frame is, as in the shaper's model of frames.
  Why not one big datagram and IP fragmentation: the receiving kernel keeps incomplete
  datagrams for 30 s, and under overload their fragments filled its reassembly memory
  (4 MB), after which it dropped every fragment; delivery stopped entirely after 3 to 7 s
  at 1.5 x the rate, which says nothing about tbf.
- Clocks. Namespaces do not virtualize CLOCK_MONOTONIC, so send and arrival times taken by
  processes in different namespaces compare directly.

Traffic runs only to the lab's own receiver address, in loops bounded by the schedule and
a deadline. `python -m v2x.netns send|receive` are the two ends (started through
`ip netns exec`).
"""

from __future__ import annotations

import argparse
import atexit
import errno
import json
import os
import random
import secrets
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PREFIX = "v2xns"
MTU = 1420  # IP payload per fragment: 1400 bytes, a multiple of 8 as IP requires
FRAGMENT_DATA = MTU - 20
FRAME_OVERHEAD = 14 + 20  # Ethernet and IP headers of every fragment, as the qdisc counts
UDP_HEADER = 8
PORT = 47000
# Every frame datagram starts with: sender, seq, frame index, frame count, send time of
# the packet (time.monotonic()); the rest of it is padding up to its size.
FRAME_HEADER = struct.Struct("<IIHHd")
MIN_FRAME = UDP_HEADER + FRAME_HEADER.size  # IP payload of the smallest frame datagram
MIN_SIZE = MIN_FRAME
MAX_SIZE = 65535 * FRAGMENT_DATA  # the frame index is 16 bits
COMMAND_TIMEOUT_S = 10.0
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value; older Pythons lack it


class Unavailable(RuntimeError):
    """Network namespaces cannot be used here (not root, no `ip`/`tc`, no permission)."""


def unavailable_reason() -> str | None:
    """Why the lab cannot run here, or None when it can."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            return f"`{tool}` (iproute2) is not installed"
    probe = f"{PREFIX}-{os.getpid()}-probe"
    try:
        _run(["ip", "netns", "add", probe])
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as error:
        return f"cannot create a network namespace: {error}"
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=10)
    return None


def _run(argv: list[str]) -> str:
    done = subprocess.run(
        argv, capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S, check=False
    )
    if done.returncode != 0:
        raise subprocess.CalledProcessError(done.returncode, argv, done.stdout, done.stderr)
    return done.stdout


def add_namespace(name: str, created: list[str]) -> None:
    """A new namespace with its loopback up and IPv6 off, noted in `created` as soon as it
    exists (so that a teardown deletes it even if the rest fails)."""
    _run(["ip", "netns", "add", name])
    created.append(name)
    _run(["ip", "-n", name, "link", "set", "lo", "up"])
    # No IPv6: router solicitations and the like would add traffic to the links.
    _run(["ip", "netns", "exec", name, "sysctl", "-qw", "net.ipv6.conf.all.disable_ipv6=1"])


def frame_sizes(size: int) -> list[int]:
    """IP payload of each frame datagram of a packet of `size` bytes: full 1400-byte frames,
    then the rest, which borrows from the frame before it when it would be too small to hold
    the headers (the count and the total, hence the cost, stay the same)."""
    if size < MIN_FRAME:
        raise ValueError(f"a packet needs at least {MIN_FRAME} bytes, got {size}")
    full, rest = divmod(size, FRAGMENT_DATA)
    sizes = [FRAGMENT_DATA] * full + ([rest] if rest else [])
    if len(sizes) > 1 and sizes[-1] < MIN_FRAME:
        sizes[-2] -= MIN_FRAME - sizes[-1]
        sizes[-1] = MIN_FRAME
    return sizes


def on_wire_size(size: int) -> int:
    """Bytes a packet of `size` bytes costs at the qdisc (all its frames)."""
    return size + len(frame_sizes(size)) * FRAME_OVERHEAD


def matching_shaper_config(lab: LabConfig) -> Any:
    """The project's ShaperConfig that models exactly what the lab's tbf is set to."""
    from v2x.shaper import ShaperConfig

    return ShaperConfig(
        rate_bps=lab.rate_bps,
        depth_bytes=lab.burst_bytes,
        mtu_bytes=FRAGMENT_DATA,
        frame_overhead_bytes=FRAME_OVERHEAD,
        queue_limit_bytes=lab.limit_bytes,
        mode=lab.mode,
    )


@dataclass
class LabConfig:
    vehicles: int = 1
    rate_bps: float = 7.2e6
    mode: str = "shared"  # "shared": one tbf for all; "per-sender": one per vehicle
    burst_bytes: int = 2900  # tbf burst = the shaper's depth_bytes (two full frames)
    limit_bytes: int = 256 * 1024  # tbf queue limit = the shaper's queue_limit_bytes

    def __post_init__(self) -> None:
        if not 1 <= self.vehicles <= 250:
            raise ValueError(f"vehicles must be in 1..250, got {self.vehicles}")
        if self.mode not in ("shared", "per-sender"):
            raise ValueError(f"mode must be 'shared' or 'per-sender', got {self.mode!r}")
        if self.rate_bps <= 0:
            raise ValueError("rate_bps must be positive")
        if self.burst_bytes < MTU + 14:
            raise ValueError(f"burst_bytes must hold one full frame ({MTU + 14} bytes)")


class Lab:
    """The namespaces, links and qdiscs of one cross-check; use as a context manager."""

    def __init__(self, config: LabConfig):
        self.config = config
        # pid plus a random tag: unique even for several labs of one process.
        self.prefix = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(2)}-"
        self.receiver = self.prefix + "rx"
        self.hub = self.prefix + "hub"
        self.vehicles = [f"{self.prefix}v{k}" for k in range(1, config.vehicles + 1)]
        self.receiver_address = "10.213.0.1"
        self.created: list[str] = []

    @property
    def namespaces(self) -> list[str]:
        return [self.receiver, self.hub, *self.vehicles]

    def vehicle_address(self, k: int) -> str:
        """Address of vehicle k (1-based)."""
        return f"10.213.{k}.1"

    def __enter__(self) -> Lab:
        self.setup()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.teardown()

    def setup(self) -> None:
        reason = unavailable_reason()
        if reason:
            raise Unavailable(reason)
        atexit.register(self.teardown)  # also when the caller forgets, or on sys.exit
        try:
            for ns in self.namespaces:
                add_namespace(ns, self.created)
            self.exec(self.hub, ["sysctl", "-qw", "net.ipv4.ip_forward=1"])
            self._link(self.receiver, "10.213.0", "rx")
            for k, ns in enumerate(self.vehicles, start=1):
                self._link(ns, f"10.213.{k}", f"v{k}")
            c = self.config
            tbf = [
                "tc", "qdisc", "add", "dev", "{dev}", "root", "tbf",
                "rate", f"{c.rate_bps:.0f}bit", "burst", str(c.burst_bytes),
                "limit", str(c.limit_bytes),
            ]  # fmt: skip
            if c.mode == "shared":
                self.exec(self.hub, [a.format(dev="rx") for a in tbf])
            else:
                for ns in self.vehicles:
                    self.exec(ns, [a.format(dev="eth0") for a in tbf])
        except BaseException:
            self.teardown()
            raise

    def _link(self, ns: str, subnet: str, hub_side: str) -> None:
        """A veth pair between `ns` (eth0, <subnet>.1/30) and the hub (<subnet>.2/30)."""
        _run(["ip", "-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name",
              hub_side, "netns", self.hub])  # fmt: skip
        for where, dev, address in ((ns, "eth0", ".1"), (self.hub, hub_side, ".2")):
            _run(["ip", "-n", where, "link", "set", dev, "mtu", str(MTU)])
            _run(["ip", "-n", where, "addr", "add", f"{subnet}{address}/30", "dev", dev])
            _run(["ip", "-n", where, "link", "set", dev, "up"])
        _run(["ip", "-n", ns, "route", "add", "default", "via", f"{subnet}.2"])

    def exec(self, ns: str, argv: list[str]) -> str:
        return _run(["ip", "netns", "exec", ns, *argv])

    def popen(self, ns: str, argv: list[str], **kwargs: Any) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", ns, *argv], **kwargs)

    def qdisc_stats(self) -> str:
        if self.config.mode == "shared":
            return self.exec(self.hub, ["tc", "-s", "qdisc", "show", "dev", "rx"])
        return "".join(
            self.exec(ns, ["tc", "-s", "qdisc", "show", "dev", "eth0"]) for ns in self.vehicles
        )

    def teardown(self) -> None:
        """Delete every namespace this lab made (their veths and qdiscs go with them)."""
        while self.created:
            ns = self.created.pop()
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        atexit.unregister(self.teardown)


def existing_namespaces() -> list[str]:
    done = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10)
    return [line.split()[0] for line in done.stdout.splitlines() if line.strip()]


# ------------------------------------------------------------------ traffic


@dataclass
class Schedule:
    """Packets to send: per vehicle (1-based) a list of (send time in s, size in bytes).

    A size is the IP payload of all the packet's frames together (see the module docstring),
    at least MIN_SIZE.
    """

    packets: dict[int, list[tuple[float, int]]] = field(default_factory=dict)

    @classmethod
    def vehicles_at(
        cls,
        vehicles: int,
        hz: float,
        mean_size: int,
        duration_s: float,
        seed: int = 0,
        spread: float = 0.3,
        late_s: float = 0.01,
    ) -> Schedule:
        """Vehicle-like traffic: each sends at `hz` with its own phase, 0 to `late_s` late
        (encoding time varies), sizes uniform in mean_size * (1 +- spread)."""
        rng = random.Random(seed)
        packets = {}
        for k in range(1, vehicles + 1):
            phase = rng.uniform(0, 1 / hz)
            times = [phase + i / hz + rng.uniform(0, late_s) for i in range(int(duration_s * hz))]
            lo, hi = int(mean_size * (1 - spread)), int(mean_size * (1 + spread))
            sizes = [max(MIN_SIZE, min(MAX_SIZE, rng.randint(lo, hi))) for _ in times]
            packets[k] = [(t, s) for t, s in zip(times, sizes) if t < duration_s]
        return cls(packets)

    def in_order(self) -> list[tuple[float, int, int, int]]:
        """Every packet as (send time, vehicle, seq, size), in order of send time."""
        return sorted(
            (t, k, seq, size)
            for k, packets in self.packets.items()
            for seq, (t, size) in enumerate(packets)
        )

    def offered_bps(self, duration_s: float) -> float:
        """Offered load in the qdisc's bytes (fragment headers included), bit/s."""
        total = sum(on_wire_size(s) for p in self.packets.values() for _, s in p)
        return 8 * total / duration_s

    def to_json(self) -> str:
        return json.dumps({str(k): v for k, v in self.packets.items()})

    @classmethod
    def from_json(cls, text: str) -> Schedule:
        data = json.loads(text)
        return cls({int(k): [(float(t), int(s)) for t, s in v] for k, v in data.items()})


@dataclass
class Record:
    sender: int
    seq: int
    size: int  # bytes, as in the Schedule
    sent: float  # time.monotonic() at sendto
    arrived: float | None  # time.monotonic() at the receiver; None when it never came


def run_traffic(
    lab: Lab, schedule: Schedule, duration_s: float, drain_s: float = 1.0, port: int = PORT
) -> tuple[list[Record], dict[str, Any]]:
    """Send `schedule` from the vehicles' namespaces to the receiver; every packet's fate.

    The receiver runs in its namespace until the last send plus `drain_s`; every sender
    process is bounded by its schedule and killed if it overruns. Returns the records and
    counters (local send errors: a full qdisc can refuse a frame at sendto).
    """
    work = Path(tempfile.mkdtemp(prefix="v2x-netns-"))
    processes: list[subprocess.Popen] = []
    try:
        schedule_path = work / "schedule.json"
        schedule_path.write_text(schedule.to_json())
        start = time.monotonic() + 2.0  # time for every sender to start up
        stop = start + duration_s + drain_s
        received_path = work / "received.json"
        python = [sys.executable, "-m", "v2x.netns"]
        receiver = lab.popen(
            lab.receiver,
            [*python, "receive", "--port", str(port), "--until", repr(stop),
             "--out", str(received_path)],
            stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        processes.append(receiver)
        if receiver.stdout is None or receiver.stdout.readline().strip() != "ready":
            raise RuntimeError("the receiver did not start")
        sent_paths = {}
        for k, ns in enumerate(lab.vehicles, start=1):
            sent_paths[k] = work / f"sent-{k}.json"
            processes.append(
                lab.popen(
                    ns,
                    [
                        *python,
                        "send",
                        "--dest",
                        f"{lab.receiver_address}:{port}",
                        "--schedule",
                        str(schedule_path),
                        "--sender",
                        str(k),
                        "--start",
                        repr(start),
                        "--out",
                        str(sent_paths[k]),
                    ],
                )  # fmt: skip
            )
        deadline = stop + 10.0
        for process in processes:
            process.wait(timeout=max(0.1, deadline - time.monotonic()))
        arrived = {(s, q): t for s, q, t in json.loads(received_path.read_text())["arrivals"]}
        records, errors = [], 0
        for k, path in sent_paths.items():
            sent = json.loads(path.read_text())
            errors += sent["errors"]
            for seq, size, t in sent["sent"]:
                records.append(Record(k, seq, size, t, arrived.get((k, seq))))
        return records, {"send_errors": errors, "start": start}
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=5)
        shutil.rmtree(work, ignore_errors=True)


def _sender(args: argparse.Namespace) -> int:
    schedule = Schedule.from_json(Path(args.schedule).read_text())
    host, port = args.dest.rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # A queue full of our own frames must make the qdisc drop them, as the radio model
    # does, not make sendto() wait for socket buffer space: give the socket more buffer
    # than the qdisc can hold, and never block.
    try:
        sock.setsockopt(socket.SOL_SOCKET, 32, 16 * 1024 * 1024)  # SO_SNDBUFFORCE (root)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 16 * 1024 * 1024)
    sock.setblocking(False)
    # Resolve the neighbours (ARP) now, so the first scheduled packet does not wait.
    sock.sendto(b"arp", (host, int(port)))
    filler = bytes(FRAGMENT_DATA)
    sent, errors = [], 0
    for seq, (t, size) in enumerate(schedule.packets.get(args.sender, [])):
        wait = args.start + t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        now = time.monotonic()
        frames = frame_sizes(size)
        for index, frame in enumerate(frames):
            header = FRAME_HEADER.pack(args.sender, seq, index, len(frames), now)
            try:
                sock.sendto(header + filler[: frame - MIN_FRAME], (host, int(port)))
            except OSError as error:  # ENOBUFS / EAGAIN: refused locally, a dropped frame
                if error.errno not in (errno.ENOBUFS, errno.EAGAIN):
                    raise
                errors += 1
        sent.append((seq, size, now))
    Path(args.out).write_text(json.dumps({"sent": sent, "errors": errors}))
    return 0


def _receiver(args: argparse.Namespace) -> int:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, 33, 16 * 1024 * 1024)  # SO_RCVBUFFORCE (root)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 * 1024 * 1024)
    # The kernel stamps each datagram as it arrives, so the arrival time does not include
    # how long this process waited for a core. The stamp is wall clock; one offset, taken
    # now, converts it to time.monotonic() for the whole run.
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    wall_minus_monotonic = time.time() - time.monotonic()
    sock.bind(("0.0.0.0", args.port))
    print("ready", flush=True)
    # (sender, seq) -> [frames seen, frame count, time of the latest]
    packets: dict[tuple[int, int], list] = {}
    while True:
        left = args.until - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(min(left, 0.2))
        try:
            data, ancillary, _, _ = sock.recvmsg(65536, socket.CMSG_SPACE(16))
        except TimeoutError:
            continue
        now = time.monotonic()
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(value) >= 16:
                seconds, nanoseconds = struct.unpack_from("qq", value)
                now = seconds + nanoseconds * 1e-9 - wall_minus_monotonic
        if len(data) < FRAME_HEADER.size:
            continue  # the ARP primer
        sender, seq, _, count, _ = FRAME_HEADER.unpack_from(data)
        entry = packets.setdefault((sender, seq), [0, count, now])
        entry[0] += 1
        entry[2] = max(entry[2], now)
    # A packet arrived when its last frame did; one with a frame missing never arrived.
    arrivals = [(s, q, t) for (s, q), (seen, count, t) in packets.items() if seen == count]
    Path(args.out).write_text(json.dumps({"arrivals": arrivals}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m v2x.netns send|receive`: the two traffic ends, run inside namespaces."""
    parser = argparse.ArgumentParser(prog="python -m v2x.netns")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("send")
    p.add_argument("--dest", required=True, help="HOST:PORT of the receiver")
    p.add_argument("--schedule", required=True, help="Schedule JSON file")
    p.add_argument("--sender", type=int, required=True, help="which vehicle (1-based)")
    p.add_argument("--start", type=float, required=True, help="time.monotonic() of t = 0")
    p.add_argument("--out", required=True)
    p.set_defaults(run=_sender)
    p = sub.add_parser("receive")
    p.add_argument("--port", type=int, default=PORT)
    p.add_argument("--until", type=float, required=True, help="time.monotonic() to stop at")
    p.add_argument("--out", required=True)
    p.set_defaults(run=_receiver)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
