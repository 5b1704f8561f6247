"""The plan of `bench.security`'s attacks: what they are, who attacks (the models), when
(one phase per attack, on the run's clock), the records of what was sent, and the bytes an
attacker crafts (forged graphs, tampered and garbage packets). bench/attacks.py carries
them out.
"""

from __future__ import annotations

import os
import signal
import zlib
from dataclasses import dataclass

import numpy as np

from codec.envelope import (
    CERT_LENGTH,
    DIGEST_SIZE,
    PAYLOAD_LENGTH,
    PREFIX,
    SIGNER_CERTIFICATE,
    is_envelope,
)
from codec.principals import vehicle_name
from codec.wire import CRC, CRC_SIZE, HEADER_SIZE
from nope.graph import ObservationGraph

ATTACK_SEQ0 = 10**9  # forged packets' seq: a real vehicle at 10 Hz gets there in 3 years
FORGED_AS = 3  # attack 1 impersonates this vehicle
FAKE_VEHICLE = 17  # attack 2 invents this one (in the world, not in the run)
REPLAYED = 1  # attacks 3 and 6 capture this vehicle's packets
INSIDER = 5  # the insider's credential is this vehicle's
REPLAYS = 100
FAKE_TOKENS = tuple(range(10, 24))  # 14 tokens
EGO_FAKE_TOKENS = tuple(range(30, 44))  # what the insider tries with ego-0's credential
GARBAGE_KEYS = 31  # garbage goes to rx/k and tx/k for k in 0..30
GARBAGE_MAX_BYTES = 1200
FLOOD_SHARE = 0.8  # the flood offers this share of the radio's rate on its own
TAMPERS = 5  # attack 6: at most this many captured packets, one byte each
SETTLE_S = 0.5  # the attacker is quiet for the last SETTLE_S of a phase: its packets land
CONNECT_TIMEOUT_S = 3.0
CAPTURE_TIMEOUT_S = 1.0  # vehicle 1 sends every 100 ms
ATTACKS = {
    1: "forge as vehicle 3",
    2: "flood as vehicle 17",
    3: "replay vehicle 1 x100",
    4: "14 fake tokens",
    5: "garbage flood",
    6: "tamper one byte",
    7: "kill the channel",
}
MODELS = {
    "insecure": "anyone who reaches the router (an insecure run has no credentials)",
    "outsider": "no credentials (it knows the run's CA certificate, which is public)",
    "foreign-ca": "a vehicle-3 certificate and key from another CA",
    "insider": f"the run's {vehicle_name(INSIDER)} credential (publishes) and ego-0's (captures)",
    "relay": "the run's channel credential: a compromised relay",
}
# A phase per attack, as shares of the run's duration; attack 0 is the quiet baseline
# (longer: its first second is the run's start-up, slower through Zenoh).
PHASE_SHARES = ((0, 0.2), (1, 0.125), (2, 0.15), (3, 0.1), (4, 0.125), (5, 0.1), (6, 0.1))
KILL_AT = 0.92  # share of the duration at which attack 7 kills the channel


@dataclass(frozen=True)
class Phase:
    attack: int  # 0: baseline, nothing sent
    start_s: float  # run time
    end_s: float

    @property
    def quiet_s(self) -> float:
        """From here to the end the attacker sends nothing: what it sent lands in its phase."""
        return self.end_s - SETTLE_S

    @property
    def name(self) -> str:
        return ATTACKS.get(self.attack, "baseline")


def schedule(duration_s: float) -> list[Phase]:
    """The phases of a run of `duration_s` seconds, back to back from step 0."""
    phases, t = [], 0.0
    for attack, share in PHASE_SHARES:
        phases.append(Phase(attack, round(t, 3), round(t + share * duration_s, 3)))
        t += share * duration_s
    return phases


def kill_time(duration_s: float) -> float:
    return KILL_AT * duration_s


def kill_channel(pid: int) -> None:
    """Attack 7: SIGKILL to the channel process (no cleanup runs)."""
    os.kill(pid, signal.SIGKILL)


@dataclass(frozen=True)
class Target:
    """What the attacker knows of the run: all of it is on the command line or in the
    orchestrator's log."""

    run: str
    connect: str  # the router's endpoint, tcp/ or tls/<host>:<port>
    epoch_wall: float  # step 0, Unix seconds
    seed: int = 0
    rate_bps: float = 7.2e6
    hz: float = 10.0


@dataclass
class Sent:
    """What one model sent (or declared) for one attack, on one key, of one kind."""

    attack: int
    model: str
    credential: str  # whom the router saw: "none", "vehicle-5", "ego-0", "channel"
    key: str  # relative to v2x/<run>/: "rx/3", "tx/5", "alive/10..23"
    what: str
    expect: str  # in a secured run: "accepted", "acl", "own" or a rejection reason
    count: int = 0
    bytes: int = 0
    first_t: float | None = None
    last_t: float | None = None


@dataclass
class Connection:
    model: str
    how: str
    ok: bool
    seconds: float
    error: str | None = None


def forged_graph(real: ObservationGraph, rng: np.random.Generator) -> ObservationGraph:
    """A forgery of `real`: its node count, classes and confidences, positions 2 m off, and
    random unit features of its width."""
    n, dim = real.features.shape
    features = rng.standard_normal((n, dim)).astype(np.float32)
    features /= np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-6)
    positions = real.positions + rng.normal(0.0, 2.0, real.positions.shape)
    return ObservationGraph(positions, features, real.class_ids, real.confidences)


def inner_span(envelope: bytes) -> tuple[int, int]:
    """Where the signed packet sits inside an envelope (docs/wire-format.md, section 13)."""
    _, _, kind, _ = PREFIX.unpack_from(envelope)
    at = PREFIX.size
    if kind == SIGNER_CERTIFICATE:
        (length,) = CERT_LENGTH.unpack_from(envelope, at)
        at += CERT_LENGTH.size + length
    else:
        at += DIGEST_SIZE
    (length,) = PAYLOAD_LENGTH.unpack_from(envelope, at)
    at += PAYLOAD_LENGTH.size
    return at, at + length


def tamper(data: bytes) -> bytes:
    """`data` with one byte of its packet's body flipped (the middle one: feature data).

    In an envelope nothing else changes (the signature covers it). A bare packet's CRC is
    recomputed, as any attacker would: a CRC is a checksum, not a seal."""
    out = bytearray(data)
    if is_envelope(data):
        start, end = inner_span(data)
        out[(start + HEADER_SIZE + end - CRC_SIZE) // 2] ^= 0x01
        return bytes(out)
    out[(HEADER_SIZE + len(out) - CRC_SIZE) // 2] ^= 0x01
    out[-CRC_SIZE:] = CRC.pack(zlib.crc32(out[:-CRC_SIZE]))
    return bytes(out)


def garbage(rng: np.random.Generator) -> bytes:
    """Random bytes; a fifth start like an envelope and a fifth like a bare packet, so the
    checks past the first bytes are tried too."""
    size = int(rng.integers(1, GARBAGE_MAX_BYTES))
    body = rng.bytes(size)
    kind = rng.random()
    if kind < 0.2:
        return b"NOPS" + body
    if kind < 0.4:
        return b"NOPG" + body
    return body
