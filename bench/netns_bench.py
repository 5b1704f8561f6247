"""The project's shaper against Linux tbf, on the same traffic.

python -m bench.netns_bench --out DIR [--quick]

For each case (vehicles, load, mode) one schedule of datagrams (v2x.netns.Schedule:
vehicle-like, 10 Hz per vehicle, own phase, 0 to 10 ms late, sizes +-30 % around the mean
that gives the load) goes through three shapers:

- model: v2x.shaper.Shaper alone under the schedule's own clock (exact, no I/O);
- channel: the project's channel process over real Zenoh on loopback (router, channel, a
  publisher process sending the schedule, this process receiving), i.e. the emulator;
- tbf: UDP from vehicle network namespaces through `tc tbf` (v2x.netns.Lab).

All three are configured alike: rate, burst = depth, queue limit, and the framing of
Ethernet over 1420-byte-MTU links (1400 bytes per frame, 34 bytes of headers per frame,
v2x.netns.matching_shaper_config). Figures: delivered share of packets, goodput (bytes of
delivered packets, counted with their frame headers, per second after the first second),
the busiest 1 s window, and the latency from send to arrival. Writes DIR/netns.json and
DIR/netns.png, prints the machine and a table. Skips (exit 0, with the reason) where
namespaces are unavailable.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import queue
import signal
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from v2x.netns import (
    Lab,
    LabConfig,
    Record,
    Schedule,
    matching_shaper_config,
    on_wire_size,
    run_traffic,
    unavailable_reason,
)

RUN = "netnsbench"
HEADER = struct.Struct("<IId")  # channel packets: vehicle, seq, send time (time.monotonic())
HZ = 10.0
RATE_BPS = 7.2e6
DRAIN_S = 1.5  # receivers keep listening this long after the last send
WARMUP_S = 1.0  # goodput is measured from here on


@dataclass
class Case:
    name: str
    vehicles: int
    load: float  # offered on-wire bytes / rate (of each radio, in per-sender mode)
    mode: str
    rate_bps: float = RATE_BPS


CASES = [
    Case("shared 8 x 10 Hz, load 0.8", 8, 0.8, "shared"),
    Case("shared 8 x 10 Hz, load 1.5", 8, 1.5, "shared"),
    # A radio of one's own at 7.2 Mbit/s needs 10 Hz packets beyond UDP's 64 KB to be
    # overloaded; at 2 Mbit/s 1.5 x is 37.5 kB per packet.
    Case("per-sender 2 x 10 Hz at 2 Mbit/s, load 1.5", 2, 1.5, "per-sender", 2e6),
]


def schedule_for(case: Case, duration_s: float, seed: int = 0) -> Schedule:
    share = 1 if case.mode == "per-sender" else case.vehicles
    per_packet = case.load * case.rate_bps / 8 / HZ / share  # on-wire bytes
    frames = max(1, round(per_packet / 1434))
    mean = int(per_packet - frames * 34)
    return Schedule.vehicles_at(case.vehicles, HZ, mean, duration_s, seed=seed)


# ------------------------------------------------------------------ the three shapers


def through_model(schedule: Schedule, lab: LabConfig) -> list[Record]:
    from v2x.shaper import Shaper

    shaper = Shaper(matching_shaper_config(lab))
    offers = schedule.in_order()
    records: dict[int, Record] = {}
    for i, (t, k, seq, size) in enumerate(offers):
        records[i] = Record(k, seq, size, t, None)
        shaper.offer(i, str(k), size, t)
        for d in shaper.departures(t):
            records[d.packet_id].arrived = d.delivered_time
    for d in shaper.departures(offers[-1][0] + 3600):
        records[d.packet_id].arrived = d.delivered_time
    return list(records.values())


def _router(endpoint: str, stop: Any) -> None:
    from v2x.transport import run_router

    run_router([endpoint], stop)


def _channel(endpoint: str, config: Any, stop: Any, ready: Any) -> None:
    from v2x.channel import run_channel

    run_channel(RUN, config, [endpoint], stop, ready=ready)


def _publisher(endpoint: str, schedule_json: str, start: float) -> None:
    """Publishes the schedule on v2x/<run>/tx/<k>; payload = header, padded to the size."""
    from v2x.transport import declare_data_publisher, open_session, tx_key

    schedule = Schedule.from_json(schedule_json)
    session = open_session("client", connect=[endpoint])
    try:
        publishers = {
            k: declare_data_publisher(session, tx_key(RUN, str(k))) for k in schedule.packets
        }
        offers = schedule.in_order()
        filler = bytes(max(s for *_, s in offers))
        for t, k, seq, size in offers:
            wait = start + t - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            payload = HEADER.pack(k, seq, time.monotonic())
            publishers[k].put(payload + filler[: size - len(payload)])
    finally:
        session.close()


def through_channel(schedule: Schedule, lab: LabConfig, duration_s: float) -> list[Record]:
    """The emulator's channel: router, channel and publisher as processes; we receive."""
    from v2x.transport import free_endpoint, open_session, rx_all

    ctx = mp.get_context("spawn")
    endpoint = free_endpoint()
    router_stop, channel_stop, ready = ctx.Event(), ctx.Event(), ctx.Event()
    processes = [ctx.Process(target=_router, args=(endpoint, router_stop))]
    processes[0].start()
    arrivals: queue.SimpleQueue[tuple[float, bytes]] = queue.SimpleQueue()
    session = None
    try:
        config = matching_shaper_config(lab)
        channel = ctx.Process(target=_channel, args=(endpoint, config, channel_stop, ready))
        channel.start()
        processes.append(channel)
        if not ready.wait(30):
            raise RuntimeError("the channel did not start")
        session = open_session("client", connect=[endpoint])
        session.declare_subscriber(
            rx_all(RUN),
            lambda s: arrivals.put((time.monotonic(), s.payload.to_bytes()[: HEADER.size])),
        )
        time.sleep(0.3)  # let the subscription reach the router
        start = time.monotonic() + 2.0  # the publisher must import and connect first
        publisher = ctx.Process(target=_publisher, args=(endpoint, schedule.to_json(), start))
        publisher.start()
        processes.append(publisher)
        publisher.join(timeout=start + duration_s + 30 - time.monotonic())
        time.sleep(max(0.0, start + duration_s + DRAIN_S - time.monotonic()))
    finally:
        channel_stop.set()
        router_stop.set()
        if session is not None:
            session.close()
        for process in reversed(processes):
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
                process.join(timeout=5)
    got: dict[tuple[int, int], float] = {}
    sent_at: dict[tuple[int, int], float] = {}
    while not arrivals.empty():
        t, head = arrivals.get()
        k, seq, sent = HEADER.unpack(head)
        got[(k, seq)] = t
        sent_at[(k, seq)] = sent
    records = []
    for k, packets in schedule.packets.items():
        for seq, (t, size) in enumerate(packets):
            key = (k, seq)
            sent = sent_at.get(key, start + t)
            records.append(
                Record(k, seq, size, sent - start, got[key] - start if key in got else None)
            )
    return records


