"""The ego's inference worker: NOPE in a process of its own, fed batches of pairs.

Why a process, at a lower priority: a Python thread that runs inference holds the
interpreter lock most of the time, and when the operating system leaves it waiting for a
core, the ego's Zenoh callback thread cannot even stamp an arrival (measured latencies then
grew by up to 1.5 s). The worker also keeps torch out of the ego process. v2x.ego explains
how the ego batches pairs for it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nope.geometry_kernels import cached_on_disk
from nope.graph import ObservationGraph
from v2x.runtime import child_setup, parent_alive

# What the start-up line says while the worker compiles the matcher (docs/emulator.md).
COMPILING = "compiling the geometric matcher (once after an install, about 30 s)"
WARM_PAIRS = 8  # pairs of the timed warm-up batch
# At the end of a run the worker gets this long to stop by itself: with the ego's own wait
# for its last batch (v2x.ego.RESULT_WAIT_AT_STOP_S) it must fit in the time the
# orchestrator gives a process to exit (v2x.emulator.orchestrator.STOP_TIMEOUT_S).
CLOSE_WAIT_S = 1.5


class WorkerError(RuntimeError):
    """The inference worker could not start, or died."""


@dataclass
class PairResult:
    """What the ego needs of one pair's nope.predict.PairPrediction: its scoring, and the
    attributes nope.tracking.decisions.TrackedEgo.decide reads (so a PairResult can stand
    in for the prediction there)."""

    matches: np.ndarray  # [K x 2] int64 (ego node, teammate node)
    overlap: bool
    pose: np.ndarray  # [7] the teammate in the ego frame; NaN when none is given
    pose_source: str  # "geometric", "learned" or "none"
    geometric_success: bool  # the geometric estimate is a pose
    num_inliers: int  # matches consistent with the geometric estimate
    # [N x M] match probabilities over the pair's real nodes, as float16: half the bytes of
    # float32; only a probability within 2e-5 of the guided-matching threshold (0.05) can
    # land on its other side
    match_probs: np.ndarray | None

    @classmethod
    def of(cls, prediction: Any) -> PairResult:
        probs = prediction.match_probs
        return cls(
            matches=np.asarray(prediction.matches, np.int64).reshape(-1, 2),
            overlap=bool(prediction.overlap),
            pose=np.asarray(prediction.pose, np.float64).reshape(7),
            pose_source=str(prediction.pose_source),
            geometric_success=bool(prediction.geometric_success),
            num_inliers=int(prediction.num_inliers),
            match_probs=None if probs is None else np.asarray(probs, np.float16),
        )


@dataclass
class BatchResult:
    """The worker's answer to one batch: a PairResult per pair, in order, or the error."""

    seconds: float  # the batch's inference time at the worker
    pairs: list[PairResult] = field(default_factory=list)
    error: str | None = None


