"""A token-bucket model of a V2X radio: pure logic, no I/O and no clock of its own.

Every method that needs the time takes it as `now` (float seconds, any origin, never going
backwards), so the same code runs under a fake clock in tests and under time.monotonic()
in the channel process. docs/channel.md states the semantics; in short:

- Tokens are bytes on air. The bucket refills at rate_bps / 8 bytes/s up to depth_bytes and
  starts full.
- A packet of `size` payload bytes is cut into max(1, ceil(size / mtu)) radio frames; each
  frame costs its payload plus frame_overhead_bytes. Frame k departs as soon as frame k-1
  has departed and the bucket holds its cost, so a packet larger than the bucket still
  passes, frame by frame. A packet is delivered when its last frame departs (plus delay).
- Each lane (one per sender, or one for the whole shared medium) is a FIFO holding at most
  queue_limit_bytes of payload. The packet at the head is in service and is never dropped;
  when a new packet does not fit, the drop policy removes whole packets.

Departure times are computed in closed form, not by stepping a clock: with T tokens when a
packet reaches the head at time `ready`, its frame k departs at
ready + max(0, (cost of frames 1..k - T) / rate), because the bucket cannot overflow while
frames are waiting for tokens.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Hashable
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from typing import Any

DEFAULT_RATE_BPS = 7.2e6
DEFAULT_MTU_BYTES = 1400  # payload bytes per radio frame
DEFAULT_FRAME_OVERHEAD_BYTES = 50  # MAC/PHY headers per radio frame
# Two full frames: a short burst passes at once, but a 1 s window never carries more than
# about 0.3 % above the rate.
DEFAULT_DEPTH_BYTES = 2 * (DEFAULT_MTU_BYTES + DEFAULT_FRAME_OVERHEAD_BYTES)
DEFAULT_QUEUE_LIMIT_BYTES = 256 * 1024

MODES = ("shared", "per-sender")
DROP_POLICIES = ("tail", "oldest-of-sender")
JITTER_DISTRIBUTIONS = ("uniform", "normal")
LOSS_UNITS = ("packet", "frame")
DROP_REASONS = ("queue", "loss")


def frame_count(size_bytes: int, mtu_bytes: int = DEFAULT_MTU_BYTES) -> int:
    """Radio frames a packet needs; an empty packet still takes one frame."""
    return max(1, -(-size_bytes // mtu_bytes))


def on_air_size(
    size_bytes: int,
    mtu_bytes: int = DEFAULT_MTU_BYTES,
    overhead_bytes: int = DEFAULT_FRAME_OVERHEAD_BYTES,
) -> int:
    """Bytes a packet costs on air: its payload plus the overhead of every frame."""
    return size_bytes + frame_count(size_bytes, mtu_bytes) * overhead_bytes


def auto_budget(
    rate_bps: float,
    hz: float,
    vehicles: int,
    mtu: int = DEFAULT_MTU_BYTES,
    overhead: int = DEFAULT_FRAME_OVERHEAD_BYTES,
    utilisation: float = 0.9,
) -> int:
    """Largest payload per packet such that `vehicles` senders at `hz` stay within the rate.

    Each packet may cost share = floor(rate_bps / 8 / (hz * vehicles) * utilisation) bytes
    on air. The result is the largest P with on_air_size(P) <= share, so
    vehicles * hz * on_air_size(P) <= utilisation * rate_bps / 8 always holds. Fractions keep
    the floor exact (a float product could land just above an integer).
    """
    if rate_bps <= 0 or hz <= 0 or vehicles < 1 or mtu < 1 or overhead < 0:
        raise ValueError("rate_bps, hz, vehicles and mtu must be positive, overhead >= 0")
    if not 0 < utilisation <= 1:
        raise ValueError(f"utilisation must be in (0, 1], got {utilisation}")
    share = math.floor(Fraction(rate_bps) / 8 / (Fraction(hz) * vehicles) * Fraction(utilisation))
    full_frames, rest = divmod(share, mtu + overhead)
    # A partial last frame is worth sending only if it carries at least one payload byte.
    budget = full_frames * mtu + max(0, rest - overhead)
    if share < overhead:
        raise ValueError(f"a packet's share of {share} bytes cannot even hold one frame header")
    return budget


@dataclass(frozen=True)
class GilbertElliott:
    """Two-state Markov loss: a good and a bad state, each with its own loss probability.

    Stepped once per loss unit (a packet or a frame, see ShaperConfig.loss_unit): the unit
    is lost with the current state's probability, then the state moves on. Starts good.
    """

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"gilbert_elliott.{name} must be in [0, 1], got {value}")
        if self.p_good_to_bad + self.p_bad_to_good == 0:
            raise ValueError("gilbert_elliott needs a non-zero transition probability")

    @property
    def bad_share(self) -> float:
        """Long-run share of units sent in the bad state (the stationary probability)."""
        return self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)

    @property
    def mean_loss(self) -> float:
        """Long-run loss probability per unit."""
        return (1 - self.bad_share) * self.loss_good + self.bad_share * self.loss_bad


@dataclass
class ShaperConfig:
    """Everything that defines a channel; docs/channel.md explains each field."""

    rate_bps: float = DEFAULT_RATE_BPS
    depth_bytes: int = DEFAULT_DEPTH_BYTES
    mtu_bytes: int = DEFAULT_MTU_BYTES
    frame_overhead_bytes: int = DEFAULT_FRAME_OVERHEAD_BYTES
    queue_limit_bytes: int = DEFAULT_QUEUE_LIMIT_BYTES
    drop_policy: str = "tail"
    mode: str = "shared"
    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_distribution: str = "uniform"
    loss: float = 0.0  # Bernoulli loss probability per loss unit
    loss_unit: str = "packet"
    gilbert_elliott: GilbertElliott | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.gilbert_elliott, dict):
            self.gilbert_elliott = GilbertElliott(**self.gilbert_elliott)
        if self.rate_bps <= 0:
            raise ValueError(f"rate_bps must be positive, got {self.rate_bps}")
        if self.mtu_bytes < 1 or self.frame_overhead_bytes < 0:
            raise ValueError("mtu_bytes must be at least 1 and frame_overhead_bytes >= 0")
        if self.depth_bytes < self.mtu_bytes + self.frame_overhead_bytes:
            # A full frame must fit in the bucket, or it could never depart.
            raise ValueError(
                f"depth_bytes {self.depth_bytes} is less than one full frame "
                f"({self.mtu_bytes + self.frame_overhead_bytes} bytes)"
            )
        if self.queue_limit_bytes < 0:
            raise ValueError("queue_limit_bytes must be >= 0")
        for name, allowed in (
            ("drop_policy", DROP_POLICIES),
            ("mode", MODES),
            ("jitter_distribution", JITTER_DISTRIBUTIONS),
            ("loss_unit", LOSS_UNITS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError("delay_s and jitter_s must be >= 0")
        if not 0 <= self.loss <= 1:
            raise ValueError(f"loss must be in [0, 1], got {self.loss}")
        if self.loss > 0 and self.gilbert_elliott is not None:
            raise ValueError("choose Bernoulli loss or gilbert_elliott, not both")

    @property
    def rate_bytes_per_s(self) -> float:
        return self.rate_bps / 8

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ShaperConfig:
        """Build from JSON-like data; an unknown key is an error naming it."""
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown channel setting(s): {', '.join(sorted(unknown))}")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class Admission:
    """What offer() did: accepted or not, and any older packets evicted to make room."""

    accepted: bool
    reason: str | None  # "queue" when the offered packet itself was dropped
    evicted: tuple[Drop, ...] = ()


@dataclass(frozen=True, slots=True)
class Drop:
    """A whole packet removed from a queue before it was sent."""

    packet_id: Hashable
    sender: str
    size_bytes: int
    time: float
    reason: str


@dataclass(frozen=True, slots=True)
class Departure:
    """A packet whose last frame has left the radio; lost packets have delivered_time None."""

    packet_id: Hashable
    sender: str
    size_bytes: int
    frames: int
    seq: int  # arrival order over the whole shaper, 0, 1, 2, ...
    arrival_time: float
    start_time: float  # its first frame departs
    departure_time: float  # its last frame departs
    delivered_time: float | None  # departure + delay + jitter, never before an earlier packet
    lost: bool


@dataclass
class SenderStats:
    offered_packets: int = 0
    offered_bytes: int = 0
    delivered_packets: int = 0
    delivered_bytes: int = 0
    dropped_queue: int = 0
    dropped_loss: int = 0


@dataclass
class ShaperStats:
    """Counters since the shaper was made. Bytes are payload bytes unless named on-air."""

    offered_packets: int = 0
    offered_bytes: int = 0
    delivered_packets: int = 0  # departed and not lost (delivery may still be delayed)
    delivered_bytes: int = 0
    on_air_bytes: int = 0  # sent with frame overhead, lost or not
    drops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    dropped_bytes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    per_sender: dict[str, SenderStats] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(slots=True)
class _Queued:
    packet_id: Hashable
    sender: str
    size: int
    frames: int
    on_air: int
    arrival: float
    seq: int
    # Set when the packet reaches the head of its lane and its timing becomes fixed.
    start: float = 0.0
    finish: float = 0.0
    tokens_after: float = 0.0


class _Lane:
    """One token bucket with its FIFO queue; queue[0] is the packet in service."""

    def __init__(self, config: ShaperConfig, rng: random.Random, now: float) -> None:
        self.config = config
        self.rate = config.rate_bytes_per_s
        self.tokens = float(config.depth_bytes)  # starts full
        self.tokens_time = now
        self.queue: deque[_Queued] = deque()
        self.queued_bytes = 0  # payload bytes in the queue, the packet in service included
        self.waiting_bytes: dict[str, int] = {}  # per sender, the packet in service excluded
        self.rng = rng
        self.bad_state = False  # Gilbert-Elliott
        self.last_delivered = -math.inf

    def next_finish(self) -> float | None:
        return self.queue[0].finish if self.queue else None

    def admit(self, packet: _Queued, now: float) -> Admission:
        limit = self.config.queue_limit_bytes
        evicted: list[Drop] = []
        if self.queued_bytes + packet.size > limit:
            # What would stay queued if every waiting packet of this sender were dropped.
            queued_without_sender = self.queued_bytes - self.waiting_bytes.get(packet.sender, 0)
            if (
                self.config.drop_policy == "tail"
                or queued_without_sender + packet.size > limit  # evicting would not be enough
            ):
                return Admission(accepted=False, reason="queue")
            while self.queued_bytes + packet.size > limit:
                evicted.append(self._evict_oldest_waiting(packet.sender, now))
        self.queue.append(packet)
        self.queued_bytes += packet.size
        if len(self.queue) == 1:
            self._start_service(packet, ready=now)
        else:
            waiting = self.waiting_bytes.get(packet.sender, 0)
            self.waiting_bytes[packet.sender] = waiting + packet.size
        return Admission(accepted=True, reason=None, evicted=tuple(evicted))

    def _evict_oldest_waiting(self, sender: str, now: float) -> Drop:
        # Index 0 is in service and stays; in per-sender mode the match is at index 1.
        for index in range(1, len(self.queue)):
            victim = self.queue[index]
            if victim.sender == sender:
                del self.queue[index]
                self.queued_bytes -= victim.size
                self.waiting_bytes[sender] -= victim.size
                return Drop(victim.packet_id, sender, victim.size, now, "queue")
        raise AssertionError("admit() checked that the sender had waiting packets")

    def _start_service(self, packet: _Queued, ready: float) -> None:
        """Fix the packet's frame times once it is at the head of the queue at `ready`."""
        depth = self.config.depth_bytes
        tokens = min(depth, self.tokens + self.rate * (ready - self.tokens_time))
        first_frame = min(packet.size, self.config.mtu_bytes) + self.config.frame_overhead_bytes
        packet.start = ready + max(0.0, (first_frame - tokens) / self.rate)
        packet.finish = ready + max(0.0, (packet.on_air - tokens) / self.rate)
        # If the packet had to wait, its last frame took exactly the tokens that had arrived.
        packet.tokens_after = max(0.0, tokens - packet.on_air)

    def advance(self, now: float, out: list[Departure]) -> None:
        """Move every packet whose last frame departs at or before `now` into `out`."""
        while self.queue and self.queue[0].finish <= now:
            done = self.queue.popleft()
            self.queued_bytes -= done.size
            self.tokens, self.tokens_time = done.tokens_after, done.finish
            out.append(self._depart(done))
            if self.queue:
                head = self.queue[0]
                self.waiting_bytes[head.sender] -= head.size
                self._start_service(head, ready=max(head.arrival, done.finish))

    def _depart(self, packet: _Queued) -> Departure:
        lost = self._draw_loss(packet.frames)
        delivered: float | None = None
        if not lost:
            delivered = packet.finish + self.config.delay_s + self._draw_jitter()
            # Jitter never reorders a lane: a packet waits for the one sent before it.
            delivered = max(delivered, self.last_delivered)
            self.last_delivered = delivered
        return Departure(
            packet_id=packet.packet_id,
            sender=packet.sender,
            size_bytes=packet.size,
            frames=packet.frames,
            seq=packet.seq,
            arrival_time=packet.arrival,
            start_time=packet.start,
            departure_time=packet.finish,
            delivered_time=delivered,
            lost=lost,
        )

    def _draw_loss(self, frames: int) -> bool:
        config = self.config
        ge = config.gilbert_elliott
        if ge is None and config.loss == 0:
            return False  # no draws, so a loss-free run leaves the generator untouched
        units = frames if config.loss_unit == "frame" else 1
        lost = False
        # Draw for every unit even after a loss, so the Markov chain steps once per unit.
        for _ in range(units):
            if ge is None:
                lost |= self.rng.random() < config.loss
                continue
            p_loss = ge.loss_bad if self.bad_state else ge.loss_good
            lost |= self.rng.random() < p_loss
            if self.bad_state:
                self.bad_state = self.rng.random() >= ge.p_bad_to_good
            else:
                self.bad_state = self.rng.random() < ge.p_good_to_bad
        return lost

    def _draw_jitter(self) -> float:
        jitter = self.config.jitter_s
        if jitter == 0:
            return 0.0
        if self.config.jitter_distribution == "uniform":
            return self.rng.uniform(0.0, jitter)
        return abs(self.rng.gauss(0.0, jitter))  # half-normal: jitter only ever adds delay


