"""The ego process: receives teammates' packets from the channel, runs NOPE, scores it.

    v2x/<run>/rx/** --verify (secured runs)--> decode
                    --> pair with the ego's own observation at the capture step
                    --NOPE (inference worker, batched)--> score against ground truth --> log

In a secured run (the default) every arrival is first opened by a codec.envelope.Verifier
under the run's CA: a packet that fails (its reason: codec.envelope.REASONS) is counted and
logged as "rejected", and never decoded or scored.

The ego is connected vehicle k. It steps its own copy of the world in lockstep with real
time (the vehicles' schedule) and keeps, for the last `history_steps` steps, its own
observation and a frozen snapshot of the world (v2x.ego_truth.Snapshot). A packet says when
it was captured (`v2x.runtime.step_of`), so the ego pairs it with its own observation of
that same step, and the snapshot of that step gives the ground truth the pair is scored
against (v2x.ego_truth explains how).

Two processes. NOPE runs in an inference worker (`InferenceWorker`), a process of its own
at a lower priority that receives batches of graph pairs through a pipe and answers with
the predictions. The ego process itself only does short work at the normal priority:
stamping and decoding arrivals, stepping its world, ground truth, the tracker, bookkeeping. Why: a
Python thread that runs inference holds the interpreter lock most of the time, and when
the operating system leaves it waiting for a core (a busy machine, or the vehicles' burst
of work at every step), Zenoh's callback thread cannot even stamp an arrival; measured
latencies then grew by up to 1.5 s. The worker also keeps torch out of the ego process.

Inference keeps up by batching and by dropping what it cannot do. One batch is out at a
time, the ego goes on receiving meanwhile; at most one packet per teammate waits (the
newest: an older one still waiting is counted as a skipped pair, "superseded"); the next
batch takes the oldest waiting pairs, as many as the worker does in about `batch_s` at its
measured cost per pair (1 to `max_batch`): full batches when it is fast, and results that
are still fresh when it is starved of CPU. The worker never waits for the ego: when an
answer is back, the next batch leaves before the answer is scored, and a batch's ground
truth is worked out while the worker runs it.

The ego remembers (v2x.ego_tracking): one nope.tracking TrackedEgo over all its teammates
takes its own odometry at every step it observes, the tracked decision on every scored
pair (with the packet's odometry and the worker's prediction), and the leaving of a
teammate; every step it logs a "track" event per tracked teammate. With the team layer
(`EgoConfig.team`, v2x.ego_team) it also matches teammates with one another, in the room
its own pairs leave in each batch, and logs a "team" event per step.

The process around it (its world, worker and session, and start-up before real time) is
v2x.ego_process.run_ego.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from codec import DecodeError, Packet, decode
from codec.envelope import Rejected
from nope import noise_estimate
from nope.graph import ObservationGraph
from nope.pose import relative_pose
from nope.sensor_noise import SensorNoise
from nope.team import TeamConfig
from nope.tracking.decisions import TrackedDecisions
from v2x.ego_stats import EgoStats
from v2x.ego_team import EgoTeam, TeamJob
from v2x.ego_tracking import EgoTracking
from v2x.ego_truth import Snapshot, Truth, ground_truth, score, team_truth
from v2x.inference_worker import BatchResult, InferenceWorker, PairResult, WorkerError
from v2x.runtime import (
    EventLog,
    RunClock,
    SharedFlag,
    is_vehicle_id,
    parent_alive,
    step_of,
)
from v2x.transport import vehicle_of
from v2x.trust import verifier_for
from v2x.world import Observation, World, WorldConfig
from v2x.world.world import DIGEST_EVERY_STEPS

RESULT_WAIT_AT_STOP_S = 2.0  # the batch still out when the run ends may finish this long


@dataclass
class EgoConfig:
    run: str
    vehicle: int  # the ego is this connected vehicle
    connect: list[str]  # router endpoints
    world: WorldConfig
    seed: int
    duration_s: float  # the vehicles capture steps before this run time
    end_s: float  # the ego listens until this run time (duration plus a grace period)
    checkpoint: str | None = None  # None: the shipped default model
    # overrides of the model's geometric-matcher settings, e.g. {"alternatives": 1}
    geomatch: dict[str, Any] = field(default_factory=dict)
    log_path: str | None = None
    keys: str | None = None  # the run's key store (v2x.identity); None: an insecure run
    history_steps: int = 50  # own observations kept: 5 s at 10 Hz, far beyond any latency
    max_batch: int = 16
    batch_s: float = 0.2  # aim of a batch's inference time
    threads: int = 1  # torch threads of the worker; the cores are shared with the vehicles
    # The team layer (v2x.ego_team): TeamConfig overrides, e.g. {"pairs_per_frame": 24};
    # None runs without it.
    team: dict[str, Any] | None = None
    # nope.tracking.TrackedDecisions overrides of its own tracks and the team's, e.g.
    # {"guided_fixes": False}
    decisions: dict[str, Any] = field(default_factory=dict)
    # A batch that carries teammate pairs is sized to take about this long at the worker:
    # the ego's own pairs of a step arrive within some 50 ms and need most of the rest of
    # the 100 ms step, so a teammate pair must not hold them up for more than this.
    team_batch_s: float = 0.02
    # Estimate each teammate's sensor noise from verified matches (nope.noise_estimate) and
    # assume it where it disagrees with the declaration; False: trust what packets declare.
    estimate_noise: bool = True
    # Niceness of the inference worker: the vehicles and the channel must keep real time,
    # while inference is the elastic load (it skips the pairs it has no time for), so on a
    # busy machine the worker yields the cores to them.
    nice: int = 5


@dataclass(slots=True)
class Arrival:
    monotonic: float  # time.monotonic() when Zenoh handed over the sample
    sender: str  # vehicle id from the rx key
    payload: bytes


@dataclass(slots=True)
class Waiting:
    """A decoded teammate packet waiting for inference."""

    arrival_t: float
    mate: int
    step: int
    packet: Packet


@dataclass
class Batch:
    """Pairs out at the inference worker, with their ground truth (worked out once the
    batch has left; None for a packet that does not fit the ego's snapshot) and the ego's
    graphs, then the team layer's teammate pairs (after them in the worker's batch)."""

    pairs: list[Waiting]
    truths: list[Truth | None]
    egos: list[ObservationGraph]
    team: list[TeamJob] = field(default_factory=list)


# ------------------------------------------------------------------ the ego


class Ego:
    def __init__(self, config: EgoConfig, worker: InferenceWorker, world: World, log: EventLog):
        self.config = config
        self.worker = worker
        self.worker_alive = True
        self.world = world
        self.log = log
        self.own = str(config.vehicle)
        self.inbox: queue.SimpleQueue[Arrival] = queue.SimpleQueue()
        self.membership: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()
        decisions = TrackedDecisions(**config.decisions)
        self.tracking = EgoTracking(log.event, config.vehicle, decisions=decisions)
        self.team: EgoTeam | None = None
        if config.team is not None:
            conf = TeamConfig(**config.team)
            self.team = EgoTeam(log.event, config.vehicle, conf, config.history_steps, decisions)
        # A secured run trusts only packets signed by the run's vehicles.
        self.verifier = verifier_for(config.keys) if config.keys is not None else None
        self.history: OrderedDict[int, tuple[Observation, Snapshot]] = OrderedDict()
        self.waiting: dict[int, Waiting] = {}  # teammate -> its newest unscored packet
        self.out: Batch | None = None  # the batch at the worker
        # Seconds per pair at the worker: first from its warm-up batch, then from every batch.
        self.pair_cost_s = worker.pair_s
        self.stats = EgoStats()
        self.clock: RunClock | None = None
        self.noise = noise_estimate.NoiseEstimates() if config.estimate_noise else None
        self.assumed_noise: dict[int, SensorNoise | None] = {}  # the last one logged, per mate

    # -- Zenoh threads: keep them short, the loop does the work

    def on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        sender = vehicle_of(str(sample.key_expr))
        self.inbox.put(Arrival(time.monotonic(), sender, sample.payload.to_bytes()))

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        name = vehicle_of(str(sample.key_expr))
        if not is_vehicle_id(name):
            return
        kind = "join" if sample.kind == zenoh.SampleKind.PUT else "leave"
        self.log.event(kind, ego=self.config.vehicle, vehicle=name)
        if name != self.own:  # for the tracker, which only the loop touches
            self.membership.put((kind, int(name)))

    # -- the loop

    def run(self, clock: RunClock, stop: SharedFlag, parent: int) -> None:
        self.clock = clock
        hz = self.world.config.hz
        next_step = max(0, math.ceil(clock.now() * hz - 1e-9))
        self.world.step(next_step - self.world.step_index)
        while not stop.is_set() and parent_alive(parent):
            now = clock.now()
            if now >= self.config.end_s:
                break
            due = next_step / hz
            if now >= due and due < self.config.duration_s:
                self.collect()  # an answer that is back sends the next batch out first
                next_step = self.tick(next_step, now, hz) + 1
                continue
            self.drain()
            self.collect()
            if self.out is None and (self.waiting or (self.team and self.team.waiting)):
                self.submit()
            wake = due if due < self.config.duration_s else self.config.end_s
            # While a batch is out, look for its answer every 5 ms.
            longest = 0.005 if self.out is not None else 0.05
            self.wait_for_arrival(min(longest, max(0.0, wake - clock.now())))
        self.drain()
        deadline = time.monotonic() + RESULT_WAIT_AT_STOP_S
        while self.out is not None and time.monotonic() < deadline:
            self.collect(submit_next=False)
            time.sleep(0.005)
        leftovers = list(self.waiting.values()) + (self.out.pairs if self.out else [])
        for w in leftovers:
            self.skip("at_stop", w.mate, w.step)
        self.waiting.clear()
        self.out = None

    def tick(self, step: int, now: float, hz: float) -> int:
        """Observe the world at every step from `step` up to the current one.

        Unlike a vehicle the ego need not skip when it is late: its observation of a step
        is the same whenever it is made, and teammates' packets of that step still need
        it. Only steps that would already have left the history are skipped.
        """
        current = max(step, math.floor(now * hz))
        first = max(step, current - self.config.history_steps + 1)
        if first > step:
            self.stats.ticks_skipped += first - step
            self.log.event("ego_behind", ego=self.config.vehicle, steps=first - step)
        for s in range(first, current + 1):
            self.world.step(s - self.world.step_index)
            own = self.world.observe(self.config.vehicle)
            if s % DIGEST_EVERY_STEPS == 0:
                self.log.event("world_digest", step=s, digest=self.world.digest())
            self.history[s] = (own, Snapshot(self.world))
            self.track_frame(s)
            if self.team is not None:
                self.team.tick(s, self.tracking.tracker, self.team_truth)
        while len(self.history) > self.config.history_steps:
            self.history.popitem(last=False)
        return current

    def track_frame(self, step: int) -> None:
        """The tracker's frame of the step just observed: the ego's own odometry first (so
        that every pair of this step is decided after it), then every track's event."""
        try:
            odometry = self.world.odometry(self.config.vehicle)
        except ValueError:  # before the odometry's reference step: nothing to track with
            return
        self.tracking.ego_odometry(odometry)
        here = self.world.vehicle_pose(self.config.vehicle)
        self.tracking.frame(step, lambda mate: relative_pose(here, self.world.vehicle_pose(mate)))
        self.stats.tracker_s = self.tracking.total_s
        self.stats.tracking_errors = self.tracking.errors

    def team_truth(
        self, step: int, packets: dict[int, Packet]
    ) -> tuple[dict[int, np.ndarray], set[int]]:
        """The team layer's truth at `step` (v2x.ego_truth.team_truth)."""
        assert self.team is not None
        own, past = self.history[step]
        return team_truth(past, own, packets, self.team.team.members)

    def wait_for_arrival(self, timeout: float) -> None:
        try:
            self.handle(self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait())
        except queue.Empty:
            pass

    def drain(self) -> None:
        while True:
            try:
                kind, mate = self.membership.get_nowait()
            except queue.Empty:
                break
            if kind == "leave":
                self.tracking.leave(mate)
                if self.team is not None:
                    self.team.leave(mate)
            else:
                self.tracking.join(mate)
        while True:
            try:
                self.handle(self.inbox.get_nowait())
            except queue.Empty:
                return

    def handle(self, arrival: Arrival) -> None:
        assert self.clock is not None
        t = arrival.monotonic - self.clock.epoch_monotonic
        size = len(arrival.payload)
        self.stats.received += 1
        self.stats.received_bytes += size
        payload = arrival.payload
        if self.verifier is not None:
            try:
                key_sender = int(arrival.sender) if is_vehicle_id(arrival.sender) else -1
                now_ns = self.clock.unix_ns(arrival.monotonic)
                payload = self.verifier.open(payload, now_ns, sender=key_sender).packet
            except Rejected as rejected:  # never scored, never fatal: counted by reason
                self.stats.rejections.add(rejected.reason, arrival.sender)
                self.log.event(
                    "rejected",
                    t_arrival=t,
                    ego=self.config.vehicle,
                    sender=arrival.sender,
                    reason=rejected.reason,
                    bytes=size,
                )
                return
            self.stats.verified += 1
        try:
            packet = decode(payload)
        except DecodeError as error:  # garbage on the air: count it, never stop for it
            self.stats.decode_errors += 1
            self.log.event(
                "decode_error",
                t_arrival=t,
                ego=self.config.vehicle,
                sender=arrival.sender,
                bytes=size,
                error=str(error),
            )
            return
        self.stats.decoded += 1
        step = step_of(packet.timestamp_ns, self.world.config.hz)
        self.log.event(
            "arrival",
            t_arrival=t,
            ego=self.config.vehicle,
            sender=arrival.sender,
            seq=packet.seq,
            step=step,
            capture=packet.timestamp_ns / 1e9,
            bytes=size,
            nodes=packet.graph.num_nodes,
            dropped=packet.original_num_nodes - packet.graph.num_nodes,
        )
        if arrival.sender == self.own:
            self.stats.own += 1
            return
        if not is_vehicle_id(arrival.sender) or packet.sender_id != int(arrival.sender):
            self.skip("sender_mismatch", packet.sender_id, step)
            return
        mate = int(arrival.sender)
        # Well-formed packets the model or the world cannot take (another model's feature
        # width, a vehicle this world does not have) are skipped, never fatal.
        if packet.graph.num_nodes and packet.graph.feature_dim != self.worker.input_dim:
            self.skip("feature_dim", mate, step)
            return
        if mate >= self.world.num_connected:
            self.skip("unknown_vehicle", mate, step)
            return
        older = self.waiting.get(mate)
        if older is not None:
            self.skip("superseded", mate, older.step)
        if self.noise is not None:
            self.assume_noise(mate, step, packet.graph)
        self.waiting[mate] = Waiting(t, mate, step, packet)
        if self.team is not None and mate not in self.tracking.left:  # as for its tracks
            self.team.packet(mate, step, packet)

    def assume_noise(self, mate: int, step: int, graph: ObservationGraph) -> None:
        """Put the noise the ego assumes for the teammate's sensor on its graph: the declared
        one while the estimate agrees with it, else the estimate (logged when it changes)."""
        declared = graph.noise
        graph.noise = self.noise.effective(mate, declared)
        if graph.noise != self.assumed_noise.get(mate, declared):
            self.log.event(
                "noise",
                ego=self.config.vehicle,
                mate=mate,
                step=step,
                declared=None if declared is None else dataclasses.asdict(declared),
                assumed=None if graph.noise is None else dataclasses.asdict(graph.noise),
                samples=self.noise.samples(mate),
            )
        self.assumed_noise[mate] = graph.noise

    def skip(self, reason: str, mate: int, step: int) -> None:
        self.stats.skipped[reason] = self.stats.skipped.get(reason, 0) + 1
        self.log.event("pair_skipped", ego=self.config.vehicle, reason=reason, mate=mate, step=step)

    def submit(self) -> None:
        """Send the oldest waiting pairs (up to max_batch) to the worker, then work out their
        truth while it runs them: the worker never waits for the ego's bookkeeping."""
        newest = next(reversed(self.history)) if self.history else -1
        ready: list[Waiting] = []
        for mate, w in list(self.waiting.items()):
            if w.step > newest:
                continue  # the ego has not observed that step yet (it is running late)
            del self.waiting[mate]
            if not self.worker_alive:
                self.skip("inference_error", mate, w.step)
            elif w.step not in self.history:
                self.skip("stale", mate, w.step)  # older than the history, or a skipped tick
            else:
                ready.append(w)
        ready.sort(key=lambda w: w.step)  # oldest first: they are the nearest to going stale
        take = max(1, min(self.config.max_batch, int(self.config.batch_s / self.pair_cost_s)))
        for w in ready[take:]:
            self.waiting[w.mate] = w  # back in line for the next batch
        batch = Batch(ready[:take], [], [self.history[w.step][0].graph for w in ready[:take]])
        if self.team is not None and self.worker_alive:
            # The team's pairs ride along in the room the ego's own have left, in a batch
            # short enough that the ego's own pairs arriving meanwhile need not wait long.
            room = min(take, int(self.config.team_batch_s / self.pair_cost_s))
            batch.team = self.team.take(room - len(batch.pairs))
        if not batch.pairs and not batch.team:
            return
        egos = batch.egos + [job.graph_a for job in batch.team]
        mates = [w.packet.graph for w in batch.pairs] + [job.graph_b for job in batch.team]
        try:
            self.worker.submit(egos, mates)
        except WorkerError as error:
            self._worker_failed(error, batch.pairs, batch.team)
            return
        self.out = batch
        for w in batch.pairs:  # None: the packet does not fit the ego's snapshot of its step
            own, past = self.history[w.step]
            batch.truths.append(ground_truth(past, own, w.mate, w.packet, self.worker.max_nodes))

    def collect(self, submit_next: bool = True) -> None:
        """Score the batch at the worker if its answer is back, once the next batch is out
        (`submit_next`: the loop's case; not at the stop, when nothing new may leave)."""
        if self.out is None:
            return
        try:
            result = self.worker.result()
        except WorkerError as error:
            self._worker_failed(error, self.out.pairs, self.out.team)
            self.out = None
            return
        if result is None:
            return
        batch, self.out = self.out, None
        if result.error is not None:
            self.log.event("inference_error", ego=self.config.vehicle, error=result.error)
            for w in batch.pairs:
                self.skip("inference_error", w.mate, w.step)
            if self.team is not None:
                self.team.lost(batch.team)
            return
        # Exponential average: follows the worker's share of the CPU within a few batches.
        self.pair_cost_s = 0.7 * self.pair_cost_s + 0.3 * result.seconds / len(result.pairs)
        if submit_next:
            self.submit()  # the next batch leaves first: the worker runs it meanwhile
        for w, truth, own, prediction in zip(batch.pairs, batch.truths, batch.egos, result.pairs):
            if truth is None:
                self.skip("truth_mismatch", w.mate, w.step)
            else:
                self.record(w, truth, own, prediction, result)
        if self.team is not None:
            for job, prediction in zip(batch.team, result.pairs[len(batch.pairs) :]):
                self.team.result(job, prediction)

    def _worker_failed(
        self, error: Exception, pairs: list[Waiting], team: list[TeamJob] | None = None
    ) -> None:
        self.worker_alive = False
        self.log.event("inference_error", ego=self.config.vehicle, error=str(error))
        for w in pairs:
            self.skip("inference_error", w.mate, w.step)
        if self.team is not None:
            self.team.lost(team or [])

    def record(
        self,
        w: Waiting,
        truth: Truth,
        ego_graph: ObservationGraph,
        prediction: PairResult,
        result: BatchResult,
    ) -> None:
        scored = score(truth, prediction.matches, prediction.overlap, prediction.pose)
        counts = scored.counts
        self.stats.counts.tp += counts.tp
        self.stats.counts.fp += counts.fp
        self.stats.counts.fn += counts.fn
        overlap = prediction.overlap
        if self.noise is not None:
            self.noise.learn(w.mate, ego_graph, w.packet.graph, prediction)
        self.stats.pairs += 1
        self.stats.overlap_correct += overlap == truth.overlap
        assert self.clock is not None
        age = self.clock.now() - w.step / self.world.config.hz  # when scored
        tracked = self.tracking.decide(
            w.mate,
            w.step,
            ego_graph,
            w.packet.graph,
            w.packet.odometry,
            prediction,
            truth.pose,
        )
        self.stats.tracker_s = self.tracking.total_s
        self.stats.tracking_errors = self.tracking.errors
        if self.team is not None and self.tracking.last_decision is not None:
            self.team.vet_direct(w.mate, ego_graph, w.packet.graph, self.tracking.last_decision)
        self.log.event(
            "pair",
            ego=self.config.vehicle,
            mate=w.mate,
            step=w.step,
            age_s=age,
            overlap=overlap,
            overlap_true=truth.overlap,
            tp=counts.tp,
            fp=counts.fp,
            fn=counts.fn,
            pe_m=scored.pe_m,
            re_deg=scored.re_deg,
            pose_source=prediction.pose_source,
            batch=len(result.pairs),
            infer_s=result.seconds,
            **tracked,
        )
