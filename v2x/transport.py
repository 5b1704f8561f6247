"""Zenoh plumbing shared by the router, vehicle, channel and ego processes.

Topology: one router listens (DEFAULT_ENDPOINT unless told otherwise); every other process
opens a client session that connects to it. Multicast scouting and gossip are off, so a
session only talks to the endpoints it is given, and runs on one machine never find each
other by accident.

Key expressions, for a run id `run` and a vehicle id `vehicle`:

    v2x/<run>/tx/<vehicle>     a vehicle publishes its packets here
    v2x/<run>/rx/<vehicle>     the channel republishes, unchanged, the packets of
                               <vehicle> that made it through the radio model
    v2x/<run>/alive/<vehicle>  a liveliness token held while the process runs
                               (the channel holds v2x/<run>/alive/channel)
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")
CHANNEL_ID = "channel"  # liveliness name of the channel process
_FORBIDDEN = set("/*$?#")  # characters that would change a key expression's meaning


class StopEvent(Protocol):
    """threading.Event and multiprocessing.Event both fit."""

    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


def session_config(
    mode: str = "client", listen: Sequence[str] = (), connect: Sequence[str] = ()
) -> zenoh.Config:
    """A Zenoh config that uses exactly the endpoints given and nothing else."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "router" and not listen:
        raise ValueError("a router needs at least one listen endpoint")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    # With scouting off there is nothing to wait for; the default delay makes a router
    # take 0.5 s to open.
    config.insert_json5("scouting/delay", "0")
    if connect:
        # Keep trying for 10 s instead of failing at once, so processes may start in any
        # order after the router; retries start fast (50 ms).
        config.insert_json5("connect/timeout_ms", "10000")
        config.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 2}),
        )
    return config


def open_session(
    mode: str = "client", listen: Sequence[str] = (), connect: Sequence[str] = ()
) -> zenoh.Session:
    return zenoh.open(session_config(mode, listen, connect))


def _check_chunk(name: str, value: str) -> str:
    if not value or _FORBIDDEN & set(value):
        raise ValueError(f"{name} must be non-empty without any of '/*$?#', got {value!r}")
    return value


def tx_key(run: str, vehicle: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/tx/{_check_chunk('vehicle', vehicle)}"


def rx_key(run: str, vehicle: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/rx/{_check_chunk('vehicle', vehicle)}"


def alive_key(run: str, vehicle: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/alive/{_check_chunk('vehicle', vehicle)}"


def tx_all(run: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/tx/**"


def rx_all(run: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/rx/**"


def alive_all(run: str) -> str:
    return f"v2x/{_check_chunk('run', run)}/alive/**"


def vehicle_of(key: str) -> str:
    """The vehicle id in a tx/rx/alive key: everything after its third chunk."""
    parts = str(key).split("/", 3)
    return parts[3] if len(parts) == 4 else ""


def declare_data_publisher(
    session: zenoh.Session, key: str, priority: zenoh.Priority = zenoh.Priority.DATA
) -> zenoh.Publisher:
    """A publisher for packets, which must arrive whole and in order.

    BLOCK: when Zenoh's transmit queue is full, put() waits instead of dropping. The default,
    DROP, silently loses large fragmented messages under bursts (measured: 139 of 200
    64 KB puts lost on loopback); losses must come from the radio model, not the transport.
    RELIABLE: retransmit over the link. Priority DATA (Zenoh's default) for packets, so a
    future control message can overtake them with a higher priority.
    """
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        priority=priority,
    )


def run_router(
    listen: Sequence[str],
    stop_event: StopEvent,
    poll_s: float = 0.1,
    on_listening: Callable[[], None] | None = None,
) -> None:
    """Serve as the run's Zenoh router until stop_event is set (`v2x router`).

    on_listening is called once every endpoint is open; a zenoh.ZError comes before it."""
    session = open_session("router", listen=listen)
    if on_listening is not None:
        on_listening()
    try:
        while not stop_event.wait(poll_s):
            pass
    finally:
        session.close()


def zenoh_error_text(error: BaseException) -> str:
    """Zenoh's message without the Rust source locations and wrappers around it."""
    text = str(error)
    quoted = re.search(r'msg: "(.*?)"', text)
    if quoted:
        text = quoted.group(1)
    text = re.sub(r" at /\S+?\.rs:\d+\.?", "", text)
    return " ".join(text.split()).strip(" .[]") or type(error).__name__


def accepts_connections(endpoint: str, timeout: float) -> bool:
    """True once something accepts TCP connections at a tcp/<host>:<port> endpoint, within
    `timeout` seconds. Other protocols are taken on trust: only Zenoh itself can check them."""
    if not endpoint.startswith("tcp/"):
        return True
    host, _, port = endpoint[len("tcp/") :].split("?")[0].rpartition(":")
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.2):
                return True
        except ValueError:  # not a port number
            return False
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on a port that was free a moment ago (for tests and benchmarks)."""
    with socket.socket() as probe:
        probe.bind((host, 0))
        return f"tcp/{host}:{probe.getsockname()[1]}"
