"""The orchestrator of `v2x emulate`: a whole V2X run as separate processes over real Zenoh.

    router (embedded, or --connect to one) <- channel (v2x.channel.run_channel)
                                            <- N vehicles (v2x.vehicle.run_vehicle)
                                            <- K egos (v2x.ego_process.run_ego)

It starts every child with the multiprocessing "spawn" context, waits until each has
reported ready, fixes the run's epoch (the instant of step 0) and lets them go; then it
prints a progress line per second, stops the children in order (vehicles and egos, then the
channel, then the router) and writes the report.

Everything the report says comes from the children's event logs (one JSON-lines file per
process, one flushed line per event), never from their return values: a run cut short by
Ctrl-C or by a killed process still has its log, and the report describes what happened up
to then. docs/emulator.md documents the processes, keys, clock, budgets and report fields.

Imports of Zenoh, the world and torch stay inside functions: `v2x --help` must not pay them.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import secrets
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from v2x.emulator.children import Child, Secured, channel_main, router_main
from v2x.emulator.options import EmulateOptions
from v2x.emulator.report import LogReader, Report, merge_logs, parts_dir_for, summary_text
from v2x.outputs import write_text
from v2x.runtime import Control, EventLog, RunClock, SharedFlag
from v2x.world import sensor_kernels

# A child gets this long to exit by itself before terminate, then kill. An ego needs its
# last batch, its worker's stop and its Zenoh session's close; with 20 vehicles on 2 cores
# that took 5.6 s (the session's close alone 3 s).
STOP_TIMEOUT_S = 10.0
# Between "all ready" and step 0: liveliness news reaches everyone, and the start-up work
# that goes on after "ready" settles (with 0.5 s, 20 vehicles on a busy 2-core machine saw
# the first second of packets take up to 2 s through Zenoh; with a long lead-in, 0.5 s).
LEAD_IN_S = 2.0
Printer = Callable[[str], None]


class _Interrupted(Exception):
    """SIGTERM, handled like Ctrl-C."""


def _raise_interrupted(signum: int, frame: Any) -> None:
    raise _Interrupted


class Orchestrator:
    """One run: start() the children, run() it, shutdown() in order, then report()."""

    def __init__(self, options: EmulateOptions, printer: Printer = print):
        from v2x.world import DatasetConfig, WorldConfig

        self.options = options
        self.printer = printer
        self.world = (
            DatasetConfig.load(options.world_config).world
            if options.world_config
            else WorldConfig()
        )
        if options.world is not None:
            self.world.backend = options.world
        self.run_id = options.run or f"emu-{os.getpid()}-{secrets.token_hex(3)}"
        if options.events_path is None:  # logs only for the report: a scratch directory
            self.parts = Path(tempfile.mkdtemp(prefix="v2x-emulate-"))
        else:
            self.parts = parts_dir_for(options.events_path)
            self.parts.mkdir(parents=True, exist_ok=True)
            for old in self.parts.glob("*.jsonl"):  # a previous run's logs, same directory
                old.unlink()
        self.ctx = mp.get_context("spawn")
        # Shared memory without locks (see v2x.runtime.SharedFlag): a killed child can
        # never leave one of these locked.
        self.epoch = self.ctx.RawValue("d", 0.0)
        self.stop = SharedFlag(self.ctx)  # vehicles and egos
        self.channel_stop = SharedFlag(self.ctx)
        self.router_stop = SharedFlag(self.ctx)
        self.log = EventLog(self.parts / "orchestrator.jsonl", "orchestrator")
        self.children: list[Child] = []
        self.connect = list(options.connect)
        self.clock = RunClock.from_epoch(time.time())  # the real epoch is fixed in run()
        self.secured: Secured | None = None  # None: an insecure run
        self.scratch_keys: str | None = None  # a key store issued for this run only
        self.started = False  # step 0 happened
        self.interrupted = False
        self.times = os.times()

    # -- starting

    def spawn(self, name: str, target: Callable[..., None], *args: Any) -> None:
        process = self.ctx.Process(target=target, args=args, name=name)
        process.start()
        self.children.append(Child(name, process))
        self.log.event("spawn", name=name, pid=process.pid)

    def spawn_with_control(
        self, name: str, target: Callable[..., None], stop: Any, *args: Any
    ) -> None:
        """Spawn a child whose last argument is its Control (own ready pipe, shared flags)."""
        mine, theirs = self.ctx.Pipe(duplex=False)
        self.spawn(name, target, *args, Control(theirs, self.epoch, stop))
        theirs.close()  # only the child holds the sending end: its death closes the pipe
        self.children[-1].ready = mine

    def start(self) -> str | None:
        """Start every child and wait until all are ready; an error message if not."""
        from v2x.ego import EgoConfig
        from v2x.ego_process import run_ego
        from v2x.transport import accepts_connections, free_endpoint
        from v2x.vehicle import VehicleConfig, run_vehicle

        o = self.options
        self.log.event("run", run=self.run_id, options=vars(o), pid=os.getpid())
        # The world's compiled kernels: once here, so that a fresh install does not have
        # every vehicle compile them at the same time (and later runs load them faster).
        sensor_kernels.warm()
        if not o.insecure:
            self.secured = self._secure()
        keys = self.secured.keys if self.secured else None
        if not self.connect:
            endpoint = free_endpoint()
            if self.secured:  # mutual TLS on the same free port
                endpoint = "tls/" + endpoint.removeprefix("tcp/")
            router_log = str(self.parts / "router.jsonl")
            self.spawn(
                "router", router_main, [endpoint], self.router_stop, router_log, self.secured
            )
            if not accepts_connections(endpoint, 10.0):
                return f"the embedded router did not open {endpoint}"
            self.connect = [endpoint]
        self.log.event("router", connect=self.connect)
        expected = set()
        if o.channel:
            log_path = str(self.parts / "channel.jsonl")
            args = (self.run_id, o.shaper_config(), self.connect, log_path, self.secured)
            self.spawn_with_control("channel", channel_main, self.channel_stop, *args)
            expected.add("channel")
        for k in range(o.egos):
            ego = EgoConfig(
                run=self.run_id,
                vehicle=k,
                connect=self.connect,
                world=self.world,
                seed=o.seed,
                duration_s=o.duration_s,
                end_s=o.duration_s + o.grace_s,
                checkpoint=o.checkpoint,
                geomatch={} if o.alternatives is None else {"alternatives": o.alternatives},
                team=o.team_config(),
                decisions=o.decisions,
                estimate_noise=o.estimate_noise,
                log_path=str(self.parts / f"ego-{k}.jsonl"),
                keys=keys,
            )
            self.spawn_with_control(f"ego-{k}", run_ego, self.stop, ego)
            expected.add(f"ego-{k}")
        for vid in range(o.first_vehicle, o.first_vehicle + o.vehicles):
            vehicle = VehicleConfig(
                run=self.run_id,
                vehicle=vid,
                connect=self.connect,
                world=self.world,
                seed=o.seed,
                duration_s=o.duration_s,
                rate_bps=o.rate_bps,
                mode=o.mode,
                budget=o.budget,
                log_path=str(self.parts / f"vehicle-{vid}.jsonl"),
                keys=keys,
            )
            self.spawn_with_control(f"vehicle-{vid}", run_vehicle, self.stop, vehicle)
            expected.add(f"vehicle-{vid}")
        return self._wait_ready(expected)

    def team(self) -> set[int] | None:
        """The vehicles that belong to the run: a secured run's are those its key store
        certifies (on every host); an insecure run can prove nothing, so only the vehicles
        this host starts (None: the report's default)."""
        return set(self.secured.vehicles) if self.secured else None

    def _secure(self) -> Secured:
        """The run's identities: the key store given, or one issued now for this run's
        vehicles and egos (and removed with the run)."""
        from v2x.identity import KeyStore, issue

        o = self.options
        keys = o.keys
        if keys is None:
            self.scratch_keys = keys = tempfile.mkdtemp(prefix="v2x-keys-")
            vehicles = range(o.first_vehicle, o.first_vehicle + o.vehicles)
            issue(keys, vehicles, range(o.egos), overwrite=True)
        store = KeyStore(keys)
        vehicles, egos = tuple(store.vehicles()), tuple(store.egos())
        self.log.event("security", keys=keys, vehicles=list(vehicles), egos=list(egos))
        return Secured(self.run_id, keys, vehicles, egos, o.channel_verifies)

    def _wait_ready(self, expected: set[str]) -> str | None:
        """Wait for every child's ("ready", name); an error message if one fails or is late.

        A child may also send ("status", name, text) while it starts, for instance an ego
        whose worker compiles the geometric matcher; the waiting line shows it.
        """
        from multiprocessing.connection import wait

        waiting = set(expected)
        status: dict[str, str] = {}
        pipes = {c.ready: c for c in self.children if c.ready is not None}
        deadline = time.monotonic() + self.options.startup_timeout_s
        announced = time.monotonic()
        while waiting:
            for pipe in wait(list(pipes), timeout=0.2):
                child = pipes[pipe]
                try:
                    message = pipe.recv()
                except EOFError:  # it died before saying anything
                    child.process.join(1.0)
                    return f"{child.name} exited with status {child.process.exitcode} at start"
                if message[0] == "error":
                    return f"{message[1]} could not start: {message[2]}"
                if message[0] == "status":
                    status[message[1]] = message[2]
                    announced = 0.0  # show it now
                    continue
                del pipes[pipe]
                waiting.discard(message[1])
                status.pop(message[1], None)
            if time.monotonic() > deadline:
                return f"not ready after {self.options.startup_timeout_s:.0f} s: {sorted(waiting)}"
            if waiting and self.options.progress and time.monotonic() - announced > 2.0:
                announced = time.monotonic()
                ready = len(expected) - len(waiting)
                notes = "".join(f"; {name}: {text}" for name, text in sorted(status.items()))
                self.printer(f"starting: {ready}/{len(expected)} processes ready{notes}")
        return None

    # -- running

    def run(self) -> None:
        """Fix the epoch, let everyone go, print progress until the run is over."""
        o = self.options
        epoch = o.epoch if o.epoch is not None else time.time() + LEAD_IN_S
        self.clock = RunClock.from_epoch(epoch)
        self.log.clock = self.clock
        self.epoch.value = epoch  # the start signal: children wait for a non-zero epoch
        self.started = True
        self.log.event("go", epoch_wall=epoch, epoch_monotonic=self.clock.epoch_monotonic)
        reader = LogReader(self.parts, self.clock)
        live = Report(o, self.run_id, self.team())
        workers = [c for c in self.children if c.name.startswith(("vehicle-", "ego-"))]
        end = o.duration_s + o.grace_s + 0.2
        next_line = 1.0
        while self.clock.now() < end:
            time.sleep(min(0.1, max(0.0, next_line - self.clock.now())))
            self._log_exits()
            if workers and all(c.process.exitcode is not None for c in workers):
                break
            if self.clock.now() >= next_line:
                for event in reader.poll():
                    live.add(event)
                if o.progress:
                    self.printer(live.progress_line(self.clock.now()))
                next_line += 1.0

    def _log_exits(self) -> None:
        for child in self.children:
            if not child.exit_logged and child.process.exitcode is not None:
                child.exit_logged = True
                self.log.event("exit", name=child.name, exitcode=child.process.exitcode)

    # -- stopping and reporting

    def shutdown(self) -> None:
        """Vehicles and egos first, then the channel (which may still hold packets), then
        the router everyone talks through."""
        # A child that exits before this event without being told to (the channel, the
        # router) or with a non-zero status died: the report lists it as a run error.
        self.log.event("shutdown")
        self.stop.set()
        _stop([c for c in self.children if c.name not in ("channel", "router")])
        self.channel_stop.set()
        _stop([c for c in self.children if c.name == "channel"])
        self.router_stop.set()
        _stop([c for c in self.children if c.name == "router"])
        self._log_exits()
        after = os.times()  # counts the children joined since __init__
        children_cpu = (
            after.children_user
            + after.children_system
            - self.times.children_user
            - self.times.children_system
        )
        for child in self.children:
            if child.ready is not None:
                child.ready.close()
        seconds = self.clock.now() if self.started else 0.0
        self.log.event("stop", seconds=seconds, children_cpu_s=children_cpu)
        self.log.close()

    def report(self) -> dict[str, Any]:
        """Build the report from the logs, write it and the merged log, print the summary."""
        o = self.options
        report = Report(o, self.run_id, self.team())
        for event in LogReader(self.parts, self.clock).poll():
            report.add(event)
        seconds = self.clock.now() if self.started else 0.0
        result = report.build(interrupted=self.interrupted, seconds=seconds)
        if o.report_path:
            write_text(o.report_path, json.dumps(result, indent=2) + "\n")
        if o.events_path:
            try:
                merge_logs(self.parts, Path(o.events_path), self.clock)
            except OSError as error:  # the per-process logs stay where they are
                print(
                    f"v2x emulate: warning: could not write {o.events_path} "
                    f"({error.strerror}); the per-process logs are in {self.parts}",
                    file=sys.stderr,
                )
        else:
            shutil.rmtree(self.parts, ignore_errors=True)
        if self.scratch_keys is not None:
            shutil.rmtree(self.scratch_keys, ignore_errors=True)
        if self.started:
            self.printer(summary_text(result))
        return result


def emulate(options: EmulateOptions, printer: Printer = print) -> tuple[dict[str, Any], int]:
    """Run one emulation; returns (report, exit status: 0, 1 when the report lists run
    errors, 2 when it could not start, 130 when interrupted by Ctrl-C or SIGTERM)."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous_term = signal.signal(signal.SIGTERM, _raise_interrupted) if main_thread else None
    # A shell starts background jobs with SIGINT ignored, and Python keeps an inherited
    # SIG_IGN; Ctrl-C (or SIGINT from a supervisor) must still stop the run cleanly.
    original_int = signal.signal(signal.SIGINT, signal.default_int_handler) if main_thread else None
    orchestrator = Orchestrator(options, printer)
    status = 0
    try:
        error = orchestrator.start()
        if error:
            print(f"v2x emulate: error: {error}", file=sys.stderr, flush=True)
            orchestrator.log.event("error", error=error)
            status = 2
        else:
            orchestrator.run()
    except (KeyboardInterrupt, _Interrupted):
        orchestrator.interrupted, status = True, 130
        orchestrator.log.event("interrupted")
        message = "v2x emulate: interrupted; stopping the processes and writing the report"
        print(message, file=sys.stderr, flush=True)
    finally:
        # Stopping takes a few seconds at most; a second Ctrl-C must not cut it short and
        # leave children, or a run without its report, behind.
        if main_thread:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            orchestrator.shutdown()
            result = orchestrator.report()
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, original_int)
                signal.signal(signal.SIGTERM, previous_term)
    if status == 0 and result["run"]["errors"]:
        status = 1
    return result, status


def _stop(children: list[Child]) -> None:
    """Join children (already told to stop), then terminate, then kill the stragglers."""
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for child in children:
        child.process.join(max(0.0, deadline - time.monotonic()))
    for child in children:
        if child.process.is_alive():
            child.process.terminate()
            child.process.join(2.0)
        if child.process.is_alive():
            child.process.kill()
            child.process.join(2.0)
