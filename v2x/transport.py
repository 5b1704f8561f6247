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

A secured run (credentials from v2x.identity) uses Zenoh's own TLS with mutual
authentication on every link, so every process proves which certificate it holds, and the
router enforces access_control(): who may publish, subscribe and declare liveliness where,
by the common name of the certificate.
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import zenoh

if TYPE_CHECKING:
    from v2x.identity import Credentials

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_SECURE_ENDPOINT = "tls/127.0.0.1:7447"  # a secured router (`v2x router --keys`)
MODES = ("peer", "client", "router")
CHANNEL_ID = "channel"  # liveliness name of the channel process
_FORBIDDEN = set("/*$?#")  # characters that would change a key expression's meaning
SECURE_PROTOCOLS = ("tls", "quic")  # the links that carry Zenoh's TLS


class StopEvent(Protocol):
    """threading.Event and multiprocessing.Event both fit."""

    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


def session_config(
    mode: str = "client",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    credentials: Credentials | None = None,
    access_control: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A Zenoh config that uses exactly the endpoints given and nothing else.

    With credentials, every link is mutual TLS under the run's CA, so every endpoint must
    be tls/ or quic/. access_control (from access_control(), for the router) needs them:
    its rules name certificates."""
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
    if credentials is not None:
        _secure(config, credentials, [*listen, *connect])
    if access_control is not None:
        if credentials is None:
            raise ValueError("access control matches certificate names: it needs credentials")
        config.insert_json5("access_control", json.dumps(access_control))
    return config


def _secure(config: zenoh.Config, credentials: Credentials, endpoints: Sequence[str]) -> None:
    """Mutual TLS under the run's CA, on every link the session opens or accepts."""
    for endpoint in endpoints:
        if endpoint.partition("/")[0] not in SECURE_PROTOCOLS:
            raise ValueError(f"a secured session needs tls/ or quic/ endpoints, got {endpoint!r}")
    # Zenoh refuses any other link protocol, so nothing reaches this session in clear.
    config.insert_json5("transport/link/protocols", json.dumps(list(SECURE_PROTOCOLS)))
    own_key, own_certificate = str(credentials.private_key), str(credentials.certificate)
    tls = {
        "root_ca_certificate": str(credentials.ca),  # trust the run's CA and nothing else
        "listen_private_key": own_key,
        "listen_certificate": own_certificate,
        "connect_private_key": own_key,
        "connect_certificate": own_certificate,
        "enable_mtls": True,  # a listener asks for the client's certificate too
        # A client checks that the router's certificate names the host it connects to
        # (v2x.identity issues it for the run's hosts).
        "verify_name_on_connect": True,
    }
    config.insert_json5("transport/link/tls", json.dumps(tls))


def open_session(
    mode: str = "client",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    credentials: Credentials | None = None,
    access_control: dict[str, Any] | None = None,
) -> zenoh.Session:
    config = session_config(mode, listen, connect, credentials, access_control)
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        if credentials is None or not connect:
            raise
        # Zenoh says only "Timeout!"; the usual causes of a refused TLS link are these.
        raise ConnectionError(
            f"{zenoh_error_text(error)}: no TLS link to {', '.join(connect)} as "
            f"{credentials.name}. The router's certificate must name that address "
            "(v2x keys --host ADDRESS), and both ends need the same run's key store"
        ) from None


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


@dataclass(frozen=True)
class Grant:
    """One allow rule of the router's access control, for one principal."""

    flow: str  # "ingress": from the principal to the router; "egress": to the principal
    messages: tuple[str, ...]  # Zenoh's ACL message types
    key_expr: str  # allows the messages whose key expressions this one includes


def access_control(run: str, vehicles: Iterable[int], egos: Iterable[int]) -> dict[str, Any]:
    """The router's `access_control` config for run `run`: everything is denied, both ways,
    but what each process of the run needs, told apart by its certificate's common name.

    Two kinds of egress grant let the router pass on what a process is allowed to get:
    the puts it subscribed to and the liveliness tokens it watches, and the subscribers of
    what it publishes (declare_subscriber). A client session only sends a put when it
    knows of a matching subscriber, and the router passes on the subscriber's own key
    expression: the channel's tx/**, the egos' rx/**. A grant covers only the key
    expressions it includes, so a vehicle must be told of v2x/<run>/tx/** (that somebody
    listens, never what the others send) for its packets to leave at all.
    """
    # Imported here: the codec package pulls in numpy and the codec, 0.7 s that the
    # router's and the channel's processes would otherwise spend on importing this module.
    from codec.principals import CHANNEL, ego_name, vehicle_name

    watch_liveliness = [  # count live teammates (vehicles), see who is there (egos)
        Grant("ingress", ("declare_liveliness_subscriber", "liveliness_query"), alive_all(run)),
        Grant("egress", ("liveliness_token",), alive_all(run)),
    ]
    principals: dict[str, list[Grant]] = {}
    for vehicle in vehicles:
        principals[vehicle_name(vehicle)] = [
            Grant("ingress", ("put",), tx_key(run, str(vehicle))),
            Grant("egress", ("declare_subscriber",), tx_all(run)),
            Grant("ingress", ("liveliness_token",), alive_key(run, str(vehicle))),
            *watch_liveliness,
        ]
    principals[CHANNEL] = [
        Grant("ingress", ("declare_subscriber",), tx_all(run)),
        Grant("egress", ("put",), tx_all(run)),
        Grant("ingress", ("put",), rx_all(run)),
        Grant("egress", ("declare_subscriber",), rx_all(run)),
        Grant("ingress", ("liveliness_token",), alive_key(run, CHANNEL_ID)),
    ]
    for ego in egos:
        principals[ego_name(ego)] = [
            Grant("ingress", ("declare_subscriber",), rx_all(run)),
            Grant("egress", ("put",), rx_all(run)),
            *watch_liveliness,
        ]
    rules, subjects, policies = [], [], []
    for name, grants in principals.items():
        ids = [f"{name}-{i}" for i in range(len(grants))]
        rules += [
            {
                "id": rule_id,
                "permission": "allow",
                "flows": [grant.flow],
                "messages": list(grant.messages),
                "key_exprs": [grant.key_expr],
            }
            for rule_id, grant in zip(ids, grants)
        ]
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"rules": ids, "subjects": [name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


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
    credentials: Credentials | None = None,
    access_control: dict[str, Any] | None = None,
) -> None:
    """Serve as the run's Zenoh router until stop_event is set (`v2x router`).

    on_listening is called once every endpoint is open; a zenoh.ZError comes before it."""
    session = open_session(
        "router", listen=listen, credentials=credentials, access_control=access_control
    )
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
    """True once something accepts TCP connections at a tcp/ or tls/<host>:<port> endpoint
    (TLS runs over TCP), within `timeout` seconds. Other protocols are taken on trust: only
    Zenoh itself can check them."""
    protocol, _, address = endpoint.partition("/")
    if protocol not in ("tcp", "tls"):
        return True
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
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


def free_endpoint(host: str = "127.0.0.1", protocol: str = "tcp") -> str:
    """A tcp, tls or quic endpoint on a port that was free a moment ago (for tests and
    benchmarks). QUIC runs over UDP, so its port is a free UDP port."""
    if protocol not in ("tcp", "tls", "quic"):
        raise ValueError(f"protocol must be tcp, tls or quic, got {protocol!r}")
    kind = socket.SOCK_DGRAM if protocol == "quic" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind((host, 0))
        return f"{protocol}/{host}:{probe.getsockname()[1]}"
