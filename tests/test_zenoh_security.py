"""Zenoh's mutual TLS and the router's access control, with a real router on loopback.

The router runs the run's ACL (v2x.transport.access_control); every other session holds a
certificate of the run's CA, as the emulator's processes do. Something expected is polled
for up to 3 s; something that must not happen is given a short time to happen anyway,
after a later message that must arrive (Zenoh keeps one session's messages in order).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator

import pytest
import zenoh
from helpers import wait_until

from codec.principals import CHANNEL, ROUTER, ego_name, vehicle_name
from v2x.identity import KeyStore, issue
from v2x.transport import (
    CHANNEL_ID,
    accepts_connections,
    access_control,
    alive_all,
    alive_key,
    declare_data_publisher,
    free_endpoint,
    open_session,
    run_router,
    rx_all,
    rx_key,
    session_config,
    tx_all,
    tx_key,
)

RUN = "sec"
EXPECT_S = 3.0  # longest wait for something that must happen
ABSENCE_S = 0.5  # how long something that must not happen is given to happen anyway
REFUSE_MS = 500  # how long a refused client keeps trying before zenoh.open gives up


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> KeyStore:
    return issue(tmp_path_factory.mktemp("keys"), vehicles=[1, 2, 5], egos=[0])


@pytest.fixture(scope="module")
def other_store(tmp_path_factory) -> KeyStore:
    """Another run's CA: its certificates carry the same names."""
    return issue(tmp_path_factory.mktemp("other-keys"), vehicles=[1], egos=[0])


def start_router(store: KeyStore, protocol: str) -> tuple[str, Callable[[], None]]:
    """run_router() in a thread with the run's ACL; returns its endpoint and a stop()."""
    endpoint = free_endpoint(protocol=protocol)
    stop, listening = threading.Event(), threading.Event()
    thread = threading.Thread(
        target=run_router,
        args=([endpoint], stop),
        kwargs={
            "on_listening": listening.set,
            "credentials": store.credentials(ROUTER),
            "access_control": access_control(RUN, vehicles=[1, 2, 5], egos=[0]),
        },
        daemon=True,
    )
    thread.start()
    assert listening.wait(EXPECT_S)

    def stop_router() -> None:
        stop.set()
        thread.join(timeout=5)
        assert not thread.is_alive()

    return endpoint, stop_router


@pytest.fixture(scope="module", params=["tls", "quic"])
def router(request, store) -> Iterator[str]:
    endpoint, stop = start_router(store, request.param)
    try:
        yield endpoint
    finally:
        stop()


@pytest.fixture
def connect(router, store) -> Iterator[Callable[[str], zenoh.Session]]:
    """connect(name): a client session holding `name`'s certificate, closed after the test."""
    sessions: list[zenoh.Session] = []

    def open_as(name: str) -> zenoh.Session:
        session = open_session("client", connect=[router], credentials=store.credentials(name))
        sessions.append(session)
        return session

    try:
        yield open_as
    finally:
        for session in reversed(sessions):
            session.close()


def keys_of(received: list[zenoh.Sample]) -> list[str]:
    return [str(sample.key_expr) for sample in received]


def test_a_vehicle_publishes_on_its_own_key_and_the_channel_receives_it(connect):
    channel, vehicle = connect(CHANNEL), connect(vehicle_name(1))
    received: list[zenoh.Sample] = []
    channel.declare_subscriber(tx_all(RUN), received.append)
    publisher = declare_data_publisher(vehicle, tx_key(RUN, "1"))
    assert wait_until(lambda: publisher.matching_status.matching, EXPECT_S)
    publisher.put(b"packet")
    assert wait_until(lambda: received, EXPECT_S)
    assert keys_of(received) == [tx_key(RUN, "1")]
    assert received[0].payload.to_bytes() == b"packet"


def test_a_vehicle_cannot_send_as_another_vehicle_nor_as_the_channel(connect):
    channel, ego, vehicle = connect(CHANNEL), connect(ego_name(0)), connect(vehicle_name(1))
    at_channel: list[zenoh.Sample] = []
    at_ego: list[zenoh.Sample] = []
    channel.declare_subscriber(tx_all(RUN), at_channel.append)
    ego.declare_subscriber(rx_all(RUN), at_ego.append)
    own = declare_data_publisher(vehicle, tx_key(RUN, "1"))
    assert wait_until(lambda: own.matching_status.matching, EXPECT_S)
    vehicle.put(tx_key(RUN, "2"), b"forged")  # the router drops it on the way in
    vehicle.put(rx_key(RUN, "1"), b"past the channel")
    own.put(b"marker")  # sent after the forgeries, so it arrives after them
    assert wait_until(lambda: at_channel, EXPECT_S)
    time.sleep(ABSENCE_S)
    assert keys_of(at_channel) == [tx_key(RUN, "1")]
    assert at_ego == []


