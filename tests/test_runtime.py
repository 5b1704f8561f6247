"""The event log every emulator process writes: run time once the epoch is known."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import pytest

from v2x.runtime import EventLog, RunClock, capture_ns, step_of


@dataclass
class Epoch:  # stands in for the shared RawValue the orchestrator writes once
    value: float = 0.0


def lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_the_log_stamps_wall_time_until_the_epoch_then_run_time(tmp_path):
    epoch = Epoch()
    log = EventLog(tmp_path / "p.jsonl", "channel", epoch=epoch)
    log.event("start", run="r")
    assert log.clock is None
    epoch.value = time.time() - 3.0  # the run began 3 s ago
    log.event("offered", id=1)
    log.event("delivered", id=1, t=2.5)  # an event's own time replaces now
    log.close()
    start, offered, delivered = lines(tmp_path / "p.jsonl")
    assert "wall" in start and "t" not in start
    assert offered["proc"] == "channel" and 3.0 <= offered["t"] < 4.0
    assert delivered["t"] == 2.5


def test_run_time_converts_this_hosts_monotonic_clock():
    log = EventLog(None, "x")
    log.clock = RunClock.from_epoch(time.time() - 10.0)
    assert abs(log.run_time(time.monotonic()) - 10.0) < 0.1


def test_capture_step_round_trip():
    for step in (0, 1, 7, 12345):
        assert step_of(capture_ns(step, 10.0), 10.0) == step
    assert capture_ns(3, 10.0) == 300_000_000


class FakeResults:
    """The worker's end of the results pipe, replaying what a worker would send."""

    def __init__(self, messages: list):
        self.messages = list(messages)

    def poll(self, timeout: float = 0.0) -> bool:
        return bool(self.messages)

    def recv(self):
        return self.messages.pop(0)


def test_the_inference_worker_passes_its_start_up_news_on():
    from v2x.inference_worker import COMPILING, InferenceWorker, WorkerError

    worker = InferenceWorker.__new__(InferenceWorker)  # no process: only the start-up talk
    worker.results = FakeResults([("status", COMPILING), ("ready", 384, 40, 1.5, 0.004)])
    news: list[str] = []
    worker.wait_ready(1.0, on_status=news.append)
    assert news == [COMPILING] and (worker.input_dim, worker.max_nodes) == (384, 40)
    assert worker.pair_s == 0.004  # the warm batch's cost per pair, for the first batches
    worker.results = FakeResults([("status", COMPILING), ("error", "no model")])
    with pytest.raises(WorkerError, match="^no model$"):
        worker.wait_ready(1.0)
