"""The secured multi-host recipe on namespaces acting as hosts (v2x.multihost).

One real run: a router namespace, vehicles 0-1 on host B and 2-3 on host C, the channel
and ego 0 on host D, every link mutual TLS under the run's CA with the router's ACL, each
host holding only its own private keys, and an intruder namespace whose sessions must get
nothing in and nothing out. About 40 s.
Skipped, with the reason, where network namespaces are unavailable (not root, no iproute2).
"""

from __future__ import annotations

import subprocess

import pytest

from v2x.multihost import (
    INTRUDER_TOKEN,
    INTRUDER_VEHICLE,
    MultiHostLab,
    RecipeConfig,
    existing_namespaces,
    run_recipe,
    unavailable_reason,
)
from v2x.multihost_analysis import problems

REASON = unavailable_reason()


def host_links() -> str:
    """The host namespace's interfaces, without counters that change by themselves."""
    out = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, timeout=10).stdout
    return "\n".join(sorted(line.split(" link/")[0] for line in out.splitlines()))


def test_the_recipe_is_checked():
    with pytest.raises(ValueError, match="hostb needs 2 vehicles"):
        RecipeConfig(vehicles_b=1)  # vehicle 0 is the ego's own: no teammate on hostb
    with pytest.raises(ValueError, match="intruder's ids"):
        RecipeConfig(vehicles_b=4, vehicles_c=4)  # vehicle 7 would be the run's
    hosts = RecipeConfig(vehicles_b=3, vehicles_c=2).hosts()
    assert [(h.name, h.vehicle_ids, h.egos, h.channel) for h in hosts] == [
        ("hostb", [0, 1, 2], 0, False),
        ("hostc", [3, 4], 0, False),
        ("hostd", [], 1, True),
    ]


def test_teardown_runs_when_setup_fails(monkeypatch):
    if REASON is not None:
        pytest.skip(f"netns unavailable: {REASON}")
    lab = MultiHostLab()
    monkeypatch.setattr(lab, "_link", lambda *a: (_ for _ in ()).throw(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        lab.setup()
    assert not set(lab.namespaces) & set(existing_namespaces())


def test_secured_run_over_hosts_refuses_the_intruder(tmp_path):
    if REASON is not None:
        pytest.skip(f"netns unavailable: {REASON}")
    before = host_links()
    config = RecipeConfig(vehicles_b=2, vehicles_c=2, duration_s=7.0, own_keys_only=True)
    result = run_recipe(config, tmp_path)

    # The lab is gone and the host's own interfaces were never touched.
    assert not set(result["namespaces"].values()) & set(existing_namespaces())
    assert host_links() == before
    # Each host ran with a copy of the key store that cannot issue certificates, holding
    # every certificate (the run's names) but only its own processes' private keys.
    own_keys = {
        "router": ["router-key.pem"],
        "hostb": ["vehicle-0-key.pem", "vehicle-1-key.pem"],
        "hostc": ["vehicle-2-key.pem", "vehicle-3-key.pem"],
        "hostd": ["channel-key.pem", "ego-0-key.pem"],
    }
    for host, keys in own_keys.items():
        store = tmp_path / host / "keys"
        assert sorted(p.name for p in store.glob("*-key.pem")) == keys
        assert (store / "ca.pem").exists() and (store / "vehicle-3.pem").exists()

    assert problems(result) == []  # everything below, and more, in one list
    hosts = result["hosts"]
    assert {name: h["exit"] for name, h in hosts.items()} == dict.fromkeys(hosts, 0)
    assert result["router"]["exit"] == 0
    assert all(h["ready_before_epoch_s"] > 0 for h in hosts.values())
    # The ego on D scored pairs with teammates of both vehicle hosts.
    assert result["ego"]["pairs_by_host"].get("hostb", 0) > 0
    assert result["ego"]["pairs_by_host"].get("hostc", 0) > 0
    security = result["ego"]["security"]
    assert security["mode"] == "secure" and security["verified"] > 0
    assert not security["rejected"] and result["ego"]["decode_errors"] == 0
    # Every packet a vehicle sent crossed its host's link, the router, the channel on D,
    # the router again, and was verified at the ego.
    assert set(result["vehicles"]) == {"0", "1", "2", "3"}
    for v, figures in result["vehicles"].items():
        assert figures["sent"] > 0, v
        assert figures["delivered"] == figures["sent"] == figures["verified"], (v, figures)
    assert security["verified"] == sum(f["verified"] for f in result["vehicles"].values())

    # The intruder: no session without the run's TLS; with a stolen vehicle certificate
    # the router's ACL passes none of its puts, its token or data to it.
    intruder = result["intruder"]
    assert intruder["exit"] == 0
    outcomes = {a["name"]: a for a in intruder["attempts"]}
    for name in ("plain-tcp", "other-ca", "other-ca-trusting-the-run"):
        assert outcomes[name]["outcome"] == "refused", outcomes[name]
    stolen = outcomes["stolen-vehicle-certificate"]
    assert stolen["outcome"] == "opened" and stolen["puts"] > 0
    assert stolen["data_samples"] == 0
    assert f"alive/{INTRUDER_TOKEN}" not in " ".join(stolen["tokens_seen"])
    assert not any(intruder["at_the_run"].values()), intruder["at_the_run"]
    # The router's own log says its ACL refused each of those (rx/0, tx/7, alive/9, and
    # subscribing to v2x/<run>/**).
    assert list(result["router"]["acl_on_intruder"].values()) == ["denied"] * 4
    for forged in (str(INTRUDER_VEHICLE), str(INTRUDER_TOKEN)):
        assert forged not in result["ego"]["joined"]
        assert forged not in result["vehicles"]
