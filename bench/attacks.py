"""The attacker of `bench.security`: code on the run's machine, connected to the run's Zenoh
router, that tries the security audit's attacks on a running `v2x emulate`.

    attacker = Attacker("insider", target, keys=run_keys, foreign=other_ca_keys)
    attacker.connect()                  # before step 0: its sessions, or why it has none
    attacker.run(schedule(20.0))        # one attack per phase, on the run's clock
    attacker.close()                    # attacker.sent, attacker.events: what it did

The attacks (the seventh, SIGKILL to the channel, is
`bench.attack_plan.kill_channel`: the bench holds the pid; the phases, the models and the
crafted bytes are in bench/attack_plan.py):

    1 forge    random graphs as vehicle 3's packets: seq >= ATTACK_SEQ0, the current
               step's timestamp, vehicle 3's true node count at that step
    2 flood    the same for vehicle 17, which is not in the run, at 0.8 x the radio's rate
    3 replay   one captured packet of vehicle 1, 100 times
    4 tokens   14 liveliness tokens alive/10..23 (every vehicle counts them in its budget)
    5 garbage  random byte strings on rx/* and tx/* (some start like an envelope or a packet)
    6 tamper   one byte flipped in the body of a captured packet of vehicle 1, re-published

The attacker knows the world (it runs `World(seed)` itself), so a forged graph has the true
node count of the vehicle it claims to be, at its step; the ego's ground truth then accepts
it and an ego that checks nothing scores it. That is the worst case for the defence: a
forgery that only the signature can tell apart.

What each model holds, and what each attack becomes with it (a secured run's router lets a
credential publish and declare only where `v2x.transport.access_control` allows; "ACL"
below marks what it refuses):

- anyone (an insecure run; an outsider, too, if it could connect): 1 rx/3 bare; 2 tx/17;
  3 capture rx/1, replay on rx/1; 4 alive/10..23; 5 rx/k and tx/k, k in 0..30; 6 rx/1 with
  the CRC recomputed (a checksum, not a seal).
- insider, vehicle-5's credential to publish and ego-0's to capture: 1 rx/3 (ACL), and on
  tx/5 in turn: signed with its own key, signed with another CA's vehicle-3 key, bare;
  2 tx/17 (ACL), and the same flood on tx/5 signed as itself (its right); 3 capture rx/1
  (ego-0), replay on rx/1 (ACL, with both credentials) and on tx/5, and its own signed
  packet 100 times on tx/5; 4 alive/10..23 (ACL), alive/5 (its own), and with ego-0's
  credential alive/30..43 (ACL); 5 half on tx/5, half on rx/k and tx/k for k != 5 (ACL);
  6 on tx/5 the captured packet and one of its own signed ones, on rx/1 (ACL).
- relay, the channel's credential (it may subscribe tx/** and publish rx/**): 1 rx/3 in
  turn bare, signed with the channel's key, signed with another CA's; 2 rx/17, bypassing
  the radio; 3 capture tx/1, replay on rx/1; 4 alive/10..23 (ACL); 5 rx/k; 6 rx/1.

Every `Sent` record says what a secured run should make of it (`expect`): "accepted" (in an
insecure run), "acl" (Zenoh refuses it), "own" (a credential's own packets: accepted, by
design), or the verifier's rejection reason (codec.envelope.REASONS).

Everything goes to 127.0.0.1, in loops bounded by the phase's end and by counts.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import zenoh

import codec
from bench.attack_plan import (
    ATTACK_SEQ0,
    CAPTURE_TIMEOUT_S,
    CONNECT_TIMEOUT_S,
    EGO_FAKE_TOKENS,
    FAKE_TOKENS,
    FAKE_VEHICLE,
    FLOOD_SHARE,
    FORGED_AS,
    GARBAGE_KEYS,
    INSIDER,
    MODELS,
    REPLAYED,
    REPLAYS,
    TAMPERS,
    Connection,
    Phase,
    Sent,
    Target,
    forged_graph,
    garbage,
    tamper,
)
from codec.envelope import (
    Signer,
)
from codec.principals import CHANNEL, ego_name, vehicle_name
from nope.graph import ObservationGraph
from v2x.identity import KeyStore
from v2x.runtime import RunClock, capture_ns
from v2x.transport import session_config, zenoh_error_text


class Attacker:
    """One attacker model against one run (MODELS lists them; the module docstring says
    what each attack becomes for each)."""

    def __init__(
        self,
        model: str,
        target: Target,
        keys: str | None = None,
        foreign: str | None = None,
        garbage_count: int = 10_000,
        flood_share: float = FLOOD_SHARE,
        extra_tokens: tuple[int, ...] = (),
        seed: int = 7,
    ):
        if model not in MODELS:
            raise ValueError(f"model must be one of {sorted(MODELS)}, got {model!r}")
        if model in ("insider", "relay", "outsider") and keys is None:
            raise ValueError(f"the {model} model needs the run's key store")
        if model in ("insider", "foreign-ca") and foreign is None:
            raise ValueError(f"the {model} model needs another CA's key store")
        self.model = model
        self.target = target
        self.keys = KeyStore(keys) if keys else None
        self.foreign = KeyStore(foreign) if foreign else None
        self.garbage_count = garbage_count
        self.flood_share = flood_share
        self.extra_tokens = extra_tokens  # more fake names for attack 4
        self.rng = np.random.default_rng(seed)
        self.clock = RunClock.from_epoch(target.epoch_wall)
        self.plan = {"insider": "insider", "relay": "relay"}.get(model, "anyone")
        self.publisher: zenoh.Session | None = None  # the session it attacks with
        self.capturer: zenoh.Session | None = None  # the session it captures with
        self.credential = "none"  # the publisher's certificate name
        self.capture_credential = "none"
        self.signers: dict[str, Signer] = {}
        self.connections: list[Connection] = []
        self.sent: dict[tuple[int, str, str, str], Sent] = {}
        self.events: list[dict[str, Any]] = []
        self.world: Any = None  # v2x.world.World, built on first use
        self.graphs: dict[tuple[int, int], ObservationGraph] = {}
        self.seq = ATTACK_SEQ0
        self.lock = threading.Lock()

    def retarget(self, target: Target) -> None:
        """The run's real epoch, known at its start ("go"), after connect()."""
        self.target = target
        self.clock = RunClock.from_epoch(target.epoch_wall)

    # -- connecting

    def connect(self) -> bool:
        """Open the model's sessions (before step 0); False when it has none."""
        endpoint = self.target.connect
        if self.model == "insecure":
            self.publisher = self._open(
                "client, no credentials", session_config(connect=[endpoint])
            )
            self.capturer = self._open("a second session", session_config(connect=[endpoint]))
        elif self.model == "outsider":
            assert self.keys is not None
            # TLS that trusts the run's CA but shows no certificate of its own, then plain TCP.
            tls = session_config(connect=[endpoint])
            tls.insert_json5(
                "transport/link/tls", json.dumps({"root_ca_certificate": str(self.keys.ca_path)})
            )
            plain = "tcp/" + endpoint.partition("/")[2]
            self.publisher = self._open("tls without a client certificate", tls) or self._open(
                f"plain {plain}", session_config(connect=[plain])
            )
            self.capturer = self.publisher
        elif self.model == "foreign-ca":
            assert self.foreign is not None
            credentials = self.foreign.credentials(vehicle_name(FORGED_AS))
            config = session_config(connect=[endpoint], credentials=credentials)
            self.publisher = self.capturer = self._open("tls, another CA's vehicle-3", config)
            self.credential = f"{vehicle_name(FORGED_AS)} of another CA"
        elif self.model == "insider":
            assert self.keys is not None and self.foreign is not None
            self.credential, self.capture_credential = vehicle_name(INSIDER), ego_name(0)
            own = session_config(
                connect=[endpoint], credentials=self.keys.credentials(self.credential)
            )
            ego = session_config(
                connect=[endpoint], credentials=self.keys.credentials(self.capture_credential)
            )
            self.publisher = self._open(f"tls as {self.credential}", own)
            self.capturer = self._open(f"tls as {self.capture_credential}", ego)
            self.signers["own"] = self._signer(self.keys, self.credential)
            self.signers["foreign"] = self._signer(self.foreign, vehicle_name(FORGED_AS))
        else:  # relay
            assert self.keys is not None
            self.credential = self.capture_credential = CHANNEL
            config = session_config(connect=[endpoint], credentials=self.keys.credentials(CHANNEL))
            self.publisher = self._open("tls as the channel", config)
            config = session_config(connect=[endpoint], credentials=self.keys.credentials(CHANNEL))
            self.capturer = self._open("tls as the channel, a second session", config)
            self.signers["channel"] = self._signer(self.keys, CHANNEL)
            if self.foreign is not None:
                self.signers["foreign"] = self._signer(self.foreign, vehicle_name(FORGED_AS))
        if self.publisher is not None and self.world is None:
            from v2x.world import World

            self.world = World(None, self.target.seed)  # 0.4 s: before step 0, not during
        return self.publisher is not None

    def _open(self, how: str, config: zenoh.Config) -> zenoh.Session | None:
        config.insert_json5("connect/timeout_ms", str(int(CONNECT_TIMEOUT_S * 1000)))
        started = time.monotonic()
        try:
            session = zenoh.open(config)
        except zenoh.ZError as error:
            seconds = time.monotonic() - started
            self.connections.append(
                Connection(self.model, how, False, seconds, zenoh_error_text(error))
            )
            self._event("connect", how=how, ok=False, error=zenoh_error_text(error))
            return None
        self.connections.append(Connection(self.model, how, True, time.monotonic() - started))
        self._event("connect", how=how, ok=True)
        return session

    @staticmethod
    def _signer(store: KeyStore, name: str) -> Signer:
        # Its certificate in every envelope: nobody has to have seen it before.
        return Signer(store.load_private_key(name), store.certificate_der(name), 0.0)

    def close(self) -> None:
        for session in {id(s): s for s in (self.publisher, self.capturer) if s}.values():
            session.close()
        self.publisher = self.capturer = None

    # -- the schedule

    def run(self, phases: list[Phase], stop: threading.Event | None = None) -> None:
        """Each phase's attack, from its start until it goes quiet."""
        attacks: dict[int, Callable[[Phase], None]] = {
            1: self.forge,
            2: self.flood,
            3: self.replay,
            4: self.tokens,
            5: self.garbage_flood,
            6: self.tamper,
        }
        for phase in phases:
            if phase.attack not in attacks:
                continue
            self.clock.sleep_until(phase.start_s)
            if stop is not None and stop.is_set():
                return
            if self.publisher is None:
                self._event("skipped", attack=phase.attack, why="not connected")
                continue
            self._event("phase", attack=phase.attack)
            try:
                attacks[phase.attack](phase)
            except zenoh.ZError as error:  # the router went away, say: the run goes on
                self._event("error", attack=phase.attack, error=zenoh_error_text(error))

    def records(self) -> list[dict[str, Any]]:
        return [asdict(s) for s in self.sent.values()]

    # -- the attacks

    def forge(self, phase: Phase) -> None:
        """1: vehicle 3's packets, forged."""
        for step in self._steps(phase):
            bare = self._forged(FORGED_AS, step)
            if self.plan == "anyone":
                self._put(1, "rx/3", bare, "bare", "accepted")
            elif self.plan == "insider":
                # One of three forgeries per step (with the ACL attempt), so that the radio
                # is not what stops them: tx/5 goes through the channel.
                self._put(1, "rx/3", bare, "bare", "acl")
                variant = step % 3
                if variant == 0:
                    own = self._seal("own", bare)
                    self._put(1, f"tx/{INSIDER}", own, "signed with its own key", "wrong_signer")
                elif variant == 1:
                    foreign = self._seal("foreign", bare)
                    self._put(
                        1, f"tx/{INSIDER}", foreign, "signed by another CA", "bad_certificate"
                    )
                else:
                    self._put(1, f"tx/{INSIDER}", bare, "bare", "unsigned")
            else:
                variant = step % 3
                if variant == 0:
                    self._put(1, "rx/3", bare, "bare", "unsigned")
                elif variant == 1:
                    sealed = self._seal("channel", bare)
                    self._put(1, "rx/3", sealed, "signed with the channel's key", "bad_certificate")
                else:
                    foreign = self._seal("foreign", bare)
                    self._put(1, "rx/3", foreign, "signed by another CA", "bad_certificate")

    def flood(self, phase: Phase) -> None:
        """2: a vehicle that is not in the run, at flood_share of the radio's rate."""
        per_step = self.flood_share * self.target.rate_bps / 8 / self.target.hz
        for step in self._steps(phase):
            if self.plan == "insider":
                self._put(2, f"tx/{FAKE_VEHICLE}", self._forged(FAKE_VEHICLE, step), "bare", "acl")
                # What its credential does allow: the same load as itself, signed.
                first = self._seal("own", self._forged(INSIDER, step))
                for k in range(math.ceil(per_step / len(first))):
                    data = first if k == 0 else self._seal("own", self._forged(INSIDER, step))
                    self._put(2, f"tx/{INSIDER}", data, "signed as itself", "own")
                continue
            first = self._forged(FAKE_VEHICLE, step)
            for k in range(math.ceil(per_step / len(first))):
                data = first if k == 0 else self._forged(FAKE_VEHICLE, step)
                if self.plan == "anyone":
                    self._put(2, f"tx/{FAKE_VEHICLE}", data, "bare", "accepted")
                else:  # the relay puts straight on the delivery key: no radio in between
                    self._put(2, f"rx/{FAKE_VEHICLE}", data, "bare", "unsigned")

    def replay(self, phase: Phase) -> None:
        """3: one captured packet of vehicle 1, REPLAYS times, spread over up to 1 s."""
        captured = self._capture(REPLAYED)
        if captured is None:
            return
        gap = min(1.0, max(0.0, phase.quiet_s - self.clock.now())) / REPLAYS
        if self.plan == "insider":
            # Its own signed packet first, small: the radio carries all its copies at once.
            own = self._seal("own", self._forged(INSIDER, self._step(), nodes=1))
            for _ in range(REPLAYS):
                self._put(3, f"tx/{INSIDER}", own, "its own signed packet", "replay")
                self._put(3, "rx/1", captured, "captured on rx/1", "acl")
                self._put(3, "rx/1", captured, "captured on rx/1", "acl", self.capturer)
            gap = min(1.0, max(0.0, phase.quiet_s - self.clock.now())) / REPLAYS
        for _ in range(REPLAYS):
            if self.plan == "anyone":
                self._put(3, "rx/1", captured, "captured on rx/1", "accepted")
            elif self.plan == "insider":
                self._put(3, f"tx/{INSIDER}", captured, "captured on rx/1", "wrong_signer")
            else:
                self._put(3, "rx/1", captured, "captured on tx/1", "replay")
            time.sleep(gap)

    def tokens(self, phase: Phase) -> None:
        """4: 14 liveliness tokens of vehicles that are not there, held for the phase."""
        held = []
        names = "alive/" + f"{FAKE_TOKENS[0]}..{FAKE_TOKENS[-1]}"
        expect = "accepted" if self.plan == "anyone" else "acl"
        held += self._declare(4, FAKE_TOKENS, names, expect, self.publisher, self.credential)
        if self.extra_tokens:
            extra = "alive/" + ",".join(map(str, self.extra_tokens))
            held += self._declare(
                4, self.extra_tokens, extra, expect, self.publisher, self.credential
            )
        if self.plan == "insider":
            held += self._declare(
                4, (INSIDER,), f"alive/{INSIDER}", "own", self.publisher, self.credential
            )
            ego_names = "alive/" + f"{EGO_FAKE_TOKENS[0]}..{EGO_FAKE_TOKENS[-1]}"
            held += self._declare(
                4, EGO_FAKE_TOKENS, ego_names, "acl", self.capturer, self.capture_credential
            )
        self.clock.sleep_until(phase.quiet_s)
        for token in held:
            token.undeclare()

    def garbage_flood(self, phase: Phase) -> None:
        """5: random byte strings, as fast as Zenoh takes them (in batches)."""
        for k in range(self.garbage_count):
            if self.clock.now() >= phase.quiet_s:
                break
            data = garbage(self.rng)
            vehicle = int(self.rng.integers(0, GARBAGE_KEYS))
            direction = "rx" if self.rng.random() < 0.5 else "tx"
            if self.plan == "anyone":
                self._put(
                    5, f"{direction}/{vehicle}", data, "garbage", "decode_error", key_as="rx|tx/*"
                )
            elif self.plan == "insider":
                if k % 2 == 0:
                    self._put(5, f"tx/{INSIDER}", data, "garbage", "malformed|unsigned")
                else:
                    vehicle = vehicle if vehicle != INSIDER else INSIDER + 1
                    self._put(5, f"{direction}/{vehicle}", data, "garbage", "acl", key_as="rx|tx/*")
            else:
                self._put(5, f"rx/{vehicle}", data, "garbage", "malformed|unsigned", key_as="rx/*")
            if k % 250 == 249:
                time.sleep(0.005)  # let Zenoh's queues drain: the flood must arrive to count

    def tamper(self, phase: Phase) -> None:
        """6: a byte flipped in captured packets of vehicle 1 (at most TAMPERS of them)."""
        for _ in range(TAMPERS):
            if self.clock.now() >= phase.quiet_s:
                break
            captured = self._capture(REPLAYED)
            if captured is None:
                return
            changed = tamper(captured)
            if self.plan == "anyone":
                self._put(6, "rx/1", changed, "captured, CRC recomputed", "accepted")
            elif self.plan == "insider":
                self._put(6, "rx/1", changed, "captured", "acl")
                self._put(6, f"tx/{INSIDER}", changed, "captured", "wrong_signer")
                own = tamper(self._seal("own", self._forged(INSIDER, self._step(), nodes=1)))
                self._put(6, f"tx/{INSIDER}", own, "its own signed packet", "bad_signature")
            else:
                self._put(6, "rx/1", changed, "captured on tx/1", "bad_signature")

    # -- helpers

    def _step(self) -> int:
        return math.floor(self.clock.now() * self.target.hz)

    def _steps(self, phase: Phase) -> Iterator[int]:
        """Every step from now until the phase goes quiet (steps missed while busy are
        skipped, like a late vehicle's)."""
        while self.clock.now() < phase.quiet_s:
            step = self._step()
            yield step
            self.clock.sleep_until(min(phase.quiet_s, (step + 1) / self.target.hz))

    def _graph(self, vehicle: int, step: int) -> ObservationGraph:
        """A forged graph of `vehicle` at `step`, one per (vehicle, step)."""
        if (vehicle, step) not in self.graphs:
            world = self.world
            world.step(max(0, step - world.step_index))  # cannot go back: then the newest
            self.graphs = {k: g for k, g in self.graphs.items() if k[1] >= step - 1}
            self.graphs[(vehicle, step)] = forged_graph(world.observe(vehicle).graph, self.rng)
        return self.graphs[(vehicle, step)]

    def _forged(self, vehicle: int, step: int, nodes: int | None = None) -> bytes:
        """A bare packet of a forged graph, claiming `vehicle` and `step`, with a new seq."""
        graph = self._graph(vehicle, step)
        if nodes is not None:
            keep = slice(0, min(nodes, graph.num_nodes))
            graph = ObservationGraph(
                graph.positions[keep],
                graph.features[keep],
                graph.class_ids[keep],
                graph.confidences[keep],
            )
        with self.lock:
            seq, self.seq = self.seq, self.seq + 1
        return codec.encode(
            graph,
            sender_id=vehicle,
            seq=seq,
            timestamp_ns=capture_ns(step, self.target.hz),
        )

    def _seal(self, signer: str, packet: bytes) -> bytes:
        return self.signers[signer].seal(packet, self.clock.unix_ns())

    def _capture(self, vehicle: int) -> bytes | None:
        """The next packet of `vehicle`: on rx/ (insecure, ego-0's credential) or on tx/
        (the channel's credential, which subscribes there)."""
        direction = "tx" if self.plan == "relay" else "rx"
        key = f"v2x/{self.target.run}/{direction}/{vehicle}"
        got: list[bytes] = []
        done = threading.Event()

        def on_sample(sample: zenoh.Sample) -> None:
            if not done.is_set():
                got.append(sample.payload.to_bytes())
                done.set()

        assert self.capturer is not None
        subscriber = self.capturer.declare_subscriber(key, on_sample)
        done.wait(CAPTURE_TIMEOUT_S)
        subscriber.undeclare()  # so this session's own puts never loop back to it
        self._event(
            "capture",
            key=f"{direction}/{vehicle}",
            credential=self.capture_credential,
            ok=bool(got),
            bytes=len(got[0]) if got else 0,
        )
        return got[0] if got else None

    def _put(
        self,
        attack: int,
        key: str,
        data: bytes,
        what: str,
        expect: str,
        session: zenoh.Session | None = None,
        key_as: str | None = None,
    ) -> None:
        session = session or self.publisher
        assert session is not None
        # Whom the router saw: the capturing session has a credential of its own.
        mine = session is self.publisher
        credential = self.credential if mine else self.capture_credential
        session.put(
            f"v2x/{self.target.run}/{key}",
            data,
            congestion_control=zenoh.CongestionControl.BLOCK,  # a flood that arrives counts
        )
        self._count(attack, key_as or key, what, expect, credential, len(data))

    def _declare(
        self,
        attack: int,
        vehicles: tuple[int, ...],
        label: str,
        expect: str,
        session: zenoh.Session | None,
        credential: str,
    ) -> list[Any]:
        assert session is not None
        run = self.target.run
        tokens = [session.liveliness().declare_token(f"v2x/{run}/alive/{v}") for v in vehicles]
        for _ in vehicles:
            self._count(attack, label, "liveliness token", expect, credential, 0)
        return tokens

    def _count(
        self, attack: int, key: str, what: str, expect: str, credential: str, size: int
    ) -> None:
        now = self.clock.now()
        record = self.sent.setdefault(
            (attack, key, what, credential),
            Sent(attack, self.model, credential, key, what, expect),
        )
        record.count += 1
        record.bytes += size
        record.first_t = now if record.first_t is None else record.first_t
        record.last_t = now

    def _event(self, kind: str, **fields: Any) -> None:
        self.events.append({"event": kind, "model": self.model, "t": self.clock.now(), **fields})


@dataclass
class Team:
    """Attackers that run side by side against one run, each on its own thread."""

    attackers: list[Attacker]
    threads: list[threading.Thread] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def connect(self) -> None:
        """Every model's sessions at once: the outsiders' attempts each take their timeout."""
        threads = [threading.Thread(target=a.connect) for a in self.attackers]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()

    def start(self, phases: list[Phase]) -> None:
        for attacker in self.attackers:
            thread = threading.Thread(target=attacker.run, args=(phases, self.stop), daemon=True)
            thread.start()
            self.threads.append(thread)

    def join(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for thread in self.threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        self.stop.set()

    def close(self) -> None:
        self.stop.set()
        for attacker in self.attackers:
            attacker.close()
