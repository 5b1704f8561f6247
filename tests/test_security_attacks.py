"""The audit's attacks on real `v2x emulate` runs (bench/attacks.py's attacker), short.

A secured run with an insider: it holds vehicle 5's credential of the run (vehicle 5 is in
the key store but does not run) and ego 0's, so the router lets it publish on tx/5 and
declare alive/5, and nothing else. It forges vehicle 3's packets (signed with its own
key, with another CA's, and bare), puts on tx/17, replays its own signed packet and a
captured one of vehicle 1, declares fake tokens (alive/9, alive/10..23), and tampers one
byte of signed packets. Nothing of it may be scored, the rejections must be counted by
reason, no fake vehicle may join, and the run must end with status 0.

And an insecure run in which a forged packet put straight on rx/3 is scored: if security
silently turned off, the first test would see the same and fail.

Bench: `python -m bench.security --out DIR` measures all of it, with numbers.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.attack_plan import ATTACK_SEQ0, FORGED_AS, INSIDER, Phase
from bench.security_analysis import analyse, attribute_pairs, classify_arrivals
from bench.security_runs import Scenario, key_store_vehicles, run_scenario
from codec.envelope import REASONS

VEHICLES = 4  # 0..3 run; vehicle 3 is a real teammate the insider impersonates


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """An untrained NOPE: inference costs the same, and nothing here depends on its skill."""
    from nope.checkpoint import checkpoint_state, save_checkpoint
    from nope.model import NOPE

    path = tmp_path_factory.mktemp("model") / "untrained.pt"
    save_checkpoint(path, checkpoint_state(NOPE()))
    return path


def scored_kinds(result) -> list[str]:
    """The kind of the arrival every scored pair was made of (bench.security's tracing)."""
    kinds = classify_arrivals(result.ego_log, {str(INSIDER)})
    arrivals = [i for i, e in enumerate(result.ego_log) if e["event"] == "arrival"]
    kind_at = dict(zip(arrivals, kinds))
    return [kind_at.get(i, "unattributed") for i in attribute_pairs(result.ego_log)]


def test_secured_run_scores_nothing_of_an_insider(tmp_path, checkpoint):
    scenario = Scenario("insider", ("insider",), False, VEHICLES, 6.0)
    phases = [
        Phase(0, 0.0, 0.8),  # baseline
        Phase(1, 0.8, 1.8),  # vehicle 3 forged on tx/5 (three ways) and on rx/3 (ACL)
        Phase(2, 1.8, 2.8),  # tx/17 (ACL), and a small flood on tx/5 as itself
        Phase(3, 2.8, 3.8),  # replays: its own signed packet, vehicle 1's captured one
        Phase(4, 3.8, 4.8),  # alive/10..23 and alive/30..43 (ACL), alive/5 (its own)
        Phase(6, 4.8, 5.8),  # a byte flipped in signed packets
    ]
    result = run_scenario(
        scenario,
        tmp_path / "scratch",
        tmp_path,
        checkpoint=str(checkpoint),
        phases=phases,
        flood_share=0.05,  # a packet per step: the flood is the next bench's business
        extra_tokens=(9,),
    )
    report = result.report
    assert result.status == 0, result.output
    assert not result.left_behind  # the run's process group is empty
    assert report["run"]["errors"] == []
    (insider,) = result.attackers
    assert [c.ok for c in insider.connections] == [True, True]  # vehicle-5 and ego-0
    sent = {(s.attack, s.key, s.expect): s.count for s in insider.sent.values()}
    assert sent[(1, f"tx/{INSIDER}", "wrong_signer")] > 0 and sent[(1, "rx/3", "acl")] > 0
    assert sent[(2, "tx/17", "acl")] > 0 and sent[(3, f"tx/{INSIDER}", "replay")] == 100

    # Nothing forged, replayed or tampered was accepted, hence none of it was scored.
    kinds = classify_arrivals(result.ego_log, {str(INSIDER)})
    assert kinds.count("forged") == kinds.count("replayed") == 0
    assert kinds.count("real") > 50
    assert "forged" not in scored_kinds(result) and "replayed" not in scored_kinds(result)
    # What the ACL refused never reached the ego: no packet of the attacker's seq range
    # from anyone but vehicle 5, nothing at all from 17.
    ego = result.ego_log
    stray = [e for e in ego if e.get("seq", 0) >= ATTACK_SEQ0 and e["sender"] != str(INSIDER)]
    assert stray == []
    assert not [e for e in ego if e.get("sender") == "17"]
    assert not [e for e in ego if e["event"] == "rejected" and e["sender"] != str(INSIDER)]

    # Counted by reason: each attack's own reason, and nothing that is not a reason.
    rejected = report["security"]["rejected"]
    assert set(rejected) <= set(REASONS)
    for reason in ("wrong_signer", "bad_certificate", "unsigned", "replay", "bad_signature"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert report["security"]["rejected_total"] == sum(rejected.values())
    assert report["security"]["verified"] > 50

    # No fake vehicle joined: the team is the key store's, alive/9 and 10..23 went nowhere.
    store = {str(v) for v in key_store_vehicles(scenario)}
    assert set(report["vehicles"]) <= store
    assert {x["vehicle"] for x in report["membership"]["joined"]} <= store
    joins = {e["vehicle"] for e in ego if e["event"] == "join"}
    assert "9" not in joins and "17" not in joins and joins <= store
    alive = [e["alive"] for e in result.events if e["event"] == "budget"]
    assert max(alive) <= VEHICLES + 1  # the insider's own alive/5 at most
    figures = analyse(result)
    assert figures["forged_or_replayed_scored"] == 0
    assert figures["fake_joined"]["at_the_ego"] == []


def test_insecure_run_scores_a_forged_packet(tmp_path, checkpoint):
    # Vehicle 3 does not run, so its forged packets have nobody to compete with.
    scenario = Scenario("open", ("insecure",), True, 2, 4.0)
    phases = [Phase(0, 0.0, 1.0), Phase(1, 1.0, 3.0)]
    result = run_scenario(
        scenario, tmp_path / "scratch", tmp_path, checkpoint=str(checkpoint), phases=phases
    )
    assert result.status == 0, result.output
    assert not result.left_behind
    kinds = classify_arrivals(result.ego_log, set())
    assert kinds.count("forged") >= 5
    # Scored: every pair of vehicle 3 (which does not run) was made of a forged packet, as
    # the bench's tracing of pairs back to their arrivals says too.
    pairs = [e for e in result.ego_log if e["event"] == "pair"]
    traced = scored_kinds(result)
    of_three = [kind for e, kind in zip(pairs, traced) if e["mate"] == FORGED_AS]
    assert of_three and set(of_three) == {"forged"}
    assert "unattributed" not in traced
    assert result.report["security"]["mode"] == "insecure"
