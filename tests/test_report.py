"""The report's run errors, team and security section, from synthetic event logs.

Every event here has the fields the real processes log (docs/emulator.md, "The event
log"); a healthy run is three vehicles sending 1000-byte packets at 10 Hz for 2 s through
a 1 Mbit/s channel to ego 0, after which the orchestrator shuts everything down.
"""

from __future__ import annotations

from typing import Any

import pytest

from v2x.emulator.options import EmulateOptions
from v2x.emulator.report import Report, summary_text

Event = dict[str, Any]
VEHICLES = 3
HZ = 10
SIZE = 1000  # bytes of every packet
LAG_S = 0.01  # from the radio model's delivery to the ego's arrival, the same every time
RATE_BPS = 1e6


def options(**changes: Any) -> EmulateOptions:
    return EmulateOptions(vehicles=VEHICLES, duration_s=2.0, rate_bps=RATE_BPS, **changes)


def report_of(events: list[Event], o: EmulateOptions | None = None, **kwargs: Any) -> dict:
    report = Report(o or options(), "r", **kwargs)
    for e in events:
        report.add(e)
    return report.build(interrupted=False, seconds=3.0)


def sent(v: int, t: float) -> Event:
    return {"proc": f"vehicle-{v}", "event": "sent", "t": t, "vehicle": v, "seq": 0,
            "step": round(t * HZ), "bytes": SIZE, "nodes": 10, "lateness_s": 0.001}  # fmt: skip


def offered(sender: str, t: float) -> Event:
    return {"proc": "channel", "event": "offered", "t": t, "id": 0, "sender": sender,
            "bytes": SIZE}  # fmt: skip


def delivered(sender: str, t: float) -> Event:
    return {"proc": "channel", "event": "delivered", "t": t, "id": 0, "sender": sender,
            "bytes": SIZE, "arrival": t, "departure": t, "delivered": t,
            "published": t}  # fmt: skip


def arrival(sender: str, t: float, ego: int = 0, size: int = SIZE) -> Event:
    return {"proc": f"ego-{ego}", "event": "arrival", "t": t, "t_arrival": t, "ego": ego,
            "sender": sender, "seq": 0, "step": 0, "capture": t - 0.05, "bytes": size,
            "nodes": 10, "dropped": 0}  # fmt: skip


def rejected(sender: str, t: float, reason: str, ego: int = 0) -> Event:
    return {"proc": f"ego-{ego}", "event": "rejected", "t": t, "t_arrival": t, "ego": ego,
            "sender": sender, "reason": reason, "bytes": SIZE}  # fmt: skip


def liveliness(kind: str, vehicle: str, t: float) -> Event:
    return {"proc": "ego-0", "event": kind, "t": t, "ego": 0, "vehicle": vehicle}


def exited(name: str, exitcode: int, t: float) -> Event:
    return {"proc": "orchestrator", "event": "exit", "t": t, "name": name, "exitcode": exitcode}


def shutdown(t: float) -> Event:
    return {"proc": "orchestrator", "event": "shutdown", "t": t}


def traffic(vehicle: int, start: float = 0.0, end: float = 2.0) -> list[Event]:
    """One vehicle's packets, each sent, offered, delivered and received by ego 0."""
    events = []
    for step in range(round(start * HZ), round(end * HZ)):
        t = step / HZ
        sender = str(vehicle)
        events += [sent(vehicle, t), offered(sender, t), delivered(sender, t + 0.005)]
        events.append(arrival(sender, t + 0.005 + LAG_S))
    return events


