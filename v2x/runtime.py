"""What every emulator process shares: the run's clock, its event log, and the orchestrator's
controls.

- `RunClock`: the run's clock, seconds since the run's epoch (docs/emulator.md, "The clock").
- `EventLog`: a process's JSON-lines event file, one flushed line per event, in run time.
- `Control`, `SharedFlag`: the pipe and flags the orchestrator hands each child.
- `capture_ns`, `step_of`: the packet timestamp of a world step, and back.

Timing. Step s of the world is captured at run time s / hz exactly: the packet's
timestamp_ns is s * 100 ms at 10 Hz (`capture_ns`), so every receiver knows the capture
step (`step_of`) without trusting the sequence number.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

STARTUP_TIMEOUT_S = 120.0  # a child gives up waiting for the start signal after this long


def capture_ns(step: int, hz: float) -> int:
    """The timestamp of step `step` on the run clock: step / hz seconds (100 ms at 10 Hz)."""
    return round(step * 1e9 / hz)


def step_of(timestamp_ns: int, hz: float) -> int:
    """The world step a packet was captured at, from its timestamp (capture_ns inverted)."""
    return round(timestamp_ns * hz / 1e9)


def is_vehicle_id(name: str) -> bool:
    """Vehicle ids are world indices ("0", "1", ...); the channel's token is "channel"."""
    return name.isdigit()


@dataclass(frozen=True)
class RunClock:
    """Seconds since the run's epoch.

    The orchestrator fixes the epoch as a wall-clock instant (time.time()), the only
    clock that different hosts share (through NTP). Each process converts it once to its
    own time.monotonic() and reads only that afterwards, so a wall-clock step during the
    run cannot move anyone's schedule. On one host time.monotonic() is one clock for every
    process, so run times of different processes compare to within microseconds.
    """

    epoch_wall: float
    epoch_monotonic: float

    @classmethod
    def from_epoch(cls, epoch_wall: float) -> RunClock:
        return cls(epoch_wall, time.monotonic() - (time.time() - epoch_wall))

    def now(self) -> float:
        return time.monotonic() - self.epoch_monotonic

    def unix_ns(self, monotonic: float | None = None) -> int:
        """Wall-clock time in Unix ns of a time.monotonic() reading (now by default), on
        this clock: what a security envelope's generation time and freshness use."""
        t = time.monotonic() if monotonic is None else monotonic
        return round((self.epoch_wall + t - self.epoch_monotonic) * 1e9)

    def sleep_until(self, t: float, stop: SharedFlag | None = None) -> bool:
        """Sleep until run time t; returns False early when `stop` is set."""
        while True:
            left = t - self.now()
            if left <= 0:
                return True
            if stop is not None and stop.is_set():
                return False
            time.sleep(min(left, 0.05))  # the last sleep ends on time, not on a poll tick


class EventLog:
    """This process's events as JSON lines, each written with O_APPEND and flushed at once.

    So a process that is killed leaves every event up to its last one, and nothing a
    process writes can overwrite another's. Every event carries "t", seconds on the run
    clock, once the run's epoch is known, and "wall" (time.time()) before that.

    epoch: the run's shared epoch (`Control.epoch`, 0 until the orchestrator starts the
    run). The log reads it itself, so it stamps run time from the moment the run starts,
    on whichever thread logs first.
    """

    def __init__(self, path: str | Path | None, proc: str, epoch: Any = None):
        self.proc = proc
        self._clock: RunClock | None = None
        self._epoch = epoch
        self.file = None
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            self.file = os.fdopen(fd, "w", buffering=1)  # line-buffered: one write per line
        self.lock = threading.Lock()  # Zenoh callbacks log from their own threads

    @property
    def clock(self) -> RunClock | None:
        """The run clock, None before the run's epoch is known."""
        if self._clock is None and self._epoch is not None and self._epoch.value:
            self._clock = RunClock.from_epoch(self._epoch.value)
        return self._clock

    @clock.setter
    def clock(self, clock: RunClock) -> None:
        self._clock = clock

    def run_time(self, monotonic: float) -> float:
        """A time.monotonic() reading of this host as run seconds (the run must have begun)."""
        clock = self.clock
        if clock is None:
            raise RuntimeError("run_time() before the run's epoch is known")
        return monotonic - clock.epoch_monotonic

    def event(self, kind: str, **fields: Any) -> None:
        """Log one event; a "t" among the fields (an event's own run time) replaces now."""
        if self.file is None:
            return
        clock = self.clock
        stamp = {"t": clock.now()} if clock else {"wall": time.time()}
        line = json.dumps({"event": kind, "proc": self.proc, **stamp, **fields})
        with self.lock:
            self.file.write(line + "\n")

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None


class SharedFlag:
    """A lock-free stand-in for multiprocessing.Event: one byte of shared memory.

    multiprocessing.Event guards its flag with a lock. A child killed (SIGKILL) while inside
    Event.wait() never releases it, and the next process that touches the event hangs
    forever; this happened when a test killed a vehicle. Here the orchestrator only writes
    the byte and the children only read it, so nothing can be left locked. wait() polls.
    Create it before starting the children and pass it in their arguments.
    """

    POLL_S = 0.01

    def __init__(self, ctx: Any):
        self._value = ctx.RawValue("b", 0)

    def set(self) -> None:
        self._value.value = 1

    def is_set(self) -> bool:
        return bool(self._value.value)

    def wait(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.is_set():
            left = self.POLL_S if deadline is None else deadline - time.monotonic()
            if left <= 0:
                return False
            time.sleep(min(self.POLL_S, left))
        return True


@dataclass
class Control:
    """What the orchestrator hands a child: its own pipe, and flags shared by the run.

    ready: this child's end of a pipe; it sends ("ready", name) once set up, or
        ("error", name, message) when it cannot start. One pipe per child, so a child
        killed mid-send cannot block the others.
    epoch: shared memory (RawValue "d"): 0 until the run starts, then the wall-clock time
        of step 0 (written once by the orchestrator).
    stop: set when the child should finish its loop and exit.
    """

    ready: Any  # multiprocessing.connection.Connection
    epoch: Any
    stop: SharedFlag

    def report(self, *message: str) -> None:
        try:
            self.ready.send(message)
        except OSError:  # the orchestrator is gone; the parent check will end this child
            pass


def child_setup() -> int:
    """First call in every child: Ctrl-C is the orchestrator's to handle.

    A terminal sends SIGINT to the whole process group; the orchestrator then stops the
    children in order through Control.stop, so they must not die on the signal first.
    Returns the parent's pid, to notice an orchestrator that vanished (`parent_alive`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return os.getppid()


def parent_alive(parent: int) -> bool:
    return os.getppid() == parent


def wait_for_go(control: Control, parent: int, log: EventLog) -> RunClock | None:
    """Block until the run starts; None when stopped or orphaned first."""
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while control.epoch.value == 0:
        if control.stop.wait(0.05) or not parent_alive(parent) or time.monotonic() > deadline:
            return None
    clock = RunClock.from_epoch(control.epoch.value)
    log.clock = clock
    return clock
