"""Channel benchmark: shaper speed, forwarding over real Zenoh, latency, saturation, drop policies.

python -m bench.channel_bench --out DIR [--quick]

Processes on loopback: a Zenoh router, the channel (a client of it) and a vehicle process
publishing; this process is the ego that receives. Targets: the channel forwards at least
10,000 packets/s, adds at most 2 ms (p50) beyond the radio model's own delay, and at
saturation delivers within 1 % of the cap. The drop-policy comparison runs the shaper alone
under a simulated clock (the channel runs the same code), so it is exact and repeatable.
"""

from __future__ import annotations

import argparse
import gc
import json
import multiprocessing as mp
import os
import platform
import random
import shutil
import struct
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from v2x.channel import run_channel
from v2x.shaper import Shaper, ShaperConfig, on_air_size
from v2x.transport import (
    CHANNEL_ID,
    alive_key,
    declare_data_publisher,
    free_endpoint,
    open_session,
    run_router,
    rx_all,
    tx_key,
)

RUN = "bench"
HEADER = struct.Struct(">Id")  # sequence number, send time (time.monotonic())
TARGET_FORWARD_PPS = 10_000
TARGET_ADDED_LATENCY_P50_S = 0.002
TARGET_SATURATION_ERROR = 0.01


# ---------------------------------------------------------------- shaper core (no I/O)


def shaper_core(packets: int) -> dict[str, float]:
    """Offers + departures per second of CPU, at 1.5 x overload (drops on every path)."""
    results = {}
    for mode, policy in [("shared", "tail"), ("shared", "oldest-of-sender")]:
        config = ShaperConfig(mode=mode, drop_policy=policy)
        rng = random.Random(0)
        senders = [str(i) for i in range(24)]
        # Mean 1900 payload bytes (2 frames, 2000 on air) every 1.5 ms: 1.5 x 900 kB/s.
        traffic = [
            (i * 0.0015, rng.choice(senders), rng.randrange(800, 3000)) for i in range(packets)
        ]
        shaper = Shaper(config)
        # The traffic list is the bench's, not the channel's: keep the garbage collector
        # from scanning its 300,000 tuples over and over while the shaper is timed.
        gc.collect()
        gc.freeze()
        start = time.perf_counter()
        for i, (t, sender, size) in enumerate(traffic):
            shaper.offer(i, sender, size, t)
            if i % 8 == 0:  # the channel collects after every batch of arrivals
                shaper.departures(t)
        shaper.departures(traffic[-1][0] + 60)
        seconds = time.perf_counter() - start
        gc.unfreeze()
        results[f"{mode}/{policy}"] = packets / seconds
    return results


# ---------------------------------------------------------------- drop policies (simulated)


def age_of_information(
    generated: dict[str, list[float]],
    delivered: dict[str, list[tuple[float, float]]],
    start: float,
    end: float,
    step: float = 0.001,
) -> np.ndarray:
    """Ages (s) sampled every `step` for every sender: now - newest generation delivered."""
    grid = np.arange(start, end, step)
    ages = []
    for sender in generated:
        pairs = sorted(delivered.get(sender, []))  # (delivered_time, generation_time)
        if not pairs:  # nothing ever delivered: as old as the sender's first packet
            ages.append(grid - generated[sender][0])
            continue
        times = np.array([p[0] for p in pairs])
        newest = np.maximum.accumulate(np.array([p[1] for p in pairs]))
        index = np.searchsorted(times, grid, side="right") - 1
        # Before the first delivery the age counts from the sender's first generation.
        known = np.where(index >= 0, newest[np.maximum(index, 0)], generated[sender][0])
        ages.append(grid - known)
    return np.concatenate(ages)


