"""Zenoh helpers over real sessions on loopback."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh
from helpers import wait_until

from v2x.transport import (
    alive_all,
    alive_key,
    declare_data_publisher,
    free_endpoint,
    open_session,
    run_router,
    rx_key,
    session_config,
    tx_all,
    tx_key,
    vehicle_of,
)


@pytest.fixture
def router() -> Iterator[str]:
    """A router from run_router() in a thread; yields its endpoint."""
    endpoint = free_endpoint()
    stop = threading.Event()
    thread = threading.Thread(target=run_router, args=([endpoint], stop), daemon=True)
    thread.start()
    try:
        yield endpoint
    finally:
        stop.set()
        thread.join(timeout=5)
        assert not thread.is_alive()


def test_config_uses_only_the_given_endpoints():
    config = session_config("peer", listen=["tcp/127.0.0.1:7500"], connect=["tcp/127.0.0.1:7501"])
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7500"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7501"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    with pytest.raises(ValueError):
        session_config("router")  # a router that listens nowhere is a mistake
    with pytest.raises(ValueError):
        session_config("broker")


def test_keys():
    assert tx_key("r1", "7") == "v2x/r1/tx/7"
    assert rx_key("r1", "7") == "v2x/r1/rx/7"
    assert alive_key("r1", "7") == "v2x/r1/alive/7"
    assert tx_all("r1") == "v2x/r1/tx/**"
    assert alive_all("r1") == "v2x/r1/alive/**"
    assert vehicle_of("v2x/r1/rx/7") == "7"
    for bad in ["", "a/b", "a*", "$x"]:
        with pytest.raises(ValueError):
            tx_key("r1", bad)


def test_burst_of_large_payloads_all_arrive(router):
    sub_session = open_session("client", connect=[router])
    pub_session = open_session("client", connect=[router])
    try:
        received: list[bytes] = []
        subscriber = sub_session.declare_subscriber(
            tx_key("t", "v"), lambda sample: received.append(sample.payload.to_bytes())
        )
        publisher = declare_data_publisher(pub_session, tx_key("t", "v"))
        assert wait_until(lambda: publisher.matching_status.matching)
        payloads = [i.to_bytes(4, "big") * (64 * 1024 // 4) for i in range(200)]
        for payload in payloads:
            publisher.put(payload)  # BLOCK: waits for room instead of dropping fragments
        assert wait_until(lambda: len(received) == 200, timeout=10)
        time.sleep(0.05)
        assert received == payloads  # none lost, none duplicated, in order, intact
        subscriber.undeclare()
        publisher.undeclare()
    finally:
        pub_session.close()
        sub_session.close()


def test_liveliness_token_appears_and_disappears(router):
    watcher = open_session("client", connect=[router])
    vehicle = open_session("client", connect=[router])
    try:
        seen: list[tuple[zenoh.SampleKind, str]] = []
        subscriber = watcher.liveliness().declare_subscriber(
            alive_all("t"),
            lambda sample: seen.append((sample.kind, str(sample.key_expr))),
            history=True,  # also report tokens declared before this subscriber got through
        )
        token = vehicle.liveliness().declare_token(alive_key("t", "3"))
        assert wait_until(lambda: (zenoh.SampleKind.PUT, "v2x/t/alive/3") in seen)
        token.undeclare()
        assert wait_until(lambda: (zenoh.SampleKind.DELETE, "v2x/t/alive/3") in seen)
        # A process that dies without undeclaring is noticed too: closing drops its token.
        seen.clear()
        vehicle.liveliness().declare_token(alive_key("t", "4"))
        assert wait_until(lambda: (zenoh.SampleKind.PUT, "v2x/t/alive/4") in seen)
        vehicle.close()
        assert wait_until(lambda: (zenoh.SampleKind.DELETE, "v2x/t/alive/4") in seen)
        subscriber.undeclare()
    finally:
        vehicle.close()
        watcher.close()
