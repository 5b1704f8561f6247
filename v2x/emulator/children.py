"""The emulator's own child processes: the embedded router and the channel.

The vehicles and the egos have modules of their own (v2x.vehicle, v2x.ego). Each child's
body catches what it cannot handle and reports it to the orchestrator as one line: a
traceback from a child process would reach the user's terminal.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from codec.principals import CHANNEL, ROUTER
from v2x.runtime import Control, EventLog, SharedFlag, child_setup, parent_alive


@dataclass(frozen=True)
class Secured:
    """What a secured run's router and channel need to know of its security."""

    run: str
    keys: str  # the key store's directory
    vehicles: tuple[int, ...]  # the vehicles and egos the key store certifies
    egos: tuple[int, ...]
    channel_verifies: bool = False

    def credentials(self, name: str) -> Any:
        from v2x.trust import credentials_for

        return credentials_for(self.keys, name)


@dataclass
class Child:
    name: str  # also its log's name: <name>.jsonl
    process: Any  # multiprocessing.Process
    ready: Any = None  # the orchestrator's end of the child's ready pipe (None: no pipe)
    exit_logged: bool = False


def router_main(
    listen: list[str], stop: SharedFlag, log_path: str, secured: Secured | None = None
) -> None:
    """The embedded router process; with `secured`, TLS and the run's access control."""
    from v2x.transport import access_control, run_router

    parent = child_setup()
    log = EventLog(log_path, "router")
    try:
        credentials = acl = None
        if secured is not None:
            credentials = secured.credentials(ROUTER)
            acl = access_control(secured.run, secured.vehicles, secured.egos)
        run_router(listen, watchdog(stop, parent), credentials=credentials, access_control=acl)
    except Exception as error:  # noqa: BLE001 - logged for the report, then exit
        log.event("error", error=f"{type(error).__name__}: {error}")
    finally:
        log.close()


def channel_main(
    run: str,
    config: Any,
    connect: list[str],
    log_path: str,
    secured: Secured | None,
    control: Control,
) -> None:
    """The channel process: v2x.channel.run_channel, its log in the run's time."""
    from v2x.channel import run_channel
    from v2x.trust import verifier_for

    parent = child_setup()
    log = EventLog(log_path, "channel", epoch=control.epoch)

    class Ready:  # run_channel sets a threading.Event; tell the orchestrator instead
        def set(self) -> None:
            control.report("ready", "channel")

    try:
        credentials = verifier = None
        if secured is not None:
            credentials = secured.credentials(CHANNEL)
            verifier = verifier_for(secured.keys) if secured.channel_verifies else None
        run_channel(
            run,
            config,
            connect,
            watchdog(control.stop, parent),
            event_log=log,
            ready=Ready(),
            credentials=credentials,
            verifier=verifier,
        )
    except Exception as error:  # noqa: BLE001 - reported to the orchestrator, then exit
        message = f"{type(error).__name__}: {error}"
        log.event("error", error=message)
        control.report("error", "channel", message)
    finally:
        log.close()


def watchdog(stop: SharedFlag, parent: int) -> threading.Event:
    """A local Event set when `stop` is set or the orchestrator is gone.

    The router and the channel loop until told to stop; if the orchestrator is killed
    (SIGKILL runs no cleanup) nobody would tell them, so they also watch their parent.
    """
    local = threading.Event()

    def watch() -> None:
        while not stop.wait(0.1) and parent_alive(parent):
            pass
        local.set()

    threading.Thread(target=watch, daemon=True).start()
    return local