def drop_policy_run(
    policy: str,
    load: float,
    seconds: float,
    queue_limit_bytes: int = 256 * 1024,
    jitter_s: float = 0.01,
    seed: int = 0,
) -> dict[str, Any]:
    """24 vehicles at 10 Hz on the shared medium, packet sizes drawn to give `load` x cap.

    Each vehicle keeps its own phase; each packet leaves up to `jitter_s` late (encoding
    time varies), which keeps vehicles from locking into the same place in the queue.
    """
    config = ShaperConfig(drop_policy=policy, queue_limit_bytes=queue_limit_bytes)
    rng = random.Random(seed)
    vehicles, hz = 24, 10
    mean_on_air = load * config.rate_bytes_per_s / (vehicles * hz)
    traffic = []
    for v in range(vehicles):
        phase = rng.random() / hz
        for k in range(int(seconds * hz)):
            size = max(0, int(rng.uniform(0.4, 1.6) * mean_on_air))
            traffic.append((phase + k / hz + rng.uniform(0, jitter_s), str(v), size))
    traffic.sort()
    shaper = Shaper(config)
    generated: dict[str, list[float]] = {str(v): [] for v in range(vehicles)}
    departures = []
    for i, (t, sender, size) in enumerate(traffic):
        generated[sender].append(t)
        shaper.offer(i, sender, size, t)
        departures += shaper.departures(t)
    departures += shaper.departures(seconds + 60)
    delivered: dict[str, list[tuple[float, float]]] = {}
    for d in departures:
        if not d.lost:
            delivered.setdefault(d.sender, []).append((d.delivered_time, d.arrival_time))
    warmup = 2.0  # let the queue fill before measuring
    ages = age_of_information(generated, delivered, warmup, seconds)
    at_delivery = [d.delivered_time - d.arrival_time for d in departures if d.arrival_time > warmup]
    per_sender = [
        shaper.stats.per_sender[s].delivered_packets / shaper.stats.per_sender[s].offered_packets
        for s in generated
    ]
    offered_on_air = sum(on_air_size(size) for _, _, size in traffic) / seconds
    return {
        "policy": policy,
        "queue_limit_bytes": queue_limit_bytes,
        "load": offered_on_air / config.rate_bytes_per_s,
        "delivered_ratio": shaper.stats.delivered_packets / shaper.stats.offered_packets,
        "delivered_bytes_ratio": shaper.stats.delivered_bytes / shaper.stats.offered_bytes,
        "worst_sender_delivered_ratio": min(per_sender),
        "aoi_p50_s": float(np.percentile(ages, 50)),
        "aoi_mean_s": float(ages.mean()),
        "aoi_p95_s": float(np.percentile(ages, 95)),
        "age_at_delivery_p50_s": float(np.percentile(at_delivery, 50)),
    }


# ---------------------------------------------------------------- real Zenoh processes


def _router_main(endpoint: str, stop: Any) -> None:
    run_router([endpoint], stop)


def _channel_main(endpoint: str, config: dict[str, Any], stop: Any, log: str | None) -> None:
    run_channel(RUN, ShaperConfig.from_dict(config), [endpoint], stop, event_log=log)


def _vehicles_main(
    endpoint: str, senders: int, size: int, hz: float, count: int, paced: bool
) -> None:
    """Publish `count` packets round-robin over `senders` vehicles at `hz` in total (or as
    fast as possible when not paced), each stamped with its sequence number and send time."""
    session = open_session("client", connect=[endpoint])
    try:
        publishers = [declare_data_publisher(session, tx_key(RUN, f"v{v}")) for v in range(senders)]
        deadline = time.monotonic() + 10
        while not all(p.matching_status.matching for p in publishers):
            if time.monotonic() > deadline:
                raise RuntimeError("the channel never subscribed")
            time.sleep(0.01)
        filler = bytes(max(0, size - HEADER.size))
        start = time.monotonic()
        for i in range(count):
            if paced:
                delay = start + i / hz - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            publishers[i % senders].put(HEADER.pack(i, time.monotonic()) + filler)
        time.sleep(0.2)  # let the last puts leave before closing
    finally:
        session.close()


@dataclass
class Received:
    time: float
    sender: str
    seq: int
    sent: float
    size: int


class Rig:
    """Router, channel and ego (this process) for one measurement; a context manager."""

    def __init__(self, config: ShaperConfig, scratch: Path, log: bool = True) -> None:
        self.context = mp.get_context("spawn")  # never fork a process that runs Zenoh
        self.endpoint = free_endpoint()
        self.log = scratch / f"events-{time.monotonic_ns()}.jsonl" if log else None
        self.config = config
        self.received: list[Received] = []
        self.lock = threading.Lock()

    def __enter__(self) -> Rig:
        ctx = self.context
        self.router_stop, self.channel_stop = ctx.Event(), ctx.Event()
        self.router = ctx.Process(target=_router_main, args=(self.endpoint, self.router_stop))
        self.router.start()
        self.session = open_session("client", connect=[self.endpoint])
        alive = threading.Event()
        watcher = self.session.liveliness().declare_subscriber(
            alive_key(RUN, CHANNEL_ID), lambda sample: alive.set(), history=True
        )
        self.session.declare_subscriber(rx_all(RUN), self._on_rx)
        self.channel = ctx.Process(
            target=_channel_main,
            args=(
                self.endpoint,
                self.config.to_dict(),
                self.channel_stop,
                self.log and str(self.log),
            ),
        )
        self.channel.start()
        if not alive.wait(20):
            raise RuntimeError("channel did not come up")
        watcher.undeclare()
        return self

    def _on_rx(self, sample) -> None:
        now = time.monotonic()
        payload = sample.payload.to_bytes()
        seq, sent = HEADER.unpack_from(payload)
        with self.lock:
            self.received.append(Received(now, str(sample.key_expr), seq, sent, len(payload)))

    def vehicles(self, senders: int, size: int, hz: float, count: int, paced: bool = True) -> None:
        process = self.context.Process(
            target=_vehicles_main, args=(self.endpoint, senders, size, hz, count, paced)
        )
        process.start()
        process.join(timeout=300)
        if process.exitcode != 0:
            process.kill()
            raise RuntimeError(f"vehicle process failed ({process.exitcode})")

    def wait_for(self, count: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while len(self.received) < count and time.monotonic() < deadline:
            time.sleep(0.01)

    def __exit__(self, *exc: object) -> None:
        self.channel_stop.set()
        self.channel.join(timeout=10)
        self.session.close()
        self.router_stop.set()
        self.router.join(timeout=10)
        for process in (self.channel, self.router):
            if process.is_alive():
                process.kill()
                process.join()

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.log.read_text().splitlines()]


