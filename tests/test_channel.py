"""The channel process body over real Zenoh on loopback (channel in a thread)."""

from __future__ import annotations

import json
import multiprocessing as mp
import random
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import wait_until

import codec
from codec.envelope import Signer
from nope.graph import ObservationGraph
from v2x.channel import run_channel
from v2x.identity import issue
from v2x.shaper import ShaperConfig, on_air_size
from v2x.transport import (
    declare_data_publisher,
    free_endpoint,
    open_session,
    run_router,
    rx_all,
    tx_key,
)
from v2x.trust import verifier_for


@dataclass
class Harness:
    """A router, a channel and one client session for the test's vehicles and egos."""

    endpoint: str
    log: Path
    session: Any = None
    received: list[tuple[float, str, bytes, bytes | None]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)

    def on_rx(self, sample) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        self.received.append(
            (time.monotonic(), str(sample.key_expr), sample.payload.to_bytes(), attachment)
        )

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.log.read_text().splitlines()]


@pytest.fixture
def start_channel(tmp_path) -> Iterator:
    """start_channel(config) -> Harness; everything is stopped and joined afterwards."""
    stops: list[threading.Event] = []
    threads: list[threading.Thread] = []
    sessions = []

    def start(config: ShaperConfig, verifier=None) -> Harness:
        harness = Harness(free_endpoint(), tmp_path / "events.jsonl")
        router_stop, channel_stop, ready = threading.Event(), threading.Event(), threading.Event()
        stops.extend([channel_stop, router_stop])  # channel first, then its router
        router = threading.Thread(target=run_router, args=([harness.endpoint], router_stop))

        def channel_body() -> None:
            harness.stats.update(
                run_channel(
                    "t",
                    config,
                    [harness.endpoint],
                    channel_stop,
                    event_log=harness.log,
                    ready=ready,
                    verifier=verifier,
                )
            )

        channel = threading.Thread(target=channel_body)
        threads.extend([channel, router])
        router.start()
        channel.start()
        assert ready.wait(10)
        harness.session = open_session("client", connect=[harness.endpoint])
        sessions.append(harness.session)
        harness.session.declare_subscriber(rx_all("t"), harness.on_rx)

        def stop() -> dict[str, Any]:
            channel_stop.set()
            channel.join(timeout=10)
            return harness.stats

        harness.stop = stop
        return harness

    try:
        yield start
    finally:
        for session in sessions:
            session.close()
        for stop in stops:
            stop.set()
        for thread in threads:
            thread.join(timeout=10)
            assert not thread.is_alive()


def publisher_for(harness: Harness, vehicle: str):
    publisher = declare_data_publisher(harness.session, tx_key("t", vehicle))
    assert wait_until(lambda: publisher.matching_status.matching)
    return publisher


def max_in_window(times_and_bytes: list[tuple[float, int]], window: float) -> int:
    """Most bytes in any window [t, t + window] that opens at one of the times."""
    best, j, total = 0, 0, 0
    for i, (t, _) in enumerate(times_and_bytes):
        if i > 0:
            total -= times_and_bytes[i - 1][1]
        j = max(j, i)
        while j < len(times_and_bytes) and times_and_bytes[j][0] <= t + window:
            total += times_and_bytes[j][1]
            j += 1
        best = max(best, total)
    return best


def test_overload_is_shaped_to_the_cap(start_channel):
    config = ShaperConfig()  # 7.2 Mbit/s shared, 2 x 1450-byte bucket
    harness = start_channel(config)
    publisher = publisher_for(harness, "v1")
    size, hz, seconds = 1000, 1800, 2.0  # 1050 bytes on air at 1800/s: 2.1 x the cap
    sent = []
    start = time.monotonic()
    for i in range(int(hz * seconds)):
        delay = start + i / hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        payload = i.to_bytes(4, "big") + bytes(size - 4)
        publisher.put(payload)
        sent.append(payload)
    time.sleep(0.5)  # let the 256 KB queue drain (0.3 s at the cap)
    stats = harness.stop()

    rate = config.rate_bytes_per_s
    depth = config.depth_bytes
    delivered = [e for e in harness.events() if e["event"] == "delivered"]
    assert len(delivered) == stats["delivered_packets"] == len(harness.received)
    # The radio model's own times obey the bucket exactly.
    on_air = [(e["departure"], on_air_size(e["bytes"])) for e in delivered]
    assert max_in_window(on_air, 1.0) <= rate * 1.0 + depth + 1e-6
    # What the ego sees obeys it too, past the first burst, give or take thread scheduling
    # (a loop woken 10 ms late delivers 10 ms worth at once: 1 % of a 1 s window).
    first = harness.received[0][0]
    seen = [(t, on_air_size(len(p))) for t, _, p, _ in harness.received if t > first + 0.3]
    assert max_in_window(seen, 1.0) <= 1.03 * rate * 1.0 + depth
    # ...and the channel is not slower than the cap either.
    steady = sum(b for _, b in seen[1:]) / (seen[-1][0] - seen[0][0])
    assert steady == pytest.approx(rate, rel=0.05)
    # Payloads arrive unchanged, in order, a subset of those sent.
    payloads = [p for _, _, p, _ in harness.received]
    indices = [int.from_bytes(p[:4], "big") for p in payloads]
    assert indices == sorted(indices) and all(payloads[k] == sent[i] for k, i in enumerate(indices))
    assert stats["offered_packets"] == len(sent)
    assert stats["drops"]["queue"] > 0
    assert stats["offered_packets"] == (
        stats["delivered_packets"] + stats["drops"]["queue"] + stats["pending_at_stop"]
    )