def through_tbf(schedule: Schedule, lab_config: LabConfig, duration_s: float) -> list[Record]:
    with Lab(lab_config) as lab:
        records, info = run_traffic(lab, schedule, duration_s, drain_s=DRAIN_S)
        stats = lab.qdisc_stats()
    start = info["start"]
    for r in records:
        r.sent -= start
        r.arrived = None if r.arrived is None else r.arrived - start
    print(f"    tbf: {' '.join(stats.split())}")
    return records


# ------------------------------------------------------------------ figures


def summarize(records: list[Record], schedule: Schedule, duration_s: float) -> dict[str, Any]:
    delivered = [r for r in records if r.arrived is not None]
    planned = {(k, seq): t for t, k, seq, _ in schedule.in_order()}
    late = np.array([r.sent - planned[(r.sender, r.seq)] for r in records]) * 1e3
    steady = [r for r in delivered if WARMUP_S <= r.arrived < duration_s]
    latency = np.array([r.arrived - r.sent for r in delivered]) * 1e3
    times = sorted((r.arrived, on_wire_size(r.size)) for r in delivered)
    best = lo = total = 0
    for hi in range(len(times)):
        total += times[hi][1]
        while times[hi][0] - times[lo][0] >= 1.0:
            total -= times[lo][1]
            lo += 1
        best = max(best, total)
    pct = (lambda q: float(np.percentile(latency, q))) if len(latency) else (lambda q: None)
    return {
        "offered": len(records),
        "delivered": len(delivered),
        "delivered_share": len(delivered) / max(1, len(records)),
        "goodput_bps": 8 * sum(on_wire_size(r.size) for r in steady) / (duration_s - WARMUP_S),
        "max_window_bps": 8 * best,
        "latency_ms": {"p50": pct(50), "p95": pct(95), "p99": pct(99), "max": pct(100)},
        # How late the senders sent, against the schedule (0 for the model): a late
        # sender bunches its packets, which queue behind each other.
        "send_late_ms": {q: float(np.percentile(late, n)) for q, n in (("p50", 50), ("p99", 99))},
    }


