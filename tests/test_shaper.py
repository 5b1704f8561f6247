"""The token-bucket channel model under a fake clock (times are plain floats)."""

from __future__ import annotations

import math
import random
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from v2x.shaper import (
    DEFAULT_DEPTH_BYTES,
    Departure,
    GilbertElliott,
    Shaper,
    ShaperConfig,
    auto_budget,
    frame_count,
    on_air_size,
)

# Round numbers so departure times can be worked out by hand: 1000 bytes/s, frames of
# 100 payload + 10 overhead bytes, a bucket of two full frames (220 bytes).
SMALL = dict(rate_bps=8000, mtu_bytes=100, frame_overhead_bytes=10, depth_bytes=220)


def small(**changes) -> ShaperConfig:
    return ShaperConfig(**{**SMALL, **changes})


def times(departures: list[Departure]) -> dict[object, float]:
    return {d.packet_id: d.departure_time for d in departures}


def test_on_air_size_counts_overhead_per_frame():
    assert frame_count(0, 100) == 1  # an empty packet still takes a frame
    assert frame_count(100, 100) == 1
    assert frame_count(101, 100) == 2
    assert on_air_size(0, 100, 10) == 10
    assert on_air_size(100, 100, 10) == 110
    assert on_air_size(101, 100, 10) == 121
    assert DEFAULT_DEPTH_BYTES == 2 * (1400 + 50)


def test_full_bucket_passes_a_burst_then_paces_at_rate():
    shaper = Shaper(small())
    for i in range(4):
        assert shaper.offer(i, "a", 100, now=0.0).accepted
    # 220 tokens: two 110-byte packets leave at once, then one every 110 / 1000 s.
    assert times(shaper.departures(1.0)) == pytest.approx({0: 0.0, 1: 0.0, 2: 0.11, 3: 0.22})


def test_steady_state_at_twice_the_rate():
    shaper = Shaper(small())
    # 90-byte packets (100 on air) every 50 ms: 2000 bytes/s offered, 1000 bytes/s served.
    for i in range(8):
        shaper.offer(i, "a", 90, now=i * 0.05)
    got = times(shaper.departures(10.0))
    # The bucket (220) absorbs three packets, the fourth waits 30 ms for its last
    # 30 tokens, and from then on one packet leaves every 100 ms.
    expected = {0: 0.0, 1: 0.05, 2: 0.10, 3: 0.18, 4: 0.28, 5: 0.38, 6: 0.48, 7: 0.58}
    assert got == pytest.approx(expected)


def test_traffic_at_exactly_the_rate_waits_for_nothing():
    shaper = Shaper(small())
    for i in range(20):
        shaper.offer(i, "a", 90, now=i * 0.1)  # 100 bytes on air every 100 ms
    for departure in shaper.departures(10.0):
        assert departure.departure_time == pytest.approx(departure.arrival_time)


def test_packet_bigger_than_the_bucket_passes_frame_by_frame():
    shaper = Shaper(small())
    shaper.offer("big", "a", 450, now=0.0)  # 5 frames: 4 x 110 + 60 = 500 bytes on air
    shaper.offer("next", "a", 100, now=0.0)
    # Frames leave at 0, 0, 0.11, 0.22 and 0.28 (cumulative 110, 220, 330, 440, 500 bytes
    # against 220 + 1000 t tokens); the packet is delivered with its last frame.
    assert shaper.next_event_time() == pytest.approx(0.28)
    assert shaper.departures(0.279) == []
    [big] = shaper.departures(0.28)
    assert big.frames == 5
    assert big.start_time == 0.0
    assert big.departure_time == pytest.approx(0.28)
    # The bucket is empty after the big packet: the next one waits a full 110 bytes.
    [after] = shaper.departures(1.0)
    assert after.departure_time == pytest.approx(0.39)
    assert shaper.next_event_time() is None


def test_first_frame_waits_when_bucket_is_low():
    shaper = Shaper(small())
    shaper.offer(0, "a", 200, now=0.0)  # 2 frames, 220 on air: empties the bucket
    shaper.offer(1, "a", 150, now=0.0)  # frames of 110 and 60
    done = {d.packet_id: d for d in shaper.departures(1.0)}
    assert done[1].start_time == pytest.approx(0.11)
    assert done[1].departure_time == pytest.approx(0.17)


