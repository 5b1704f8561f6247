"""The ego's batching loop (v2x.ego.Ego.submit / collect) against a stand-in worker."""

from __future__ import annotations

import time

import numpy as np

import codec
from nope.tracking.decisions import TrackedDecisions
from v2x.ego import Ego, EgoConfig, Waiting
from v2x.inference_worker import BatchResult, PairResult
from v2x.runtime import EventLog, RunClock
from v2x.world import World

SEED = 2  # vehicles 0, 1 and 2 see common objects nearly all the time here
STEP = 12


class StandInWorker:
    """Takes batches and answers each with "no overlap" when told to."""

    input_dim, max_nodes, pair_s = 0, 128, 0.001

    def __init__(self, recorded: list[str]):
        self.recorded = recorded  # what happened, in order: "submit k" and "pair" events
        self.batches: list[int] = []
        self.answers: list[BatchResult] = []

    def submit(self, egos, mates) -> None:
        self.recorded.append(f"submit {len(mates)}")
        self.batches.append(len(mates))

    def answer_oldest(self) -> None:
        none = np.zeros((0, 2), np.int64), False, np.full(7, np.nan), "none", False, 0, None
        pairs = [PairResult(*none) for _ in range(self.batches.pop(0))]
        self.answers.append(BatchResult(0.001, pairs))

    def result(self) -> BatchResult | None:
        return self.answers.pop(0) if self.answers else None


def waiting_packet(world: World, mate: int) -> Waiting:
    data = codec.encode(world.observe(mate).graph, sender_id=mate, timestamp_ns=STEP * 10**8)
    return Waiting(0.0, mate, STEP, codec.decode(data))


def test_the_next_batch_leaves_before_the_last_one_is_scored():
    world = World(None, SEED)
    recorded: list[str] = []
    log = EventLog(None, "ego-0")
    log.event = lambda kind, **fields: recorded.append(kind)  # the events, in order
    config = EgoConfig("run", 0, [], world.config, SEED, duration_s=10.0, end_s=11.0)
    worker = StandInWorker(recorded)
    ego = Ego(config, worker, world, log)
    ego.clock = RunClock.from_epoch(time.time())
    ego.tick(STEP, STEP / world.config.hz, world.config.hz)  # the ego observes the step

    ego.waiting[1] = waiting_packet(world, 1)
    ego.submit()
    assert worker.batches == [1] and ego.out is not None and not ego.waiting
    assert ego.out.truths[0] is not None  # worked out while the worker runs

    ego.waiting[2] = waiting_packet(world, 2)  # arrives while the first batch is out
    worker.answer_oldest()
    del recorded[:]
    ego.collect()
    # The worker had the second batch before the ego scored the first one's pair.
    assert recorded[:2] == ["submit 1", "pair"]
    assert ego.stats.pairs == 1 and ego.out is not None and ego.out.pairs[0].mate == 2

    worker.answer_oldest()
    del recorded[:]
    ego.collect(submit_next=False)  # at the stop: score what is back, send nothing new
    assert recorded == ["pair"] and ego.out is None and ego.stats.pairs == 2


def test_the_ego_stops_within_the_time_the_orchestrator_gives_it():
    from v2x.ego import RESULT_WAIT_AT_STOP_S
    from v2x.emulator.orchestrator import STOP_TIMEOUT_S
    from v2x.inference_worker import CLOSE_WAIT_S

    # its last batch, then its worker, with a second to spare for its Zenoh session
    assert RESULT_WAIT_AT_STOP_S + CLOSE_WAIT_S + 1.0 <= STOP_TIMEOUT_S


def test_the_egos_decision_settings_reach_its_own_tracks_and_the_teams():
    world = World(None, SEED)
    settings = {"guided_fixes": False, "guided_min_fixes": 4}
    config = EgoConfig("run", 0, [], world.config, SEED, 1.0, 2.0, team={}, decisions=settings)
    ego = Ego(config, StandInWorker([]), world, EventLog(None, "ego-0"))
    assert ego.tracking.tracked.decisions == TrackedDecisions(**settings)
    assert ego.team is not None and ego.team.team._track_args[1] == ego.tracking.tracked.decisions
