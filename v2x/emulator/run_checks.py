"""The run errors the report finds in the logs, beyond the errors processes log themselves.

- `died`: a child that exited with a non-zero status, or the channel or the router exiting
  before the orchestrator began the shutdown (they run until told to stop).
- `impossible_counts`: a vehicle the channel delivered more packets of than it sent, or an
  ego that received more packets from a vehicle than the channel delivered of it.
- `excess_throughput`: more bytes reaching an ego in a 1 s window than the channel's
  radio can carry in one.
- `world_disagrees`: processes whose copies of the world differ at a step (their logged
  digests, v2x.world.World.digest), so that they saw different worlds.

Each error is a dict with "proc" (the process it is about), "kind" (the check's name) and
"error" (one line for a human), plus the figures behind it. Pure functions of plain data
that the report (v2x.emulator.report) collected: nothing here reads a log or a clock.
"""

from __future__ import annotations

import math
import signal
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from v2x.shaper import ShaperConfig

WINDOW_S = 1.0  # the window of channel.max_window_throughput_bps and of the throughput check
# How far apart, at most, the lags from the radio model's delivery to an ego's arrival may
# be when they cannot be measured (the channel ran on another host). Measured runs stay
# far below; tests/test_emulate.py holds the transport to this.
UNMEASURED_LAG_SPREAD_S = 0.5
RUN_UNTIL_STOPPED = ("channel", "router")  # children that never exit by themselves


def run_error(proc: str, kind: str, error: str, **details: Any) -> dict[str, Any]:
    return {"proc": proc, "kind": kind, "error": error, **details}


# -- children that died


@dataclass(frozen=True)
class ChildExit:
    """The orchestrator's `exit` event of one child."""

    name: str
    exitcode: int
    t: float | None  # run time the orchestrator saw it (within 0.1 s)
    before_shutdown: bool  # logged before the orchestrator's `shutdown` event


def describe_status(exitcode: int) -> str:
    """An exit status as a human reads it: "1", "-9 (SIGKILL)"."""
    if exitcode < 0:
        try:
            return f"{exitcode} ({signal.Signals(-exitcode).name})"
        except ValueError:
            pass
    return str(exitcode)


def died(exits: list[ChildExit]) -> list[dict[str, Any]]:
    """A run error for every child that exited with a non-zero status, and for the channel
    or the router exiting before the shutdown whatever its status. Vehicles and egos end
    by themselves, with status 0, when the run is over."""
    errors = []
    for x in exits:
        early = x.before_shutdown and x.name in RUN_UNTIL_STOPPED
        if x.exitcode == 0 and not early:
            continue
        when = "before the shutdown" if x.before_shutdown else "during the shutdown"
        at = "" if x.t is None else f" at {x.t:.1f} s"
        message = f"exited with status {describe_status(x.exitcode)}{at}, {when}"
        if early and x.exitcode == 0:
            message += " (it runs until told to stop)"
        elif not x.before_shutdown:
            message += " (killed for not stopping in time, or crashed while stopping)"
        errors.append(run_error(x.name, "died", message, exitcode=x.exitcode, t=x.t))
    return errors


# -- counts that cannot be