class InferenceWorker:
    """NOPE in a process of its own, at a lower priority, fed batches through a pipe.

    submit() hands a batch of (ego graph, teammate graph) pairs to a sending thread and
    returns at once; result() returns the predictions once they are back (None until then),
    so the ego's loop never waits for the worker. (A batch is up to a megabyte of graphs
    and a pipe holds 64 KB: a send from the loop itself blocked it for seconds while the
    worker, starved of CPU, read the rest.) Requests and results have a pipe each. The
    process stops when told (close), when its pipe closes, or when its parent is gone.
    """

    def __init__(
        self,
        checkpoint: str | None,
        threads: int,
        nice: int,
        warmup: ObservationGraph,
        geomatch: dict[str, Any] | None = None,
    ):
        ctx = mp.get_context("spawn")
        requests_in, self.requests = ctx.Pipe(duplex=False)
        self.results, results_out = ctx.Pipe(duplex=False)
        self.process = ctx.Process(
            target=inference_main,
            args=(requests_in, results_out, checkpoint, threads, nice, warmup, geomatch or {}),
        )
        self.process.start()
        requests_in.close()  # only the worker holds these ends: its death closes the pipes
        results_out.close()
        self.outbox: queue.SimpleQueue[tuple | None] = queue.SimpleQueue()
        self.send_error: str | None = None
        self.sender = threading.Thread(target=self._send_loop, daemon=True)
        self.sender.start()
        self.input_dim = self.max_nodes = 0
        self.cpu_at_ready = self.cpu_at_stop = 0.0
        self.pair_s = 0.02  # seconds per pair of a warm batch, measured before the run

    def _send_loop(self) -> None:
        while True:
            item = self.outbox.get()
            try:
                self.requests.send(item)
            except OSError as error:
                self.send_error = str(error)
                return
            if item is None:
                return

    def wait_ready(self, timeout: float, on_status: Callable[[str], None] | None = None) -> None:
        """Until the worker is ready; its ("status", text) news on the way go to on_status."""
        deadline = time.monotonic() + timeout
        while True:
            if not self.results.poll(max(0.0, deadline - time.monotonic())):
                raise WorkerError(f"the inference worker did not start within {timeout:.0f} s")
            try:
                message = self.results.recv()
            except EOFError:
                raise WorkerError("the inference worker died while starting") from None
            if message[0] == "error":
                raise WorkerError(message[1])
            if message[0] != "status":
                break
            if on_status is not None:
                on_status(message[1])
        _, self.input_dim, self.max_nodes, self.cpu_at_ready, self.pair_s = message

    def submit(self, egos: list[ObservationGraph], mates: list[ObservationGraph]) -> None:
        if self.send_error is not None:
            raise WorkerError(f"the inference worker is gone: {self.send_error}")
        self.outbox.put((egos, mates))

    def result(self) -> BatchResult | None:
        try:
            return self.results.recv() if self.results.poll() else None
        except EOFError:
            raise WorkerError("the inference worker died") from None

    def close(self, wait_s: float = CLOSE_WAIT_S) -> None:
        """Tell the worker to stop and give it `wait_s` to finish its batch and say so
        (its CPU time comes with that), then kill it."""
        deadline = time.monotonic() + wait_s
        self.outbox.put(None)
        self.sender.join(max(0.0, deadline - time.monotonic()))
        try:
            while self.results.poll(max(0.0, deadline - time.monotonic())):
                message = self.results.recv()  # a batch's answer may still be on its way
                if isinstance(message, tuple) and message[0] == "stopped":
                    self.cpu_at_stop = message[1]
                    break
        except (OSError, EOFError):
            pass
        self.process.join(max(0.0, deadline - time.monotonic()))
        if self.process.is_alive():
            self.process.kill()
            self.process.join(2.0)
        self.requests.close()
        self.results.close()

    @property
    def cpu_s(self) -> float:
        """CPU seconds the worker spent from its ready message to its stop."""
        return max(0.0, self.cpu_at_stop - self.cpu_at_ready)


def inference_main(
    requests: Any,
    results: Any,
    checkpoint: str | None,
    threads: int,
    nice: int,
    warmup: ObservationGraph,
    geomatch: dict[str, Any],
) -> None:
    """Body of the inference worker process."""
    parent = child_setup()
    os.nice(nice)
    try:
        import torch

        from nope.batch import collate_graphs
        from nope.checkpoint import load_model
        from nope.predict import PairPrediction, predict, update_geomatch

        torch.set_num_threads(threads)
        model, _ = load_model(checkpoint)
        model.compile()  # the traced high level: the worker serves every pair of the run
        update_geomatch(model, geomatch)
        max_nodes = model.conf.max_nodes

        def predict_batch(
            egos: list[ObservationGraph], mates: list[ObservationGraph]
        ) -> list[PairPrediction]:
            with torch.inference_mode():
                return predict(model, collate_graphs(egos, mates, max_nodes))

        if cached_on_disk() is False:
            results.send(("status", COMPILING))
        # torch's first call initializes for up to seconds, and the geometric matcher's
        # first call loads or compiles its kernels: do it before the run starts. A second,
        # warm batch gives the ego a first cost per pair to size its batches by.
        predict_batch([warmup], [warmup])
        began = time.perf_counter()
        predict_batch([warmup] * WARM_PAIRS, [warmup] * WARM_PAIRS)
        pair_s = (time.perf_counter() - began) / WARM_PAIRS
        results.send(("ready", model.conf.input_dim, max_nodes, time.process_time(), pair_s))
    except Exception as error:  # noqa: BLE001 - reported to the ego, then exit
        results.send(("error", f"{type(error).__name__}: {error}"))
        return
    while parent_alive(parent):
        if not requests.poll(0.1):
            continue
        try:
            batch = requests.recv()
        except EOFError:
            break
        if batch is None:
            results.send(("stopped", time.process_time()))
            break
        started = time.perf_counter()
        try:
            pairs = [PairResult.of(p) for p in predict_batch(*batch)]
            results.send(BatchResult(time.perf_counter() - started, pairs))
        except Exception as error:  # noqa: BLE001 - one bad batch must not end the run
            results.send(BatchResult(time.perf_counter() - started, error=repr(error)))