def forwarding_rate(scratch: Path, count: int, log: bool = True) -> dict[str, Any]:
    """Small packets as fast as one vehicle process can put them; the radio is not the limit.

    The rate is what the ego sees, first packet to last, so it includes every hop.
    """
    config = ShaperConfig(rate_bps=1e11, depth_bytes=10**9, queue_limit_bytes=10**9)
    with Rig(config, scratch, log=log) as rig:
        rig.vehicles(senders=8, size=64, hz=0, count=count, paced=False)
        rig.wait_for(count, timeout=60)
    got = sorted(r.time for r in rig.received)
    sent = sorted(r.sent for r in rig.received)
    return {
        "packets": count,
        "event_log": log,
        "received": len(got),
        "publisher_pps": (len(sent) - 1) / (sent[-1] - sent[0]),
        "forwarded_pps": (len(got) - 1) / (got[-1] - got[0]),
        "lost": count - len(got),
    }


def latency(scratch: Path, senders: int, size: int, hz: float, seconds: float) -> dict[str, Any]:
    """End-to-end delay minus the radio model's delay (delivered - arrival in its log)."""
    count = int(senders * hz * seconds)
    with Rig(ShaperConfig(), scratch) as rig:
        rig.vehicles(senders=senders, size=size, hz=senders * hz, count=count)
        rig.wait_for(count, timeout=10)
    events = rig.events()
    delivered: dict[str, list[dict[str, Any]]] = {}
    for event in events:
        if event["event"] == "delivered":
            delivered.setdefault(event["sender"], []).append(event)
    received: dict[str, list[Received]] = {}
    for r in rig.received:
        received.setdefault(r.sender.rsplit("/", 1)[-1], []).append(r)
    added, model, hop_in, hop_out = [], [], [], []
    for sender, got in received.items():
        got.sort(key=lambda r: r.seq)  # FIFO per sender: the k-th received is the k-th delivered
        for r, e in zip(got, delivered[sender]):
            model_delay = e["delivered"] - e["arrival"]
            model.append(model_delay)
            added.append(r.time - r.sent - model_delay)
            hop_in.append(e["arrival"] - r.sent)
            hop_out.append(r.time - e["published"])

    def pct(values: list[float], q: float) -> float:
        return float(np.percentile(values, q))

    return {
        "senders": senders,
        "size": size,
        "hz_per_sender": hz,
        "packets": count,
        "received": len(rig.received),
        "model_delay_p50_s": pct(model, 50),
        "added_p50_s": pct(added, 50),
        "added_p90_s": pct(added, 90),
        "added_p99_s": pct(added, 99),
        "hop_in_p50_s": pct(hop_in, 50),
        "hop_out_p50_s": pct(hop_out, 50),
    }


def saturation(scratch: Path, seconds: float) -> dict[str, float]:
    """Offer 2 x the cap; measure what the ego receives on air per second, past the burst."""
    config = ShaperConfig()
    size, hz = 1000, 2 * config.rate_bytes_per_s / on_air_size(1000)
    with Rig(config, scratch) as rig:
        rig.vehicles(senders=4, size=size, hz=hz, count=int(hz * seconds))
        time.sleep(0.5)
    times = sorted((r.time, on_air_size(r.size)) for r in rig.received)
    sent_end = max(r.sent for r in rig.received)
    window = [(t, b) for t, b in times if times[0][0] + 0.5 <= t <= sent_end]
    measured = sum(b for _, b in window[1:]) / (window[-1][0] - window[0][0])
    return {
        "offered_bps": 8 * hz * on_air_size(size),
        "cap_bps": config.rate_bps,
        "delivered_on_air_bps": 8 * measured,
        "relative_error": measured / config.rate_bytes_per_s - 1,
        "window_s": window[-1][0] - window[0][0],
    }