def healthy_run(exits: dict[str, tuple[int, float]] | None = None) -> list[Event]:
    """A whole run; `exits` replaces children's (exit status, time) and says when they
    exited: before the shutdown at 3.0 s if the time is earlier."""
    children = ["router", "channel", "ego-0"] + [f"vehicle-{v}" for v in range(VEHICLES)]
    events = [{"proc": "orchestrator", "event": "spawn", "t": -5.0, "name": name, "pid": 100 + i}
              for i, name in enumerate(children)]  # fmt: skip
    events += [liveliness("join", str(v), -1.0) for v in range(VEHICLES)]
    for v in range(VEHICLES):
        events += traffic(v)
    ends = {f"vehicle-{v}": (0, 2.1) for v in range(VEHICLES)}
    ends |= {"ego-0": (0, 2.9), "channel": (0, 3.2), "router": (0, 3.3)}
    ends |= exits or {}
    orchestrator = [exited(name, code, t) for name, (code, t) in ends.items()]
    orchestrator.append(shutdown(3.0))
    orchestrator.sort(key=lambda e: e["t"])  # its log is in order
    return events + orchestrator


def errors_of(r: dict) -> list[tuple[str, str]]:
    return [(e["proc"], e["kind"]) for e in r["run"]["errors"]]


# ------------------------------------------------------------------ run errors


def test_a_healthy_run_has_no_errors():
    r = report_of(healthy_run())
    assert r["run"]["errors"] == []
    assert set(r["vehicles"]) == {"0", "1", "2"}
    assert all(v["sent"] == v["delivered"] == v["received"] == 20 for v in r["vehicles"].values())
    assert [x["vehicle"] for x in r["membership"]["joined"]] == ["0", "1", "2"]
    assert r["membership"]["left"] == [] and r["membership"]["unknown"] == {}
    assert "ERROR" not in summary_text(r)


def test_the_order_the_logs_are_read_in_does_not_matter():
    """LogReader reads one process's file after another (channel, egos, orchestrator,
    router, vehicles), not in time order."""
    events = healthy_run({"channel": (-9, 1.2)})
    by_file = sorted(events, key=lambda e: e["proc"])  # stable: each file stays in order
    assert report_of(by_file) == report_of(events)


def test_a_channel_killed_before_the_shutdown_is_a_run_error():
    r = report_of(healthy_run({"channel": (-9, 1.2)}))
    assert errors_of(r) == [("channel", "died")]
    error = r["run"]["errors"][0]
    assert error["exitcode"] == -9 and error["t"] == 1.2
    assert "-9 (SIGKILL) at 1.2 s, before the shutdown" in error["error"]
    text = summary_text(r)
    assert "1 RUN ERROR(S)" in text.splitlines()[0]
    assert text.splitlines()[1].startswith("  ERROR     channel (died): exited with status -9")


@pytest.mark.parametrize("name", ["channel", "router"])
def test_the_channel_or_router_ending_before_the_shutdown_is_a_run_error(name):
    r = report_of(healthy_run({name: (0, 2.5)}))
    assert errors_of(r) == [(name, "died")]
    assert "it runs until told to stop" in r["run"]["errors"][0]["error"]


def test_a_killed_ego_is_a_run_error():
    r = report_of(healthy_run({"ego-0": (-9, 1.5)}))
    assert errors_of(r) == [("ego-0", "died")]


def test_a_child_killed_while_stopping_is_a_run_error():
    r = report_of(healthy_run({"vehicle-1": (-15, 8.5)}))  # after the shutdown at 3.0 s
    assert errors_of(r) == [("vehicle-1", "died")]
    assert "-15 (SIGTERM) at 8.5 s, during the shutdown" in r["run"]["errors"][0]["error"]


def test_errors_the_processes_logged_come_first():
    events = healthy_run({"channel": (1, 2.0)})
    events.append({"proc": "channel", "event": "error", "t": 2.0, "error": "ZError: gone"})
    r = report_of(events)
    assert errors_of(r) == [("channel", "reported"), ("channel", "died")]
    assert r["run"]["errors"][0]["error"] == "ZError: gone"


def test_a_channel_that_hears_nothing_in_a_whole_run_is_a_run_error():
    """A router for another run id or key store refuses everything, silently."""
    unheard = [e for e in healthy_run() if e["event"] not in ("offered", "delivered", "arrival")]
    r = report_of(unheard)
    assert errors_of(r) == [("channel", "unheard")]
    assert "vehicles sent 60" in r["run"]["errors"][0]["error"]
    # without a channel here, silence proves nothing
    assert report_of(unheard, options(channel=False))["run"]["errors"] == []