def test_garbage_payloads_are_forwarded_and_counted(start_channel):
    harness = start_channel(ShaperConfig())
    rng = random.Random(4)
    payloads = [b"", b"\x00", rng.randbytes(1399), rng.randbytes(1401), rng.randbytes(100_000)]
    publisher = publisher_for(harness, "v1")
    for payload in payloads:
        publisher.put(payload, attachment=b"meta")
    nested = declare_data_publisher(harness.session, "v2x/t/tx/odd/name")
    nested.put(b"nested")
    harness.session.delete(tx_key("t", "v1"))  # a delete has no payload: ignored
    assert wait_until(lambda: len(harness.received) == len(payloads) + 1)
    stats = harness.stop()
    from_v1 = [(p, a) for _, key, p, a in harness.received if key == "v2x/t/rx/v1"]
    assert from_v1 == [(p, b"meta") for p in payloads]
    assert [p for _, key, p, _ in harness.received if key == "v2x/t/rx/odd/name"] == [b"nested"]
    assert stats["ignored_samples"] == 1
    assert stats["per_sender"]["v1"]["delivered_bytes"] == sum(map(len, payloads))
    assert stats["per_sender"]["odd/name"]["delivered_packets"] == 1
    events = harness.events()
    assert events[0]["event"] == "start" and events[-1]["event"] == "stats"
    assert sum(e["event"] == "offered" for e in events) == len(payloads) + 1
    # One log format for every process: run seconds (here since the channel started).
    assert all(e["proc"] == "channel" and 0 <= e["t"] < 60 for e in events)
    for e in (e for e in events if e["event"] == "delivered"):
        assert e["arrival"] <= e["departure"] <= e["delivered"] <= e["published"] == e["t"]


def test_delay_and_loss_through_the_channel(start_channel):
    harness = start_channel(ShaperConfig(delay_s=0.2, loss=0.5, seed=1))
    publisher = publisher_for(harness, "v1")
    sent_at = {}
    for i in range(40):
        sent_at[i] = time.monotonic()
        publisher.put(i.to_bytes(2, "big"))
    time.sleep(0.5)
    stats = harness.stop()
    assert stats["drops"]["loss"] + stats["delivered_packets"] == 40
    assert 5 < stats["drops"]["loss"] < 35
    assert len(harness.received) == stats["delivered_packets"]
    for t, _, payload, _ in harness.received:
        assert t - sent_at[int.from_bytes(payload, "big")] >= 0.2
    lost = [e for e in harness.events() if e["event"] == "dropped"]
    assert {e["reason"] for e in lost} == {"loss"}


def test_killed_channel_leaves_a_complete_log(tmp_path):
    """The log is flushed per line: SIGKILL loses no event that already happened."""
    endpoint, log = free_endpoint(), tmp_path / "killed.jsonl"
    context = mp.get_context("spawn")  # never fork a process that has Zenoh threads
    router_stop, never = threading.Event(), context.Event()
    router = threading.Thread(target=run_router, args=([endpoint], router_stop))
    router.start()
    channel = context.Process(
        target=run_channel,
        args=("t", ShaperConfig(), [endpoint], never),
        kwargs={"event_log": str(log)},
    )
    session = None
    try:
        channel.start()
        session = open_session("client", connect=[endpoint])
        received = []
        session.declare_subscriber(rx_all("t"), lambda sample: received.append(sample))
        publisher = declare_data_publisher(session, tx_key("t", "v1"))
        assert wait_until(lambda: publisher.matching_status.matching, timeout=20)
        for i in range(50):
            publisher.put(bytes(i))
        assert wait_until(lambda: len(received) == 50)
        channel.kill()
        channel.join(timeout=10)
        events = [json.loads(line) for line in log.read_text().splitlines()]
        assert [e["event"] for e in events].count("offered") == 50
        assert [e["event"] for e in events].count("delivered") == 50
    finally:
        if channel.is_alive():
            channel.kill()
            channel.join()
        if session is not None:
            session.close()
        router_stop.set()
        router.join(timeout=10)


def test_a_verifying_channel_drops_what_fails_before_the_radio(start_channel, tmp_path):
    store = issue(tmp_path / "keys", vehicles=[1, 2], egos=[])
    harness = start_channel(ShaperConfig(), verifier=verifier_for(store.directory))
    vehicle_1 = Signer(store.load_private_key("vehicle-1"), store.certificate_der("vehicle-1"))
    vehicle_2 = Signer(store.load_private_key("vehicle-2"), store.certificate_der("vehicle-2"))
    graph = ObservationGraph(np.zeros((3, 3)), np.eye(3, 8, dtype=np.float32), [1, 2, 3], [1] * 3)

    def packet(sender: int, seq: int) -> bytes:
        return codec.encode(graph, sender_id=sender, seq=seq)

    publisher = publisher_for(harness, "1")
    good = vehicle_1.seal(packet(1, 0), time.time_ns())
    forged = vehicle_2.seal(packet(1, 1), time.time_ns())  # vehicle 2's key, as vehicle 1
    for payload in (packet(1, 2), forged, good, good, b"garbage"):
        publisher.put(payload)
    assert wait_until(lambda: len(harness.received) >= 1, 5.0)
    time.sleep(0.3)  # anything else would have arrived by now
    stats = harness.stop()
    assert [payload for _, _, payload, _ in harness.received] == [good]
    assert stats["rejected"] == {"unsigned": 1, "wrong_signer": 1, "replay": 1, "malformed": 1}
    assert stats["offered_packets"] == 1  # the rejected never took radio time