def throughput_series(records: list[Record], duration_s: float, bin_s: float = 0.25) -> list[float]:
    bins = np.zeros(int(np.ceil((duration_s + DRAIN_S) / bin_s)))
    for r in records:
        if r.arrived is not None and 0 <= r.arrived < len(bins) * bin_s:
            bins[int(r.arrived / bin_s)] += on_wire_size(r.size)
    return (8 * bins / bin_s).tolist()


def plot(results: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(11, 3.2 * len(results)), squeeze=False)
    for row, result in zip(axes, results):
        for method, data in result["methods"].items():
            series = np.array(data["series_bps"]) / 1e6
            row[0].step(np.arange(len(series)) * 0.25, series, where="post", label=method)
            lat = np.sort(np.array(data["latencies_ms"]))
            if len(lat):
                row[1].plot(lat, np.arange(1, len(lat) + 1) / len(lat), label=method)
        capacity = result["rate_bps"] * result["radios"] / 1e6
        row[0].axhline(capacity, color="k", lw=0.8, ls="--", label="capacity")
        row[0].set(title=result["case"], xlabel="s", ylabel="Mbit/s (250 ms bins)")
        row[1].set(title="latency, send to arrival", xlabel="ms", ylabel="CDF")
        row[0].legend(fontsize=8)
        row[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} ms"


def machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average": os.getloadavg(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="directory for netns.json and netns.png")
    parser.add_argument("--quick", action="store_true", help="3 s per case instead of 10")
    args = parser.parse_args(argv)
    reason = unavailable_reason()
    if reason:
        print(f"netns bench skipped: {reason}")
        return 0
    # SIGTERM ends the bench through the normal exits, so the namespaces are deleted.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    duration = 3.0 if args.quick else 10.0
    info = machine()
    print(f"machine: {info}")
    results = []
    for case in CASES:
        lab = LabConfig(vehicles=case.vehicles, rate_bps=case.rate_bps, mode=case.mode)
        schedule = schedule_for(case, duration)
        print(f"{case.name}: offered {schedule.offered_bps(duration) / 1e6:.2f} Mbit/s on wire")
        methods = {}
        for method, records in (
            ("model", through_model(schedule, lab)),
            ("channel", through_channel(schedule, lab, duration)),
            ("tbf", through_tbf(schedule, lab, duration)),
        ):
            summary = summarize(records, schedule, duration)
            summary["series_bps"] = throughput_series(records, duration)
            summary["latencies_ms"] = [
                1e3 * (r.arrived - r.sent) for r in records if r.arrived is not None
            ]
            methods[method] = summary
        offered = schedule.offered_bps(duration)
        radios = case.vehicles if case.mode == "per-sender" else 1
        result = {"case": case.name, "rate_bps": case.rate_bps, "radios": radios}
        result["offered_bps"] = offered
        results.append({**result, "methods": methods})
    lines = [
        "| case | shaper | delivered | goodput Mbit/s | busiest 1 s | latency p50 | p95 | p99 "
        "| sent late p99 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for result in results:
        for method, m in result["methods"].items():
            lat = m["latency_ms"]
            lines.append(
                f"| {result['case']} | {method} | {m['delivered_share']:.3f} | "
                f"{m['goodput_bps'] / 1e6:.3f} | {m['max_window_bps'] / 1e6:.3f} | "
                f"{_ms(lat['p50'])} | {_ms(lat['p95'])} | {_ms(lat['p99'])} | "
                f"{_ms(m['send_late_ms']['p99'])} |"
            )
    table = "\n".join(lines)
    print(table)
    compact = [
        {
            **r,
            "methods": {
                k: {x: y for x, y in v.items() if x != "latencies_ms"}
                for k, v in r["methods"].items()
            },
        }
        for r in results
    ]
    (out / "netns.json").write_text(
        json.dumps(
            {"machine": info, "duration_s": duration, "rate_bps": RATE_BPS, "results": compact},
            indent=2,
        )
    )
    plot(results, out / "netns.png")
    print(f"wrote {out / 'netns.json'} and {out / 'netns.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