def test_frame_overhead_is_charged():
    with_overhead = Shaper(small())
    without = Shaper(small(frame_overhead_bytes=0))
    for shaper in (with_overhead, without):
        shaper.offer(0, "a", 1000, now=0.0)  # 10 frames
    # (1000 + 10 x 10 - 220) / 1000 s versus (1000 - 220) / 1000 s.
    assert with_overhead.departures(5.0)[0].departure_time == pytest.approx(0.88)
    assert without.departures(5.0)[0].departure_time == pytest.approx(0.78)
    assert with_overhead.stats.on_air_bytes == 1100


def test_shared_medium_serialises_senders_and_per_sender_does_not():
    shared, per_sender = Shaper(small(mode="shared")), Shaper(small(mode="per-sender"))
    for shaper in (shared, per_sender):
        for i in range(3):
            shaper.offer(f"a{i}", "a", 100, now=0.0)
            shaper.offer(f"b{i}", "b", 100, now=0.0)
    assert times(shared.departures(5.0)) == pytest.approx(
        {"a0": 0.0, "b0": 0.0, "a1": 0.11, "b1": 0.22, "a2": 0.33, "b2": 0.44}
    )
    assert times(per_sender.departures(5.0)) == pytest.approx(
        {"a0": 0.0, "a1": 0.0, "a2": 0.11, "b0": 0.0, "b1": 0.0, "b2": 0.11}
    )


def fill(shaper: Shaper) -> None:
    """a0, a1 leave at once, a2 is in service; b0, a3, b1 wait: 400 bytes queued."""
    for packet_id, sender in [("a0", "a"), ("a1", "a"), ("a2", "a"), ("b0", "b")]:
        assert shaper.offer(packet_id, sender, 100, now=0.0).accepted
    for packet_id, sender in [("a3", "a"), ("b1", "b")]:
        assert shaper.offer(packet_id, sender, 100, now=0.0).accepted
    assert shaper.queued_bytes == 400


def test_tail_drop_refuses_the_arriving_packet():
    shaper = Shaper(small(queue_limit_bytes=400, drop_policy="tail"))
    fill(shaper)
    admission = shaper.offer("b2", "b", 100, now=0.0)
    assert not admission.accepted and admission.reason == "queue" and admission.evicted == ()
    sent = [d.packet_id for d in shaper.departures(5.0)]
    assert sent == ["a0", "a1", "a2", "b0", "a3", "b1"]
    assert shaper.stats.drops == {"queue": 1, "loss": 0}
    assert shaper.stats.per_sender["b"].dropped_queue == 1


def test_oldest_of_sender_evicts_that_senders_oldest_waiting_packet():
    shaper = Shaper(small(queue_limit_bytes=400, drop_policy="oldest-of-sender"))
    fill(shaper)
    admission = shaper.offer("b2", "b", 100, now=0.0)
    assert admission.accepted
    assert [(d.packet_id, d.reason) for d in admission.evicted] == [("b0", "queue")]
    # a2 is in service and is never dropped, even though it is a's oldest.
    assert [d.packet_id for d in shaper.offer("a4", "a", 100, now=0.0).evicted] == ["a3"]
    # A sender with nothing waiting falls back to tail drop.
    fallback = shaper.offer("c0", "c", 100, now=0.0)
    assert not fallback.accepted and fallback.reason == "queue"
    sent = [d.packet_id for d in shaper.departures(5.0)]
    assert sent == ["a0", "a1", "a2", "b1", "b2", "a4"]
    assert shaper.stats.drops["queue"] == 3


def test_oldest_of_sender_evicts_several_or_none():
    shaper = Shaper(small(queue_limit_bytes=400, drop_policy="oldest-of-sender"))
    fill(shaper)
    # b has 200 bytes waiting: enough room for a 200-byte packet, not for a 300-byte one.
    refused = shaper.offer("b-big", "b", 300, now=0.0)
    assert not refused.accepted and refused.evicted == ()
    taken = shaper.offer("b-mid", "b", 200, now=0.0)
    assert taken.accepted and [d.packet_id for d in taken.evicted] == ["b0", "b1"]


def test_queue_limit_is_per_lane_in_per_sender_mode():
    shaper = Shaper(small(queue_limit_bytes=200, mode="per-sender"))
    for sender in "ab":
        admitted = [shaper.offer(f"{sender}{i}", sender, 100, now=0.0).accepted for i in range(5)]
        # Two leave at once, the next two fill the 200-byte queue, the fifth is dropped.
        assert admitted == [True, True, True, True, False]


def test_time_must_not_go_backwards():
    shaper = Shaper(small())
    shaper.offer(0, "a", 10, now=1.0)
    with pytest.raises(ValueError, match="backwards"):
        shaper.departures(0.5)