class Shaper:
    """The channel model. Feed it with offer(), drain it with departures()."""

    def __init__(self, config: ShaperConfig | None = None) -> None:
        self.config = config or ShaperConfig()
        self.stats = ShaperStats()
        self._lanes: dict[str, _Lane] = {}
        self._pending: list[Departure] = []  # departed, not yet returned by departures()
        self._now = -math.inf
        self._seq = 0

    def offer(self, packet_id: Hashable, sender: str, size_bytes: int, now: float) -> Admission:
        """A packet of `size_bytes` payload from `sender` arrives at `now`."""
        if size_bytes < 0:
            raise ValueError(f"size_bytes must be >= 0, got {size_bytes}")
        self._advance_clock(now)
        config = self.config
        lane = self._lane(sender, now)
        lane.advance(now, self._pending)  # free what has left before judging the queue
        frames = frame_count(size_bytes, config.mtu_bytes)
        packet = _Queued(
            packet_id=packet_id,
            sender=sender,
            size=size_bytes,
            frames=frames,
            on_air=size_bytes + frames * config.frame_overhead_bytes,
            arrival=now,
            seq=self._seq,
        )
        self._seq += 1
        sender_stats = self._sender_stats(sender)
        self.stats.offered_packets += 1
        self.stats.offered_bytes += size_bytes
        sender_stats.offered_packets += 1
        sender_stats.offered_bytes += size_bytes
        admission = lane.admit(packet, now)
        if not admission.accepted:
            self._count_drop(sender, size_bytes, "queue")
        for drop in admission.evicted:
            self._count_drop(drop.sender, drop.size_bytes, "queue")
        return admission

    def departures(self, now: float) -> list[Departure]:
        """Packets whose last frame departed at or before `now`, in departure order."""
        self._advance_clock(now)
        for lane in self._lanes.values():
            lane.advance(now, self._pending)
        done = sorted(self._pending, key=lambda d: (d.departure_time, d.seq))
        self._pending = []
        for departure in done:
            self.stats.on_air_bytes += departure.size_bytes + departure.frames * (
                self.config.frame_overhead_bytes
            )
            if departure.lost:
                self._count_drop(departure.sender, departure.size_bytes, "loss")
            else:
                self.stats.delivered_packets += 1
                self.stats.delivered_bytes += departure.size_bytes
                sender_stats = self.stats.per_sender[departure.sender]
                sender_stats.delivered_packets += 1
                sender_stats.delivered_bytes += departure.size_bytes
        return done

    def next_event_time(self) -> float | None:
        """When the next packet's last frame departs (if nothing else arrives), or None."""
        if self._pending:
            return self._now  # already departed, waiting to be collected
        finishes = [t for lane in self._lanes.values() if (t := lane.next_finish()) is not None]
        return min(finishes) if finishes else None

    @property
    def queued_bytes(self) -> int:
        """Payload bytes in all queues, packets in service included."""
        return sum(lane.queued_bytes for lane in self._lanes.values())

    def _advance_clock(self, now: float) -> None:
        if now < self._now:
            raise ValueError(f"time went backwards: {now} after {self._now}")
        self._now = now

    def _lane(self, sender: str, now: float) -> _Lane:
        key = sender if self.config.mode == "per-sender" else ""
        lane = self._lanes.get(key)
        if lane is None:
            # One generator per lane, seeded by its name (str seeds hash with SHA-512, not
            # Python's salted hash): a lane's draws do not depend on how often the caller
            # polls or on what other lanes do.
            rng = random.Random(f"{self.config.seed}/{self.config.mode}/{key}")
            lane = self._lanes[key] = _Lane(self.config, rng, now)
        return lane

    def _sender_stats(self, sender: str) -> SenderStats:
        stats = self.stats.per_sender.get(sender)
        if stats is None:
            stats = self.stats.per_sender[sender] = SenderStats()
        return stats

    def _count_drop(self, sender: str, size_bytes: int, reason: str) -> None:
        self.stats.drops[reason] += 1
        self.stats.dropped_bytes[reason] += size_bytes
        sender_stats = self.stats.per_sender[sender]
        if reason == "queue":
            sender_stats.dropped_queue += 1
        else:
            sender_stats.dropped_loss += 1
