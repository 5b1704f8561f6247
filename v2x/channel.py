"""The channel process: shapes every vehicle's packets like a radio and republishes them.

    vehicles --put--> v2x/<run>/tx/<vehicle> --> [Shaper] --> v2x/<run>/rx/<vehicle> --> egos

Zenoh calls the subscriber callback on its own threads, so the callback only timestamps the
sample and puts it on a thread-safe queue; one shaping loop owns the Shaper, sleeps until
the next departure, delivery or arrival, and publishes each packet unchanged (payload,
encoding, attachment) at its delivery time. The shaper runs on time.monotonic(); the event
log (`v2x.runtime.EventLog`) gives every time in run seconds, like every other process's.
A channel run on its own (tests, benchmarks) starts its run clock when it starts.

The events, one JSON line each, flushed per line, so a run that is killed still leaves
every event up to then ("t" is the run time at which the event happened):

    {"event": "start", "run", "config"}
    {"event": "offered", "id", "sender", "bytes", "t"}
    {"event": "dropped", "reason": "queue", "id", "sender", "bytes", "t"}
    {"event": "dropped", "reason": "loss", "id", "sender", "bytes", "arrival", "departure", "t"}
    {"event": "delivered", "id", "sender", "bytes", "arrival", "departure", "delivered",
     "published", "t"}
    {"event": "rejected", "sender", "reason", "bytes", "t"}   (only with a verifier)
    {"event": "stats", ...the dict run_channel returns}

Samples that arrive before the run's epoch is known are not part of the run: they are
counted in `ignored_samples`, with deletes and stray keys.
"""

from __future__ import annotations

import heapq
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from codec.envelope import Rejected, Verifier
from v2x.identity import Credentials
from v2x.runtime import EventLog, RunClock
from v2x.shaper import Departure, Shaper, ShaperConfig
from v2x.transport import (
    CHANNEL_ID,
    StopEvent,
    alive_key,
    declare_data_publisher,
    open_session,
    tx_all,
)
from v2x.trust import Rejections

POLL_S = 0.05  # longest sleep, so a stop request is noticed within 50 ms
MAX_BATCH = 256  # arrivals taken in one go before departures are looked at again


@dataclass(slots=True)
class _Arrival:
    time: float
    key: str
    sample: zenoh.Sample


@dataclass(slots=True)
class _Held:
    """What the channel keeps of a packet between arrival and delivery."""

    sender: str
    rx_key: str
    sample: zenoh.Sample


