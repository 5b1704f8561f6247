"""The body of an ego process: its world, its inference worker, its Zenoh session, and the
run (v2x.ego.Ego) from the orchestrator's go to its stop.

Everything the ego needs before real time starts is done here, before it reports ready:
the worker loads (or compiles) the model and the matcher, and the ego loads the noise
estimate's kernels. A failure before the run is one "error" report to the orchestrator.
"""

from __future__ import annotations

import os
import time

from codec.principals import ego_name
from nope import noise_estimate
from v2x.ego import Ego, EgoConfig
from v2x.inference_worker import InferenceWorker, WorkerError
from v2x.runtime import Control, EventLog, child_setup, wait_for_go
from v2x.transport import alive_all, open_session, rx_all
from v2x.trust import credentials_for
from v2x.world import World

WORKER_START_TIMEOUT_S = 120.0  # loading torch and the model, on a busy machine


def run_ego(config: EgoConfig, control: Control) -> None:
    """Body of an ego process."""
    parent = child_setup()
    log = EventLog(config.log_path, f"ego-{config.vehicle}")
    worker: InferenceWorker | None = None
    try:
        world = World(config.world, config.seed)
        if not 0 <= config.vehicle < world.num_connected:
            raise ValueError(f"ego vehicle {config.vehicle} is not one of {world.num_connected}")
        warmup = world.observe(config.vehicle).graph  # the worker's first inference
        worker = InferenceWorker(
            config.checkpoint, config.threads, config.nice, warmup, config.geomatch
        )
        worker.wait_ready(
            WORKER_START_TIMEOUT_S, on_status=lambda text: control.report("status", log.proc, text)
        )
        noise_estimate.warm()  # the ego's own kernels, before real time
        credentials = None
        if config.keys is not None:
            credentials = credentials_for(config.keys, ego_name(config.vehicle))
        session = open_session("client", connect=config.connect, credentials=credentials)
    except Exception as error:  # noqa: BLE001 - reported to the orchestrator, then exit
        message = f"{type(error).__name__}: {error}"
        if isinstance(error, WorkerError):
            message = str(error)  # already names the worker's own error
        log.event("error", ego=config.vehicle, error=message)
        control.report("error", log.proc, message)
        if worker is not None:
            worker.close()
        log.close()
        return
    ego = Ego(config, worker, world, log)
    try:
        subscriber = session.declare_subscriber(rx_all(config.run), ego.on_sample)
        watcher = session.liveliness().declare_subscriber(
            alive_all(config.run), ego.on_liveliness, history=True
        )
        log.event(
            "ego_start",
            ego=config.vehicle,
            pid=os.getpid(),
            hz=world.config.hz,
            warm_pair_ms=1e3 * worker.pair_s,
        )
        control.report("ready", log.proc)
        clock = wait_for_go(control, parent, log)
        if clock is not None:
            log.event("running", ego=config.vehicle, cpu_s=time.process_time())
            ego.run(clock, control.stop, parent)
        subscriber.undeclare()
        watcher.undeclare()
    finally:
        cpu = time.process_time()
        worker.close()
        log.event(
            "ego_stop",
            ego=config.vehicle,
            cpu_s=cpu,
            worker_cpu_s=worker.cpu_s,
            **ego.stats.as_dict(),
            **({} if ego.team is None else {"team": ego.team.stats.as_dict()}),
        )
        session.close()
        log.close()