def test_received_more_than_delivered_is_a_counts_error():
    # A forged packet on rx/1 that the (insecure) ego took for vehicle 1's.
    events = healthy_run() + [arrival("1", 1.55), arrival("1", 1.56)]
    r = report_of(events)
    assert errors_of(r) == [("vehicle-1", "counts")]
    error = r["run"]["errors"][0]
    assert error["received"] == 22 and error["delivered"] == 20
    assert error["error"] == "ego 0 received 22 packets from vehicle 1, the channel delivered 20"


def test_delivered_more_than_sent_is_a_counts_error():
    # Somebody else put a packet on tx/2: the channel carried it as vehicle 2's.
    events = healthy_run() + [offered("2", 1.55), delivered("2", 1.56), arrival("2", 1.57)]
    r = report_of(events)
    assert errors_of(r) == [("vehicle-2", "counts")]
    assert r["run"]["errors"][0]["error"] == (
        "the channel delivered 21 packets of vehicle 2, which sent 20"
    )


def _of_vehicle_1(e: Event) -> bool:
    return e["proc"] == "vehicle-1" or e.get("sender") == "1"


def test_a_killed_vehicle_may_leave_its_last_packet_unlogged():
    """It logs "sent" after handing the packet to Zenoh: killed in between, the channel
    has one packet more of it. That is not a counts error (its death is one)."""
    events = healthy_run({"vehicle-1": (-9, 1.25)})
    events = [e for e in events if not (_of_vehicle_1(e) and e["t"] >= 1.2)]
    events += [offered("1", 1.2), delivered("1", 1.205), arrival("1", 1.215)]  # not sent
    assert errors_of(report_of(events)) == [("vehicle-1", "died")]
    events += [offered("1", 1.3), delivered("1", 1.305)]  # two: one too many
    assert errors_of(report_of(events)) == [("vehicle-1", "died"), ("vehicle-1", "counts")]


def test_counts_taken_on_another_host_are_not_compared():
    # Vehicle 5 of the team runs on another host: its sent count is not in these logs.
    team = {0, 1, 2, 5}
    events = healthy_run() + traffic(5)
    events = [e for e in events if e["proc"] != "vehicle-5"]
    r = report_of(events, team=team)
    assert r["run"]["errors"] == []
    assert r["vehicles"]["5"]["sent"] == 0 and r["vehicles"]["5"]["delivered"] == 20
    # Nor is anything the ego received with what a channel on another host delivered.
    no_channel = [e for e in healthy_run() if e["proc"] != "channel"]
    assert report_of(no_channel, options(channel=False))["run"]["errors"] == []


def flood(sender: str, packets: int, start: float = 2.5) -> list[Event]:
    """Packets on rx/<sender> at ego 0 that no channel carried, 6 ms apart; by default
    after the healthy run's last packet (its windows do not meet)."""
    return [arrival(sender, start + 0.006 * i) for i in range(packets)]


