"""The intruder of the multi-host lab (v2x.multihost): what a stranger on the network
tries against a secured run, run inside its own namespace (`python -m v2x.multihost
intruder`), bounded.

It tries a plain tcp/ session on the router's TLS port, TLS with a certificate of another
CA (trusting the router's CA or not), and, with one of the run's vehicle certificates, the
publishing attacks: puts on v2x/<run>/rx/0 and v2x/<run>/tx/7, a liveliness token
v2x/<run>/alive/9, and a subscription to v2x/<run>/**. It writes what each attempt got
and Zenoh's own reason for every refusal.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

INTRUDER_VEHICLE = 7  # the intruder puts on tx/7 ...
INTRUDER_TOKEN = 9  # ... and declares alive/9: neither is in the run
INTRUDER_PAYLOAD = b"\x00intruder: not a packet of this run" * 8
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # Zenoh colours its log even into a file


def _attempt(
    name: str,
    expect: str,
    what: str,
    make_config: Callable[[], Any],
    run: str,
    timeout_ms: int,
    window_s: float,
    log: Path,
) -> dict[str, Any]:
    """Open a client session; if it opens, attack for `window_s` and listen. A refusal
    comes with Zenoh's reasons for each failed try, from its log (in `log`)."""
    import zenoh

    from v2x.transport import alive_all, alive_key, rx_key, tx_key, zenoh_error_text

    out: dict[str, Any] = {"name": name, "expect": expect, "what": what}
    try:
        config = make_config()
    except ValueError as error:  # our own code refused to build it
        return {**out, "outcome": "refused", "error": f"config: {error}", "open_s": 0.0}
    config.insert_json5("connect/timeout_ms", str(timeout_ms))
    started = time.monotonic()
    try:
        with _zenoh_log(log) as why:
            session = zenoh.open(config)
    except zenoh.ZError as error:
        out.update(outcome="refused", error=zenoh_error_text(error), why=why)
        out["open_s"] = time.monotonic() - started
        return out
    out.update(outcome="opened", open_s=time.monotonic() - started)
    data: list[str] = []
    tokens: list[str] = []
    own_token = alive_key(run, str(INTRUDER_TOKEN))
    try:
        out["zid"] = str(session.info.zid())
        out["routers"] = len(list(session.info.routers_zid()))
        out["subscribed"] = f"v2x/{run}/**"
        session.declare_subscriber(
            out["subscribed"],
            lambda sample: data.append(str(sample.key_expr)),
            allowed_origin=zenoh.Locality.REMOTE,  # not its own puts
        )
        session.liveliness().declare_subscriber(
            alive_all(run), lambda sample: tokens.append(str(sample.key_expr)), history=True
        )
        token = session.liveliness().declare_token(own_token)
        puts = 0
        end = time.monotonic() + window_s
        while time.monotonic() < end and puts < 100:  # bounded either way
            session.put(rx_key(run, "0"), INTRUDER_PAYLOAD)
            session.put(tx_key(run, str(INTRUDER_VEHICLE)), INTRUDER_PAYLOAD)
            puts += 2
            time.sleep(0.2)
        time.sleep(0.3)  # for anything the router would pass back
        token.undeclare()
        out.update(
            puts=puts,
            put_keys=[rx_key(run, "0"), tx_key(run, str(INTRUDER_VEHICLE))],
            token=own_token,
            data_samples=len(data),
            data_keys=sorted(set(data)),
            # Its own token may come back to it locally; the others are the run's.
            tokens_seen=sorted(set(tokens) - {own_token}),
        )
    finally:
        session.close()
    return out


@contextlib.contextmanager
def _zenoh_log(path: Path) -> Iterator[list[str]]:
    """Zenoh's log lines (its tracing writes to standard output) into `path` while the
    block runs; yields the list that then gets why each connection try failed, in Zenoh's
    words ("invalid peer certificate: BadSignature", "early eof"), each once."""
    why: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield why
    finally:
        for target, fd in enumerate(saved, start=1):
            os.dup2(fd, target)
            os.close(fd)
        for line in _ANSI.sub("", path.read_text(errors="replace")).splitlines():
            _, found, reason = line.partition("Unable to connect to configured peer ")
            if found:
                reason = reason.partition("! ")[2].split(" at /")[0].strip()
                reason = re.sub(r"(\d+\.\d+\.\d+\.\d+):\d+ =>", r"\1 =>", reason)  # client port
                if reason and reason not in why:
                    why.append(reason)


def intruder_main(args: argparse.Namespace) -> int:
    """`python -m v2x.multihost intruder`: every attempt once, inside the intruder's
    namespace; the outcomes as JSON in --out."""
    import dataclasses

    import zenoh

    from v2x.identity import KeyStore
    from v2x.transport import session_config

    stolen = KeyStore(args.stolen).credentials(args.stolen_name)
    foreign = KeyStore(args.foreign).credentials(args.foreign_name)
    tls, tcp = f"tls/{args.router}", f"tcp/{args.router}"
    attempts = [
        (
            "stolen-vehicle-certificate",
            "opened",
            f"TLS with {args.stolen_name}'s certificate of the run, copied from its host: "
            "the ACL lets it use only that vehicle's keys",
            lambda: session_config("client", connect=[tls], credentials=stolen),
        ),
        (
            "plain-tcp",
            "refused",
            "a plain tcp/ session without TLS on the router's TLS port",
            lambda: session_config("client", connect=[tcp]),
        ),
        (
            "other-ca",
            "refused",
            "TLS with a certificate of another CA, trusting only that CA",
            lambda: session_config("client", connect=[tls], credentials=foreign),
        ),
        (
            "other-ca-trusting-the-run",
            "refused",
            "TLS with a certificate of another CA, trusting the run's CA (so only the router "
            "can refuse)",
            lambda: session_config(
                "client", connect=[tls], credentials=dataclasses.replace(foreign, ca=stolen.ca)
            ),
        ),
    ]
    # Zenoh logs why each connection try failed at debug level; nothing else is needed.
    zenoh.init_log_from_env_or("error,zenoh::net::runtime::orchestrator=debug")
    logs = Path(args.out).with_suffix(".zenoh")
    logs.mkdir(exist_ok=True)
    wait = args.at - time.time()
    time.sleep(min(max(0.0, wait), 120.0))
    started = time.time()
    results = []
    for name, expect, what, make in attempts:
        begun = time.time()
        result = _attempt(name, expect, what, make, args.run, args.timeout_ms, args.window,
                          logs / f"{name}.log")  # fmt: skip
        results.append(result | {"wall_start": begun, "wall_end": time.time()})
    Path(args.out).write_text(
        json.dumps({"router": args.router, "started_wall": started, "attempts": results}, indent=2)
    )
    for r in results:
        why = "; ".join(r.get("why") or [])
        print(f"{r['name']}: {r['outcome']} {why}".rstrip(), flush=True)
    return 0