# ---------------------------------------------------------------- report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="shorter runs (about 30 s)")
    args = parser.parse_args(argv)
    quick = args.quick
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}"
    )
    scratch = Path(tempfile.mkdtemp(prefix="v2x-channel-bench-"))
    try:
        core = shaper_core(50_000 if quick else 300_000)
        forward = forwarding_rate(scratch, 20_000 if quick else 100_000)
        forward_nolog = forwarding_rate(scratch, 20_000 if quick else 100_000, log=False)
        light = latency(scratch, senders=4, size=200, hz=50, seconds=2 if quick else 5)
        loaded = latency(scratch, senders=10, size=6000, hz=10, seconds=2 if quick else 5)
        saturated = saturation(scratch, seconds=3 if quick else 8)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    sim_seconds = 20 if quick else 60
    policies = [
        drop_policy_run(policy, load, sim_seconds, queue_limit_bytes=queue)
        for queue in (256 * 1024, 64 * 1024)
        for load in (0.8, 1.5, 3.0)
        for policy in ("tail", "oldest-of-sender")
    ]
    result = {
        "shaper_core_pps": core,
        "forwarding": forward,
        "forwarding_without_event_log": forward_nolog,
        "latency_light": light,
        "latency_loaded": loaded,
        "saturation": saturated,
        "drop_policies": policies,
        "targets": {
            "forwarded_pps": TARGET_FORWARD_PPS,
            "added_latency_p50_s": TARGET_ADDED_LATENCY_P50_S,
            "saturation_relative_error": TARGET_SATURATION_ERROR,
        },
    }
    ok = {
        "forwarding": forward["forwarded_pps"] >= TARGET_FORWARD_PPS and forward["lost"] == 0,
        "latency": max(light["added_p50_s"], loaded["added_p50_s"]) <= TARGET_ADDED_LATENCY_P50_S,
        "saturation": abs(saturated["relative_error"]) <= TARGET_SATURATION_ERROR,
    }
    result["pass"] = ok
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "channel.json").write_text(json.dumps(result, indent=2))

    print("\nmeasure                                   value        target")
    for name, pps in core.items():
        print(f"shaper core {name:<29} {pps:>9,.0f}/s")
    print(
        f"{'channel forwarding, 64 B packets':<41} {forward['forwarded_pps']:>9,.0f}/s  "
        f">= {TARGET_FORWARD_PPS:,}/s  (publisher {forward['publisher_pps']:,.0f}/s, "
        f"{forward['received']}/{forward['packets']} received)"
    )
    print(f"{'  ... without the event log':<41} {forward_nolog['forwarded_pps']:>9,.0f}/s")
    for label, lat in (("4 x 50 Hz x 200 B", light), ("10 x 10 Hz x 6 kB", loaded)):
        print(
            f"added latency p50, {label:<22} {lat['added_p50_s'] * 1e3:>7.2f} ms  <= 2 ms  "
            f"(p90 {lat['added_p90_s'] * 1e3:.2f}, p99 {lat['added_p99_s'] * 1e3:.2f} ms; "
            f"radio model p50 {lat['model_delay_p50_s'] * 1e3:.2f} ms)"
        )
    print(
        f"{'saturation: delivered / cap - 1':<41} {saturated['relative_error'] * 100:>+8.2f} %  "
        f"within 1 %  ({saturated['delivered_on_air_bps'] / 1e6:.3f} of "
        f"{saturated['cap_bps'] / 1e6:.1f} Mbit/s on air)"
    )
    print(
        f"\ndrop policy: shared medium, 24 vehicles x 10 Hz (0-10 ms send jitter), "
        f"{sim_seconds} s simulated"
    )
    print(
        "queue   load  policy            delivered pkts  bytes  worst sender  "
        "AoI p50  AoI p95  age at delivery p50"
    )
    for p in policies:
        print(
            f"{p['queue_limit_bytes'] // 1024:3d} kB  {p['load']:4.2f}  {p['policy']:<16}  "
            f"{p['delivered_ratio']:14.3f}  {p['delivered_bytes_ratio']:5.3f}  "
            f"{p['worst_sender_delivered_ratio']:12.3f}  {p['aoi_p50_s'] * 1e3:4.0f} ms  "
            f"{p['aoi_p95_s'] * 1e3:4.0f} ms  {p['age_at_delivery_p50_s'] * 1e3:15.0f} ms"
        )
    print(
        f"\nwrote {out / 'channel.json'}; "
        + ", ".join(f"{k}: {'ok' if v else 'MISSED'}" for k, v in ok.items())
    )
    return 0 if all(ok.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