def impossible_counts(
    sent: Mapping[str, int],
    delivered: Mapping[str, int],
    received: Mapping[tuple[str, str], int],
    *,
    sent_known: set[str],
    delivered_known: bool,
    killed: set[str],
) -> list[dict[str, Any]]:
    """Per vehicle: delivered by the channel > sent by the vehicle, or received by an ego
    from it > delivered. Each only where both counts were taken on this host.

    sent, delivered: per vehicle id; received: per (ego, vehicle id), the packets an ego
    accepted from rx/<vehicle>. sent_known: the vehicles that ran on this host;
    delivered_known: the channel did. killed: the children that exited with a non-zero
    status. A vehicle logs "sent" after handing the packet to Zenoh, and the channel logs
    "delivered" after publishing it, so a process killed in between leaves one packet
    counted on the far side only: one more is allowed of a killed one.
    """
    if not delivered_known:
        return []
    errors = []
    for vehicle in sorted(sent_known, key=vehicle_order):
        unlogged = 1 if f"vehicle-{vehicle}" in killed else 0
        if delivered.get(vehicle, 0) > sent.get(vehicle, 0) + unlogged:
            message = (
                f"the channel delivered {delivered.get(vehicle, 0)} packets of vehicle "
                f"{vehicle}, which sent {sent.get(vehicle, 0)}"
            )
            errors.append(
                run_error(
                    f"vehicle-{vehicle}",
                    "counts",
                    message,
                    sent=sent.get(vehicle, 0),
                    delivered=delivered.get(vehicle, 0),
                )
            )
    unlogged = 1 if "channel" in killed else 0
    for (ego, vehicle), count in sorted(received.items()):
        if count > delivered.get(vehicle, 0) + unlogged:
            message = (
                f"ego {ego} received {count} packets from vehicle {vehicle}, the channel "
                f"delivered {delivered.get(vehicle, 0)}"
            )
            errors.append(
                run_error(
                    f"vehicle-{vehicle}",
                    "counts",
                    message,
                    ego=ego,
                    delivered=delivered.get(vehicle, 0),
                    received=count,
                )
            )
    return errors


def unheard(offered: int, sent: int, channel_local: bool, seconds: float) -> list[dict[str, Any]]:
    """A channel of this host that was offered no packet in a whole run: no vehicle reached
    it, though `sent` were sent here. The usual cause is a router for another run id or
    key store, whose access control refuses everything: nothing else would say so."""
    if not channel_local or offered or seconds < 1.0:
        return []
    here = f", though this host's vehicles sent {sent}" if sent else ""
    message = (
        f"the channel was offered no packet in {seconds:.1f} s{here}: is the router for "
        "this --run and key store?"
    )
    return [run_error("channel", "unheard", message, sent=sent)]


def vehicle_order(vehicle: str) -> tuple[bool, str]:
    """Vehicle ids in numeric order, any other name after them."""
    return (not vehicle.isdigit(), vehicle.zfill(6))


# -- more bytes at an ego than the radio carries


@dataclass(frozen=True)
class Sample:
    """A packet that reached an ego on rx/<sender>, whether it was accepted or not."""

    t: float  # run time of its arrival
    bytes: int
    sender: str


def busiest_window(times: list[float], sizes: list[int], window: float) -> tuple[int, float]:
    """Most bytes in any half-open window [t, t + window) starting at an event, and that t."""
    order = sorted(range(len(times)), key=times.__getitem__)
    t = [times[i] for i in order]
    s = [sizes[i] for i in order]
    best, start = 0, t[0] if t else 0.0
    total = lo = 0
    for hi in range(len(t)):
        total += s[hi]
        while t[hi] - t[lo] >= window:
            total -= s[lo]
            lo += 1
        if total > best:
            best, start = total, t[lo]
    return best, start


def max_window_bytes(times: list[float], sizes: list[int], window: float) -> int:
    """Most bytes in any half-open window [t, t + window) starting at an event."""
    return busiest_window(times, sizes, window)[0]


def lag_spread(
    deliveries: Mapping[str, list[tuple[float, int]]],
    samples: list[Sample],
    since: float = -math.inf,
) -> float:
    """Largest minus smallest (arrival at an ego - delivery by the radio model), in seconds.

    deliveries: per sender, the model's (delivery time, bytes) in the channel's order;
    samples: every packet that reached one ego. Each sample is paired with the earliest
    delivery not yet paired of the same sender and size before it (Zenoh keeps a key's
    packets in order): a packet that never crossed the channel (put on rx/ directly) pairs
    with nothing, and cannot stretch the spread and so hide itself in the allowance.
    Only the lags of samples from run time `since` on count (all are paired).
    """
    waiting: dict[tuple[str, int], deque[float]] = {}
    for sender, delivered in deliveries.items():
        for t, size in delivered:
            waiting.setdefault((sender, size), deque()).append(t)
    lags = []
    for sample in sorted(samples, key=lambda x: x.t):
        queue = waiting.get((sample.sender, sample.bytes))
        if queue and queue[0] <= sample.t:
            lag = sample.t - queue.popleft()
            if sample.t >= since:
                lags.append(lag)
    return max(lags) - min(lags) if lags else 0.0