def test_config_is_validated():
    with pytest.raises(ValueError, match="full frame"):
        ShaperConfig(depth_bytes=1000)
    with pytest.raises(ValueError, match="drop_policy"):
        ShaperConfig(drop_policy="random")
    with pytest.raises(ValueError, match="not both"):
        ShaperConfig(loss=0.1, gilbert_elliott=GilbertElliott(0.1, 0.1))
    with pytest.raises(ValueError, match="unknown"):
        ShaperConfig.from_dict({"rate": 1})
    config = ShaperConfig.from_dict(
        {"gilbert_elliott": {"p_good_to_bad": 0.1, "p_bad_to_good": 0.3}}
    )
    assert config.gilbert_elliott == GilbertElliott(0.1, 0.3)
    assert ShaperConfig.from_dict(config.to_dict()) == config


def spaced_run(config: ShaperConfig, packets: int, size: int = 100) -> list[Departure]:
    """Packets far enough apart that none waits: only the loss and delay models act."""
    shaper = Shaper(config)
    out = []
    for i in range(packets):
        shaper.offer(i, "a", size, now=float(i))
        out += shaper.departures(float(i))
    return out + shaper.departures(float(packets) + 10)


def loss_rate(departures: list[Departure]) -> float:
    return sum(d.lost for d in departures) / len(departures)


def test_bernoulli_loss_per_packet_and_per_frame():
    per_packet = spaced_run(small(loss=0.1, seed=1), 20_000)
    assert loss_rate(per_packet) == pytest.approx(0.1, abs=0.01)
    # 5 frames each lost with 10 %: a packet survives with 0.9 ** 5.
    per_frame = spaced_run(small(loss=0.1, loss_unit="frame", seed=1), 20_000, size=450)
    assert loss_rate(per_frame) == pytest.approx(1 - 0.9**5, abs=0.015)
    assert all(d.delivered_time is None for d in per_frame if d.lost)


def test_gilbert_elliott_mean_loss_and_bursts():
    ge = GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.2, loss_good=0.0, loss_bad=1.0)
    assert ge.bad_share == pytest.approx(0.2)
    assert ge.mean_loss == pytest.approx(0.2)
    departures = spaced_run(small(gilbert_elliott=ge, seed=3), 50_000)
    assert loss_rate(departures) == pytest.approx(ge.bad_share * ge.loss_bad, abs=0.02)
    # Losses come in bursts of mean length 1 / p_bad_to_good = 5 packets.
    bursts = "".join("x" if d.lost else "." for d in departures).split(".")
    lengths = [len(b) for b in bursts if b]
    assert sum(lengths) / len(lengths) == pytest.approx(5.0, rel=0.1)
    # A partly lossy good state adds its share.
    leaky = GilbertElliott(0.05, 0.2, loss_good=0.1, loss_bad=0.5)
    assert leaky.mean_loss == pytest.approx(0.8 * 0.1 + 0.2 * 0.5)
    assert loss_rate(spaced_run(small(gilbert_elliott=leaky, seed=4), 40_000)) == pytest.approx(
        leaky.mean_loss, abs=0.02
    )


def test_same_seed_same_run_however_often_it_is_polled():
    config = small(loss=0.2, jitter_s=0.05, mode="per-sender", seed=7)
    rng = random.Random(0)
    traffic = [(i * 0.01, rng.choice("abc"), rng.randrange(0, 400)) for i in range(500)]

    def run(poll_every_offer: bool, seed: int = 7) -> list[Departure]:
        shaper = Shaper(ShaperConfig(**{**config.to_dict(), "seed": seed}))
        out = []
        for i, (t, sender, size) in enumerate(traffic):
            shaper.offer(i, sender, size, now=t)
            if poll_every_offer:
                out += shaper.departures(t)
        return sorted(out + shaper.departures(100.0), key=lambda d: d.seq)

    assert run(True) == run(False)
    assert run(True) != run(True, seed=8)


def test_constant_delay_and_uniform_jitter():
    delayed = spaced_run(small(delay_s=0.05), 100)
    assert all(d.delivered_time == pytest.approx(d.departure_time + 0.05) for d in delayed)
    jittered = spaced_run(small(delay_s=0.05, jitter_s=0.01, seed=2), 5000)
    extra = [d.delivered_time - d.departure_time - 0.05 for d in jittered]
    assert min(extra) >= 0 and max(extra) <= 0.01
    assert sum(extra) / len(extra) == pytest.approx(0.005, abs=0.0005)


