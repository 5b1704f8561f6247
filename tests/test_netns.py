"""The kernel cross-check lab: namespaces come and go cleanly, and tbf holds the rate.

Skipped where network namespaces are unavailable (not root, no iproute2).
"""

from __future__ import annotations

import subprocess

import pytest

from v2x.netns import (
    FRAGMENT_DATA,
    MIN_SIZE,
    Lab,
    LabConfig,
    Schedule,
    existing_namespaces,
    frame_sizes,
    matching_shaper_config,
    on_wire_size,
    run_traffic,
    unavailable_reason,
)
from v2x.shaper import on_air_size

REASON = unavailable_reason()
needs_netns = pytest.mark.skipif(REASON is not None, reason=f"netns unavailable: {REASON}")


def host_links() -> str:
    """The host namespace's interfaces, without counters that change by themselves."""
    out = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, timeout=10).stdout
    return "\n".join(sorted(line.split(" link/")[0] for line in out.splitlines()))


def test_framing_matches_the_shaper():
    config = matching_shaper_config(LabConfig())
    for size in (MIN_SIZE, 1400, 1401, 1427, 1428, 2800, 8800, 65515):
        frames = frame_sizes(size)
        assert sum(frames) == size and all(MIN_SIZE <= f <= FRAGMENT_DATA for f in frames)
        assert on_wire_size(size) == on_air_size(
            size, config.mtu_bytes, config.frame_overhead_bytes
        )
    with pytest.raises(ValueError):
        frame_sizes(MIN_SIZE - 1)


def test_config_is_checked():
    with pytest.raises(ValueError):
        LabConfig(vehicles=0)
    with pytest.raises(ValueError):
        LabConfig(mode="mesh")
    with pytest.raises(ValueError):
        LabConfig(burst_bytes=100)  # cannot hold one frame


@needs_netns
def test_lab_sets_up_and_tears_down_cleanly():
    before_links, before_ns = host_links(), set(existing_namespaces())
    lab = Lab(LabConfig(vehicles=2, rate_bps=5e6, mode="per-sender"))
    with lab:
        assert set(lab.namespaces) <= set(existing_namespaces())
        assert host_links() == before_links  # nothing was added to the host namespace
        routes = lab.exec(lab.vehicles[1], ["ip", "-4", "addr", "show", "dev", "eth0"])
        assert "10.213.2.1/30" in routes
        assert "tbf" in lab.qdisc_stats()
        # Each vehicle reaches the receiver through the hub.
        schedule = Schedule({1: [(0.0, 200)], 2: [(0.05, 3000)]})
        records, _ = run_traffic(lab, schedule, duration_s=0.1, drain_s=0.3)
        assert all(r.arrived is not None for r in records)
    assert set(existing_namespaces()) == before_ns
    assert host_links() == before_links
    lab.teardown()  # twice is harmless


@needs_netns
def test_teardown_runs_when_setup_fails(monkeypatch):
    lab = Lab(LabConfig(vehicles=1))
    monkeypatch.setattr(lab, "_link", lambda *a: (_ for _ in ()).throw(RuntimeError("boom")))
    before = set(existing_namespaces())
    with pytest.raises(RuntimeError, match="boom"):
        lab.setup()
    assert set(existing_namespaces()) == before


@needs_netns
def test_tbf_limits_throughput():
    rate_bps = 2e6
    # One fragment per datagram (so a drop loses a whole datagram, as in the shaper),
    # offered at about twice the rate for 2.5 s.
    size = FRAGMENT_DATA
    per_second = int(2 * rate_bps / 8 / on_wire_size(size))
    duration = 2.5
    schedule = Schedule({1: [(i / per_second, size) for i in range(int(duration * per_second))]})
    lab_config = LabConfig(vehicles=1, rate_bps=rate_bps, mode="shared", limit_bytes=64 * 1024)
    with Lab(lab_config) as lab:
        records, _ = run_traffic(lab, schedule, duration_s=duration, drain_s=0.5)
    arrived = sorted(r.arrived for r in records if r.arrived is not None)
    lost = sum(r.arrived is None for r in records)
    assert lost > 0.3 * len(records)  # the queue overflowed: tbf dropped the excess
    t0 = min(r.sent for r in records)
    steady = [t for t in arrived if t0 + 0.5 <= t < t0 + duration]
    measured = 8 * len(steady) * on_wire_size(size) / (duration - 0.5)
    assert 0.9 * rate_bps < measured < 1.03 * rate_bps