def excess_throughput(
    samples: Mapping[str, list[Sample]],
    config: ShaperConfig,
    spreads: Mapping[str, float | None],
) -> list[dict[str, Any]]:
    """A run error for every ego that received more in some 1 s window than the channel
    can carry in one (per sender in per-sender mode, where every sender has a radio).

    The radio model lets through at most rate x w + depth + one packet in any window of w
    seconds (a packet counts when its last frame leaves, and its earlier frames may have
    left before the window; docs/emulator.md, "The report"). Jitter and the lag from the
    model's delivery to an ego's arrival (the channel's publish lag, the Zenoh hops) can
    move a packet by up to jitter + the spread of those lags, so arrivals in w seconds
    come from deliveries in w + jitter + spread. samples: per ego, every packet that
    reached it; spreads: per ego, its measured lag spread (None: not measurable here).
    """
    errors = []
    for ego, items in sorted(samples.items()):
        spread = spreads.get(ego)
        if spread is None:
            spread = UNMEASURED_LAG_SPREAD_S
        if config.mode == "per-sender":
            lanes: dict[str, list[Sample]] = {}
            for sample in items:
                lanes.setdefault(sample.sender, []).append(sample)
        else:
            lanes = {"": items}
        for sender, lane in sorted(lanes.items()):
            most, start = busiest_window([x.t for x in lane], [x.bytes for x in lane], WINDOW_S)
            largest = max((x.bytes for x in lane), default=0)
            span = WINDOW_S + config.jitter_s + spread
            allowed = config.rate_bps / 8 * span + config.depth_bytes + largest
            if most <= allowed:
                continue
            of = f" from sender {sender}" if sender else ""
            message = (
                f"ego {ego} received {8 * most / 1e6:.3f} Mbit{of} in the 1 s from "
                f"{start:.1f} s; the channel carries at most {8 * allowed / 1e6:.3f} Mbit "
                f"({config.rate_bps / 1e6:.3g} Mbit/s over {span:.3f} s, plus its "
                f"{config.depth_bytes} B bucket and one {largest} B packet)"
            )
            errors.append(
                run_error(
                    f"ego-{ego}",
                    "throughput",
                    message,
                    window_start=start,
                    window_bits=8 * most,
                    allowed_bits=8 * allowed,
                )
            )
    return errors


# -- copies of the world that disagree


def world_agreement(digests: Mapping[int, Mapping[str, str]]) -> dict[str, Any]:
    """From every process's digest per step: how many steps two or more processes logged,
    and the steps at which they differ."""
    shared = {step: by for step, by in digests.items() if len(by) >= 2}
    differing = sorted(step for step, by in shared.items() if len(set(by.values())) > 1)
    return {"checked_steps": len(shared), "disagreeing_steps": differing}


def world_disagrees(digests: Mapping[int, Mapping[str, str]]) -> list[dict[str, Any]]:
    agreement = world_agreement(digests)
    if not agreement["disagreeing_steps"]:
        return []
    first = agreement["disagreeing_steps"][0]
    by = digests[first]
    groups: dict[str, list[str]] = {}
    for proc, digest in sorted(by.items()):
        groups.setdefault(digest, []).append(proc)
    apart = "; ".join(", ".join(procs) for procs in groups.values())
    return [
        run_error(
            "world",
            "world_disagrees",
            f"the processes' worlds differ at {len(agreement['disagreeing_steps'])} of "
            f"{agreement['checked_steps']} checked steps, first at step {first} ({apart})",
            steps=agreement["disagreeing_steps"][:10],
        )
    ]