def test_the_channel_republishes_to_the_ego(connect):
    ego, channel = connect(ego_name(0)), connect(CHANNEL)
    received: list[zenoh.Sample] = []
    ego.declare_subscriber(rx_all(RUN), received.append)
    publisher = declare_data_publisher(channel, rx_key(RUN, "1"))
    assert wait_until(lambda: publisher.matching_status.matching, EXPECT_S)
    publisher.put(b"delivered")
    assert wait_until(lambda: received, EXPECT_S)
    assert keys_of(received) == [rx_key(RUN, "1")]


def test_liveliness_only_under_ones_own_name(connect):
    ego, vehicle, channel = connect(ego_name(0)), connect(vehicle_name(1)), connect(CHANNEL)
    seen: list[zenoh.Sample] = []
    watching = vehicle_name(2)  # a teammate counts the others, as v2x.vehicle does
    teammate_seen: list[zenoh.Sample] = []
    ego.liveliness().declare_subscriber(alive_all(RUN), seen.append, history=True)
    connect(watching).liveliness().declare_subscriber(
        alive_all(RUN), teammate_seen.append, history=True
    )
    # Held in a list: a token is undeclared when its Python object goes away.
    tokens = [
        vehicle.liveliness().declare_token(alive_key(RUN, "5")),  # refused: not its name
        vehicle.liveliness().declare_token(alive_key(RUN, CHANNEL_ID)),  # refused too
        vehicle.liveliness().declare_token(alive_key(RUN, "1")),
        channel.liveliness().declare_token(alive_key(RUN, CHANNEL_ID)),
    ]
    expected = {alive_key(RUN, "1"), alive_key(RUN, CHANNEL_ID)}
    assert wait_until(lambda: expected <= set(keys_of(seen)), EXPECT_S)
    assert wait_until(lambda: expected <= set(keys_of(teammate_seen)), EXPECT_S)
    time.sleep(ABSENCE_S)
    assert sorted(keys_of(seen)) == sorted(expected)
    assert sorted(keys_of(teammate_seen)) == sorted(expected)
    assert all(sample.kind == zenoh.SampleKind.PUT for sample in seen + teammate_seen)
    for token in tokens:
        token.undeclare()


def refused(config: zenoh.Config) -> bool:
    """True when a client with this config cannot open a session to the router."""
    config.insert_json5("connect/timeout_ms", str(REFUSE_MS))
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        return True
    session.close()
    return False


def test_a_certificate_of_another_ca_is_refused(router, store, other_store):
    stranger = other_store.credentials(vehicle_name(1))
    assert refused(session_config("client", connect=[router], credentials=stranger))
    # Even when it trusts our CA, the router does not trust its certificate.
    trusting = dataclasses.replace(stranger, ca=store.credentials(ROUTER).ca)
    assert refused(session_config("client", connect=[router], credentials=trusting))


def test_a_client_without_tls_cannot_reach_the_router(router):
    address = router.split("/", 1)[1]
    assert refused(session_config("client", connect=[f"tcp/{address}"]))


def test_a_secured_session_takes_only_tls_or_quic_endpoints(store):
    credentials = store.credentials(vehicle_name(1))
    with pytest.raises(ValueError, match="tcp/127.0.0.1:7447"):
        session_config("client", connect=["tcp/127.0.0.1:7447"], credentials=credentials)
    with pytest.raises(ValueError, match="needs credentials"):
        session_config("router", listen=["tls/127.0.0.1:7447"], access_control={})


def test_the_acl_denies_by_default_and_names_every_principal():
    acl = access_control(RUN, vehicles=[3], egos=[0])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    names = {subject["id"]: subject["cert_common_names"] for subject in acl["subjects"]}
    assert names == {"vehicle-3": ["vehicle-3"], "channel": ["channel"], "ego-0": ["ego-0"]}
    puts = [
        rule["key_exprs"]
        for rule in acl["rules"]
        if rule["id"].startswith("vehicle-3") and rule["messages"] == ["put"]
    ]
    assert puts == [[tx_key(RUN, "3")]]


def test_tls_endpoints_are_probed_over_tcp(store):
    endpoint, stop = start_router(store, "tls")
    try:
        assert accepts_connections(endpoint, timeout=1.0)
    finally:
        stop()
    assert not accepts_connections(free_endpoint(protocol="tls"), timeout=0.1)
    assert free_endpoint(protocol="quic").startswith("quic/127.0.0.1:")