def test_arrivals_above_what_the_channel_can_carry_are_a_throughput_error():
    o = options()
    # In any 1 s the channel lets through the rate, its bucket, and one packet (the lags
    # here are all the same, so their spread adds nothing).
    allowed = RATE_BPS / 8 + o.shaper_config().depth_bytes + SIZE
    fits = int(allowed // SIZE)
    r = report_of(healthy_run() + flood("9", fits), o)
    assert r["run"]["errors"] == []
    r = report_of(healthy_run() + flood("9", fits + 1), o)
    assert errors_of(r) == [("ego-0", "throughput")]
    error = r["run"]["errors"][0]
    assert error["window_bits"] == 8 * (fits + 1) * SIZE > error["allowed_bits"]
    assert error["allowed_bits"] == pytest.approx(8 * allowed)
    assert error["window_start"] == 2.5 and "in the 1 s from 2.5 s" in error["error"]
    assert r["channel"]["max_window_throughput_bps"] == error["window_bits"]


def test_packets_that_never_crossed_the_channel_cannot_widen_its_allowance():
    """A flood put on rx/1 directly: its arrivals pair with no delivery of the radio
    model, so the lag spread stays that of the real packets, and the excess is an error."""
    flood = [arrival("1", 0.05 + k / 1000) for k in range(300)]  # 2.4 Mbit in 0.3 s
    r = report_of(sorted(healthy_run() + flood, key=lambda e: e["t"]))  # the ego's log order
    assert ("ego-0", "throughput") in errors_of(r)


def test_rejected_packets_count_towards_the_throughput():
    events = healthy_run() + [rejected("9", 2.5 + 0.006 * i, "unsigned") for i in range(150)]
    assert errors_of(report_of(events)) == [("ego-0", "throughput")]


def test_packets_the_transport_held_back_are_no_throughput_error():
    """Packets held back reach the ego closer together than they left the radio:
    arrivals in 1 s come from deliveries in 1 s + the spread of the lags."""
    o = options()
    per_s = int(RATE_BPS / 8 / SIZE)  # vehicle 0 alone keeps the channel busy
    events = []
    for i in range(2 * per_s):
        t = i / per_s
        held = 0.5 <= t < 0.8  # these arrive all at once, when the transport lets go
        events += [sent(0, t), offered("0", t), delivered("0", t)]
        events.append(arrival("0", 0.81 if held else t + LAG_S))
    r = report_of(events, o)
    above = RATE_BPS + 8 * (o.shaper_config().depth_bytes + SIZE)
    assert r["channel"]["max_window_throughput_bps"] > above  # bunched, not more
    assert r["run"]["errors"] == []
    # Without the channel's log the spread is not measurable: a generous one is assumed.
    no_channel = [e for e in events if e["proc"] != "channel"]
    assert report_of(no_channel, options(channel=False))["run"]["errors"] == []


def test_in_per_sender_mode_every_sender_has_a_radio():
    o = options(mode="per-sender")
    per_sender = int(RATE_BPS / 8 / SIZE)  # packets each radio carries in a second
    events = healthy_run() + flood("7", per_sender) + flood("8", per_sender)
    assert report_of(events, o)["run"]["errors"] == []
    events += flood("8", 10, start=2.503)
    r = report_of(events, o)
    assert errors_of(r) == [("ego-0", "throughput")]
    assert "from sender 8" in r["run"]["errors"][0]["error"]


# ------------------------------------------------------------------ only the run's vehicles


def test_a_fake_liveliness_token_is_no_vehicle():
    events = healthy_run() + [liveliness("join", "17", 0.5), liveliness("leave", "17", 1.0)]
    events += [arrival("17", 0.6)]  # and a packet under its name
    r = report_of(events)
    assert "17" not in r["vehicles"]
    assert [x["vehicle"] for x in r["membership"]["joined"]] == ["0", "1", "2"]
    assert r["membership"]["left"] == []
    assert r["membership"]["unknown"] == {"17": {"joined": 1, "left": 1, "offered": 0,
                                                 "arrived": 1}}  # fmt: skip
    assert r["latency_ms"]["count"] == VEHICLES * 2 * HZ  # the teammates' packets only
    assert r["ego"]["per_ego"]["0"]["received"] == VEHICLES * 2 * HZ + 1  # all on rx/**
    assert "unknown names: 17" in summary_text(r)


def test_many_fake_tokens_and_a_forged_sender_at_the_channel():
    events = healthy_run() + [liveliness("join", str(v), 0.5) for v in range(10, 24)]
    events += [liveliness("leave", str(v), 1.0) for v in range(10, 24)]
    events += [offered("30", 1.0)]
    r = report_of(events)
    assert set(r["vehicles"]) == {"0", "1", "2"}
    assert len(r["membership"]["joined"]) == 3 and r["membership"]["left"] == []
    assert list(r["membership"]["unknown"]) == [str(v) for v in range(10, 24)] + ["30"]
    assert r["membership"]["unknown"]["30"]["offered"] == 1


def test_the_team_given_by_the_orchestrator():
    events = healthy_run() + [liveliness("join", "5", 0.5), liveliness("leave", "5", 1.0)]
    r = report_of(events, team={0, 1, 2, 5})
    assert [x["vehicle"] for x in r["membership"]["joined"]] == ["0", "1", "2", "5"]
    assert [x["vehicle"] for x in r["membership"]["left"]] == ["5"]
    assert r["run"]["team"] == ["0", "1", "2", "5"] and r["membership"]["unknown"] == {}


# ------------------------------------------------------------------ security


def test_rejected_packets_are_counted_by_reason():
    events = healthy_run()
    events += [rejected("1", 1.51, "bad_signature"), rejected("1", 1.52, "bad_signature")]
    events += [rejected("1", 1.53, "replay"), rejected("40", 1.54, "unknown_signer")]
    events.append({"proc": "channel", "event": "rejected", "t": 1.6, "sender": "2",
                   "reason": "unsigned", "bytes": SIZE})  # fmt: skip
    report = Report(options(), "r")
    for e in events:
        report.add(e)
    assert report.progress_line(2.0).endswith("rejected 4")
    r = report.build(interrupted=False, seconds=3.0)
    assert r["security"] == {
        "mode": "secure",
        "verified": VEHICLES * 2 * HZ,  # no ego_stop: every accepted arrival was verified
        "rejected": {"bad_signature": 2, "replay": 1, "unknown_signer": 1},
        "rejected_total": 4,
        "channel_rejected": {"unsigned": 1},
        "unknown_signers": {"40": 1},
    }
    # Refused packets are not received from vehicle 1: the counts hold.
    assert r["run"]["errors"] == [] and r["vehicles"]["1"]["received"] == 20
    assert "security  secure: 60 packets verified, 4 rejected (bad_signature 2, replay 1, " \
        "unknown_signer 1); channel rejected 1" in summary_text(r)  # fmt: skip


def test_the_totals_at_the_stops_are_the_processes_own_word():
    events = healthy_run() + [rejected("1", 1.51, "too_old")]
    events.append({"proc": "ego-0", "event": "ego_stop", "t": 2.9, "ego": 0, "cpu_s": 1.0,
                   "verified": 61, "rejected": {"too_old": 3},
                   "unknown_signers": {"40": 2}})  # fmt: skip
    events.append({"proc": "channel", "event": "stats", "t": 3.2, "rejected": {"future": 5}})
    s = report_of(events)["security"]
    assert s["verified"] == 61 and s["rejected"] == {"too_old": 3} and s["rejected_total"] == 3
    assert s["unknown_signers"] == {"40": 2} and s["channel_rejected"] == {"future": 5}


def test_an_insecure_run_says_so():
    r = report_of(healthy_run(), options(insecure=True))
    assert r["security"]["mode"] == "insecure" and r["security"]["verified"] == 0
    assert r["security"]["warning"] == (
        "insecure run: packets were not signed or verified; anyone on the router could "
        "inject, replay or forge them"
    )
    assert "security  INSECURE: packets were not signed or verified" in summary_text(r)


def test_copies_of_the_world_that_differ_are_a_run_error():
    from v2x.emulator.run_checks import world_agreement, world_disagrees

    digests = {0: {"vehicle-0": "a", "ego-0": "a"}, 10: {"vehicle-0": "b", "ego-0": "c"}}
    digests[20] = {"vehicle-0": "d"}  # one process alone checks nothing
    assert world_agreement(digests) == {"checked_steps": 2, "disagreeing_steps": [10]}
    (error,) = world_disagrees(digests)
    assert error["kind"] == "world_disagrees" and "first at step 10" in error["error"]
    assert world_disagrees({0: {"vehicle-0": "a", "ego-0": "a"}}) == []