class Channel:
    """The shaping loop; run_channel() is the usual way in."""

    def __init__(
        self,
        run_id: str,
        config: ShaperConfig,
        session: zenoh.Session,
        log: EventLog,
        clock: Callable[[], float] = time.monotonic,
        verifier: Verifier | None = None,
    ) -> None:
        self.run_id = run_id
        self.config = config
        self.session = session
        self.log = log
        self.clock = clock
        self.shaper = Shaper(config)
        self.inbox: queue.SimpleQueue[_Arrival] = queue.SimpleQueue()
        self.held: dict[int, _Held] = {}  # packet id -> packet, until it departs or drops
        self.due: list[tuple[float, int, Departure]] = []  # heap of (delivered, seq, departure)
        self.publishers: dict[str, zenoh.Publisher] = {}
        self.next_id = 0
        self.last_time = clock()  # the shaper's clock must never go backwards
        self.tx_prefix = tx_all(run_id)[: -len("**")]
        self.rx_prefix = self.tx_prefix[: -len("tx/")] + "rx/"
        self.ignored_samples = 0
        # Optional: refuse unverifiable packets before they take the radio's time. The air
        # itself checks nothing, so by default the channel does not either; the egos do.
        self.verifier = verifier
        self.rejections = Rejections()
        self.published: dict[str, list[int]] = {}  # sender -> [packets, bytes]
        self.lag_sum = 0.0
        self.lag_max = 0.0
        self.started = clock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback (Zenoh's thread): keep it tiny, the loop does the work."""
        self.inbox.put(_Arrival(self.clock(), str(sample.key_expr), sample))

    def run(self, stop_event: StopEvent) -> None:
        while not stop_event.is_set():
            self._receive(timeout=self._time_to_next_event())
            self._collect()
            self._publish_due()

    def _time_to_next_event(self) -> float:
        """Until the next departure from the radio or the next delivery (POLL_S at most)."""
        wake = self.shaper.next_event_time()
        if self.due and (wake is None or self.due[0][0] < wake):
            wake = self.due[0][0]
        if wake is None:
            return POLL_S
        return min(POLL_S, max(0.0, wake - self.clock()))

    def _receive(self, timeout: float) -> None:
        """Wait up to `timeout` for an arrival, then take what else has queued meanwhile.

        At most MAX_BATCH per call, so a flood of arrivals cannot hold up deliveries.
        """
        try:
            self._offer(self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait())
            for _ in range(MAX_BATCH - 1):
                self._offer(self.inbox.get_nowait())
        except queue.Empty:
            pass

    def _shaper_time(self, t: float) -> float:
        # Arrivals are stamped on Zenoh's threads, so a stamp can be a hair older than the
        # time the loop last gave the shaper; the shaper's clock must not go backwards.
        self.last_time = max(self.last_time, t)
        return self.last_time

    def _offer(self, arrival: _Arrival) -> None:
        sample = arrival.sample
        if (
            sample.kind != zenoh.SampleKind.PUT  # a delete has no payload to carry
            or not arrival.key.startswith(self.tx_prefix)
            or self.log.clock is None  # the run has not begun
        ):
            self.ignored_samples += 1
            return
        sender = arrival.key[len(self.tx_prefix) :]
        now = self._shaper_time(arrival.time)
        if self.verifier is not None and not self._verified(sample, sender, now):
            return
        packet_id = self.next_id
        self.next_id += 1
        size = len(sample.payload)
        self.log.event("offered", id=packet_id, sender=sender, bytes=size, t=self.log.run_time(now))
        admission = self.shaper.offer(packet_id, sender, size, now)
        for drop in admission.evicted:
            del self.held[drop.packet_id]
            self._log_queue_drop(
                drop.reason, drop.packet_id, drop.sender, drop.size_bytes, drop.time
            )
        if admission.accepted:
            self.held[packet_id] = _Held(sender, self.rx_prefix + sender, sample)
        else:
            self._log_queue_drop(admission.reason, packet_id, sender, size, now)

    def _verified(self, sample: zenoh.Sample, sender: str, now: float) -> bool:
        assert self.log.clock is not None
        key_sender = int(sender) if sender.isdigit() else -1
        try:
            now_ns = self.log.clock.unix_ns(now)
            self.verifier.open(sample.payload.to_bytes(), now_ns, sender=key_sender)
            return True
        except Rejected as rejected:
            self.rejections.add(rejected.reason, sender)
            self.log.event(
                "rejected",
                sender=sender,
                reason=rejected.reason,
                bytes=len(sample.payload),
                t=self.log.run_time(now),
            )
            return False

    def _log_queue_drop(
        self, reason: str, packet_id: int, sender: str, size: int, t: float
    ) -> None:
        """A packet the queue refused or evicted, at shaper time t."""
        self.log.event(
            "dropped",
            reason=reason,
            id=packet_id,
            sender=sender,
            bytes=size,
            t=self.log.run_time(t),
        )

    def _collect(self) -> None:
        for departure in self.shaper.departures(self._shaper_time(self.clock())):
            if departure.lost:
                del self.held[departure.packet_id]
                run_time = self.log.run_time
                self.log.event(
                    "dropped",
                    reason="loss",
                    id=departure.packet_id,
                    sender=departure.sender,
                    bytes=departure.size_bytes,
                    arrival=run_time(departure.arrival_time),
                    departure=run_time(departure.departure_time),
                    t=run_time(departure.departure_time),
                )
            else:
                heapq.heappush(self.due, (departure.delivered_time, departure.seq, departure))

    def _publish_due(self) -> None:
        now = self.clock()
        while self.due and self.due[0][0] <= now:
            delivered, _, departure = heapq.heappop(self.due)
            held = self.held.pop(departure.packet_id)
            publisher = self.publishers.get(held.rx_key)
            if publisher is None:
                publisher = self.publishers[held.rx_key] = declare_data_publisher(
                    self.session, held.rx_key
                )
            sample = held.sample
            publisher.put(sample.payload, encoding=sample.encoding, attachment=sample.attachment)
            published = self.clock()
            lag = published - delivered
            self.lag_sum += lag
            self.lag_max = max(self.lag_max, lag)
            counts = self.published.setdefault(held.sender, [0, 0])
            counts[0] += 1
            counts[1] += departure.size_bytes
            self._log_delivered(departure, published)
            now = published

    def _log_delivered(self, departure: Departure, published: float) -> None:
        run_time = self.log.run_time
        self.log.event(
            "delivered",
            id=departure.packet_id,
            sender=departure.sender,
            bytes=departure.size_bytes,
            arrival=run_time(departure.arrival_time),
            departure=run_time(departure.departure_time),
            delivered=run_time(departure.delivered_time),
            published=run_time(published),
            t=run_time(published),
        )

    def stats(self) -> dict[str, Any]:
        """Counters so far. delivered_* count packets actually republished."""
        shaper = self.shaper.stats
        delivered_packets = sum(c[0] for c in self.published.values())
        per_sender = {}
        for sender, s in sorted(shaper.per_sender.items()):
            packets, size = self.published.get(sender, (0, 0))
            per_sender[sender] = {
                "offered_packets": s.offered_packets,
                "offered_bytes": s.offered_bytes,
                "delivered_packets": packets,
                "delivered_bytes": size,
                "dropped_queue": s.dropped_queue,
                "dropped_loss": s.dropped_loss,
            }
        return {
            "run": self.run_id,
            "rate_bps": self.config.rate_bps,
            "mode": self.config.mode,
            "drop_policy": self.config.drop_policy,
            "seconds": self.clock() - self.started,
            "offered_packets": shaper.offered_packets,
            "offered_bytes": shaper.offered_bytes,
            "delivered_packets": delivered_packets,
            "delivered_bytes": sum(c[1] for c in self.published.values()),
            "on_air_bytes": shaper.on_air_bytes,
            "drops": dict(shaper.drops),
            # Still queued in the radio or waiting out their delay when the channel stopped.
            "pending_at_stop": len(self.held),
            "ignored_samples": self.ignored_samples,
            "rejected": dict(self.rejections.by_reason),
            "publish_lag_mean_s": self.lag_sum / delivered_packets if delivered_packets else 0.0,
            "publish_lag_max_s": self.lag_max,
            "per_sender": per_sender,
        }


def run_channel(
    run_id: str,
    config: ShaperConfig,
    connect: Sequence[str],
    stop_event: StopEvent,
    *,
    event_log: EventLog | str | Path | None = None,
    mode: str = "client",
    listen: Sequence[str] = (),
    ready: threading.Event | None = None,
    credentials: Credentials | None = None,
    verifier: Verifier | None = None,
) -> dict[str, Any]:
    """Run the channel of run `run_id` until stop_event is set; return its final stats.

    Connects to the router at `connect` (or serves as one: mode="router", listen=[...]).
    event_log: the emulator's `EventLog` of this process (its run clock starts at the
    run's epoch), or a path for a log of a channel run on its own (its run clock starts
    now). `ready` is set, and the liveliness token v2x/<run>/alive/channel declared, once
    the subscriber is in place. `credentials`: the channel's own, for a secured run's TLS;
    `verifier`: check every packet's envelope before it is offered to the radio.
    """
    if isinstance(event_log, EventLog):
        log = event_log
    else:
        log = EventLog(event_log, "channel")
        log.clock = RunClock.from_epoch(time.time())
    session = open_session(mode, listen=listen, connect=connect, credentials=credentials)
    try:
        channel = Channel(run_id, config, session, log, verifier=verifier)
        log.event("start", run=run_id, config=config.to_dict())
        subscriber = session.declare_subscriber(tx_all(run_id), channel.on_sample)
        token = session.liveliness().declare_token(alive_key(run_id, CHANNEL_ID))
        if ready is not None:
            ready.set()
        try:
            channel.run(stop_event)
        finally:
            # Also on an exception or Ctrl-C, so the log always ends with the totals.
            token.undeclare()
            subscriber.undeclare()
            stats = channel.stats()
            log.event("stats", **stats)
        return stats
    finally:
        session.close()
        log.close()