def test_normal_jitter_is_half_normal():
    departures = spaced_run(small(jitter_s=0.01, jitter_distribution="normal", seed=5), 5000)
    extra = [d.delivered_time - d.departure_time for d in departures]
    assert min(extra) >= 0
    assert sum(extra) / len(extra) == pytest.approx(0.01 * math.sqrt(2 / math.pi), rel=0.05)


def test_jitter_never_reorders_a_lane():
    shaper = Shaper(small(jitter_s=0.5, seed=9))
    for i in range(200):
        shaper.offer(i, "a", 50, now=i * 0.01)  # back to back: jitter far above spacing
    departures = shaper.departures(100.0)
    delivered = [d.delivered_time for d in departures]
    assert delivered == sorted(delivered)
    assert [d.packet_id for d in departures] == list(range(200))


traffic = st.lists(
    st.tuples(
        st.floats(min_value=0, max_value=0.02),  # gap since the previous offer, s
        st.sampled_from("abc"),
        st.integers(min_value=0, max_value=6000),  # up to 5 frames
    ),
    min_size=1,
    max_size=300,
)


@settings(max_examples=60, deadline=None)
@given(traffic=traffic, mode=st.sampled_from(["shared", "per-sender"]))
def test_throughput_in_any_window_is_at_most_rate_plus_depth(traffic, mode):
    config = ShaperConfig(mode=mode, queue_limit_bytes=64 * 1024, drop_policy="oldest-of-sender")
    shaper = Shaper(config)
    now, departures = 0.0, []
    for i, (gap, sender, size) in enumerate(traffic):
        now += gap
        shaper.offer(i, sender, size, now)
        lanes = 1 if mode == "shared" else 3
        assert shaper.queued_bytes <= lanes * config.queue_limit_bytes
        departures += shaper.departures(now)
    departures += shaper.departures(now + 100)
    stats = shaper.stats
    assert stats.offered_packets == len(traffic)
    assert stats.delivered_packets + stats.drops["queue"] == len(traffic)  # nothing left
    lanes = (
        [departures]
        if mode == "shared"
        else [[d for d in departures if d.sender == s] for s in "abc"]
    )
    window = 0.1
    for lane in lanes:
        # A window holding the most fully-sent packets starts at some packet's first frame.
        for opening in {d.start_time for d in lane}:
            sent = sum(
                on_air_size(d.size_bytes)
                for d in lane
                if d.start_time >= opening and d.departure_time <= opening + window
            )
            assert sent <= config.rate_bytes_per_s * window + config.depth_bytes + 1e-6


def test_auto_budget_examples():
    # 7.2 Mbit/s over 24 vehicles at 10 Hz at 90 %: 3375 bytes on air per packet, which is
    # two full frames (2900) and 475 bytes for a third: 2800 + 425 payload.
    assert auto_budget(7.2e6, 10, 24, 1400, 50) == 3225
    assert on_air_size(3225) == 3375
    # A share of two full frames (2900 bytes), or up to one header more, fits 2800 bytes; a
    # third frame is worth its header only once it can carry a payload byte.
    for share, budget in [(2900, 2800), (2950, 2800), (2951, 2801)]:
        assert auto_budget(share * 8 * 10, 10, 1, 1400, 50, utilisation=1.0) == budget
    with pytest.raises(ValueError):
        auto_budget(8 * 10, 10, 1, 1400, 50)  # 9 bytes per packet cannot hold a header


@settings(max_examples=300, deadline=None)
@given(
    rate_bps=st.floats(min_value=1e5, max_value=1e9),
    hz=st.sampled_from([1, 2, 5, 10, 12.5, 20, 30]),
    vehicles=st.integers(min_value=1, max_value=64),
    mtu=st.integers(min_value=100, max_value=9000),
    overhead=st.integers(min_value=0, max_value=200),
    utilisation=st.floats(min_value=0.05, max_value=1.0),
)
def test_auto_budget_never_exceeds_the_rate_and_is_the_largest(
    rate_bps, hz, vehicles, mtu, overhead, utilisation
):
    cap = Fraction(utilisation) * Fraction(rate_bps) / 8
    try:
        budget = auto_budget(rate_bps, hz, vehicles, mtu, overhead, utilisation)
    except ValueError:
        assert cap / (Fraction(hz) * vehicles) < overhead
        return

    def load(payload: int) -> Fraction:
        return vehicles * Fraction(hz) * on_air_size(payload, mtu, overhead)

    assert load(budget) <= cap
    assert load(budget + 1) > cap
