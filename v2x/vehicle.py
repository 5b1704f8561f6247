"""A vehicle process of the emulator: its own copy of the world, observed and sent at 10 Hz.

    World(config, seed) --step--> observe(vehicle), odometry(vehicle)
        --codec.encode(budget - envelope)--> sign (secured runs: v2x.trust) --> put on
    v2x/<run>/tx/<vehicle>  (and a liveliness token v2x/<run>/alive/<vehicle> while it runs)

Timing. Step s of the world is captured at run time s / hz exactly (`v2x.runtime.capture_ns`
stamps the packet). The process sleeps to that wall-clock schedule; when it wakes up after
the slot of step s + 1 has begun it is more than a frame behind, so it skips straight to the
current step and counts the frames it missed, instead of drifting further and further behind
real time.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

import codec
from codec.envelope import Signer
from codec.principals import vehicle_name
from v2x.runtime import (
    Control,
    EventLog,
    RunClock,
    capture_ns,
    child_setup,
    is_vehicle_id,
    parent_alive,
    wait_for_go,
)
from v2x.shaper import auto_budget
from v2x.transport import (
    alive_all,
    alive_key,
    declare_data_publisher,
    open_session,
    tx_key,
    vehicle_of,
)
from v2x.trust import credentials_for, signer_for
from v2x.world import World, WorldConfig
from v2x.world.world import DIGEST_EVERY_STEPS


@dataclass
class VehicleConfig:
    run: str
    vehicle: int  # index of the connected vehicle in the world
    connect: list[str]  # router endpoints
    world: WorldConfig
    seed: int
    duration_s: float  # no step is captured at or after this run time
    rate_bps: float
    mode: str  # "shared" or "per-sender": who shares the radio, for the auto budget
    budget: int | None  # bytes per packet; None = auto from the rate and the live vehicles
    log_path: str | None = None
    keys: str | None = None  # the run's key store (v2x.identity); None: an insecure run


@dataclass
class VehicleStats:
    sent: int = 0
    sent_bytes: int = 0
    skipped_frames: int = 0  # steps never captured because the process was behind
    encode_errors: int = 0  # frames not sent: the budget is below the smallest packet
    lateness_max_s: float = 0.0  # publish time minus capture time, worst case


class Membership:
    """The vehicle ids whose liveliness tokens are up, fed by a liveliness subscriber."""

    def __init__(self, own: str, on_join: Callable[[], None] | None = None):
        self.own = own
        self.alive: set[str] = {own}  # a vehicle counts itself even before its token echoes
        self.lock = threading.Lock()
        self.on_join = on_join  # a teammate appeared (it needs our certificate)

    def on_sample(self, sample: zenoh.Sample) -> None:
        name = vehicle_of(str(sample.key_expr))
        if not is_vehicle_id(name) or name == self.own:
            return
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                joined = name not in self.alive
                self.alive.add(name)
            else:
                joined = False
                self.alive.discard(name)
        if joined and self.on_join is not None:
            self.on_join()

    def count(self) -> int:
        with self.lock:
            return len(self.alive)


def packet_budget(config: VehicleConfig, hz: float, alive: int) -> int | None:
    """The payload budget of the next packet; None when the rate cannot carry any packet."""
    if config.budget is not None:
        return config.budget
    sharing = alive if config.mode == "shared" else 1  # per-sender: a radio of one's own
    try:
        return auto_budget(config.rate_bps, hz, max(1, sharing))
    except ValueError:
        return None


def run_vehicle(config: VehicleConfig, control: Control) -> None:
    """Body of a vehicle process: start, then observe and send until the run ends."""
    parent = child_setup()
    log = EventLog(config.log_path, f"vehicle-{config.vehicle}")
    name = str(config.vehicle)
    try:
        world = World(config.world, config.seed)
        if not 0 <= config.vehicle < world.num_connected:
            raise ValueError(f"vehicle {config.vehicle} is not one of {world.num_connected}")
        signer = credentials = None
        if config.keys is not None:  # a secured run: TLS to the router, signed packets
            signer = signer_for(config.keys, config.vehicle)
            credentials = credentials_for(config.keys, vehicle_name(config.vehicle))
        session = open_session("client", connect=config.connect, credentials=credentials)
    except Exception as error:  # noqa: BLE001 - reported to the orchestrator, then exit
        message = f"{type(error).__name__}: {error}"
        log.event("error", vehicle=config.vehicle, error=message)
        control.report("error", log.proc, message)
        log.close()
        return
    stats = VehicleStats()
    try:
        membership = Membership(name, signer.send_certificate if signer else None)
        watcher = session.liveliness().declare_subscriber(
            alive_all(config.run), membership.on_sample, history=True
        )
        token = session.liveliness().declare_token(alive_key(config.run, name))
        publisher = declare_data_publisher(session, tx_key(config.run, name))
        # One frame before the start, thrown away: first calls pay for lazy imports and
        # caches (tens of ms), which would otherwise make step 0 late.
        codec.encode(world.observe(config.vehicle).graph, odometry=world.odometry(config.vehicle))
        log.event("vehicle_start", vehicle=config.vehicle, pid=os.getpid())
        control.report("ready", log.proc)
        clock = wait_for_go(control, parent, log)
        if clock is not None:
            log.event("running", vehicle=config.vehicle, cpu_s=time.process_time())
            _send_loop(
                config, control, parent, clock, world, publisher, membership, signer, log, stats
            )
            # Stay until the run ends, so that a token going away before then always means a
            # vehicle that left the run (it was killed or stopped).
            while clock.now() < config.duration_s and not control.stop.wait(0.05):
                if not parent_alive(parent):
                    break
        token.undeclare()
        watcher.undeclare()
    finally:
        cpu = time.process_time()  # all threads of this process, Zenoh's included
        log.event("vehicle_stop", vehicle=config.vehicle, cpu_s=cpu, **_stats_dict(stats))
        session.close()
        log.close()


def _stats_dict(stats: VehicleStats) -> dict[str, Any]:
    return {
        "sent": stats.sent,
        "sent_bytes": stats.sent_bytes,
        "skipped_frames": stats.skipped_frames,
        "encode_errors": stats.encode_errors,
        "lateness_max_s": stats.lateness_max_s,
    }


def _send_loop(
    config: VehicleConfig,
    control: Control,
    parent: int,
    clock: RunClock,
    world: World,
    publisher: zenoh.Publisher,
    membership: Membership,
    signer: Signer | None,
    log: EventLog,
    stats: VehicleStats,
) -> None:
    hz = world.config.hz
    dt = 1.0 / hz
    last_step = math.ceil(config.duration_s * hz) - 1  # steps 0..last_step are captured
    # A vehicle that joins a running run starts at the current step: the steps before it
    # joined are not "skipped", it was not there.
    step = max(0, math.ceil(clock.now() * hz - 1e-9))
    world.step(step - world.step_index)
    seq = 0
    budget_logged: int | None = -1  # no budget is -1: the first one is always logged
    while step <= last_step and not control.stop.is_set() and parent_alive(parent):
        if not clock.sleep_until(step * dt, control.stop):
            break
        current = math.floor(clock.now() * hz)
        if current > step:  # woke up after the next slot began: skip to the present
            stats.skipped_frames += current - step
            log.event("skipped", vehicle=config.vehicle, frames=current - step, step=current)
            step = current
            if step > last_step:
                break
        world.step(step - world.step_index)
        observation = world.observe(config.vehicle)
        if step % DIGEST_EVERY_STEPS == 0:  # the report checks every copy agrees
            log.event("world_digest", step=step, digest=world.digest())
        alive = membership.count()
        budget = packet_budget(config, hz, alive)
        if budget != budget_logged:
            log.event("budget", vehicle=config.vehicle, budget=budget, alive=alive)
            budget_logged = budget
        try:
            if budget is None:
                raise ValueError("the rate cannot carry a single packet per vehicle")
            generated_ns = clock.unix_ns()
            # The envelope's bytes count in the budget: the graph gets what is left.
            envelope = signer.overhead(generated_ns) if signer is not None else 0
            data = codec.encode(
                observation.graph,
                budget=budget - envelope,
                sender_id=config.vehicle,
                seq=seq % 2**32,
                timestamp_ns=capture_ns(step, hz),
                odometry=world.odometry(config.vehicle),  # the ego tracks teammates with it
            )
            if signer is not None:
                data = signer.seal(data, generated_ns)
        except ValueError as error:  # budget below the smallest packet: nothing to send
            stats.encode_errors += 1
            log.event("encode_error", vehicle=config.vehicle, step=step, error=str(error))
            step += 1
            continue
        publisher.put(data)  # BLOCK publisher: waits rather than losing the packet
        sent_at = clock.now()
        lateness = sent_at - step * dt
        stats.sent += 1
        stats.sent_bytes += len(data)
        stats.lateness_max_s = max(stats.lateness_max_s, lateness)
        log.event(
            "sent",
            vehicle=config.vehicle,
            seq=seq,
            step=step,
            bytes=len(data),
            nodes=observation.graph.num_nodes,
            lateness_s=lateness,
        )
        seq += 1
        step += 1
