"""The sender's odometry in a packet: round trip, validation at the sender, budgets."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import deterministic
from hypothesis import given
from hypothesis import strategies as st

from codec import (
    Flag,
    decode,
    encode,
    encoded_size,
    fit_pq_codebook,
    smallest_packet_size,
)
from nope.graph import ObservationGraph
from nope.odometry import Odometry

ODOMETRY_BYTES_PER_PACKET = 50  # key 4 + bin8 header 2 + record 44 (docs/wire-format.md 4.3)


def random_graph(seed: int, n: int = 30, d: int = 384) -> ObservationGraph:
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, d))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    positions = np.column_stack([rng.uniform(-80, 80, (n, 2)), rng.uniform(-1, 3, n)])
    return ObservationGraph(positions, features, rng.integers(0, 20, n), rng.uniform(0, 1, n))


def random_odometry(seed: int, rank: int = 3, reference_step: int = 10, step: int = 75):
    """A pose kilometres from its reference, with a rank-`rank` covariance J J^T."""
    rng = np.random.default_rng(seed)
    jacobian = rng.normal(size=(3, rank)) * np.array([[0.8], [0.4], [0.02]])
    pose = np.array([*rng.uniform(-5000, 5000, 2), rng.uniform(-np.pi, np.pi)])
    return Odometry(reference_step, step, pose, jacobian @ jacobian.T)


def float32_image(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64)


def covariance_sent(covariance: np.ndarray) -> np.ndarray:
    """What section 4.3's sender puts on the wire: float32, with a variance below 2^-126
    and its row sent as 0."""
    negligible = np.abs(np.diag(covariance)) < 2.0**-126
    kept = covariance * np.outer(~negligible, ~negligible)
    return float32_image(kept)


# --- round trip ----------------------------------------------------------------------------


@pytest.mark.parametrize("quantizer", ["float32", "float16", "int8", "int4", "sign"])
def test_odometry_round_trip_is_bit_exact_float32(quantizer: str) -> None:
    graph, odometry = random_graph(1), random_odometry(2)
    packet = decode(encode(graph, quantizer=quantizer, odometry=odometry))
    plain = decode(encode(graph, quantizer=quantizer))
    received = packet.odometry
    assert isinstance(received, Odometry) and packet.flags & Flag.ODOMETRY
    assert (received.reference_step, received.step) == (10, 75)
    assert type(received.reference_step) is int and type(received.step) is int
    assert received.pose.dtype == received.covariance.dtype == np.float64
    np.testing.assert_array_equal(received.pose, float32_image(odometry.pose))
    np.testing.assert_array_equal(received.covariance, float32_image(odometry.covariance))
    np.testing.assert_array_equal(received.covariance, received.covariance.T)
    # the graph is exactly what the same packet without odometry carries
    assert plain.odometry is None and not plain.flags & Flag.ODOMETRY
    np.testing.assert_array_equal(packet.graph.features, plain.graph.features)
    np.testing.assert_array_equal(packet.graph.positions, plain.graph.positions)
    np.testing.assert_array_equal(packet.node_index, plain.node_index)


def test_decoded_odometry_is_independent_of_the_packet() -> None:
    data = encode(random_graph(3, n=4), odometry=random_odometry(4))
    first, second = decode(data).odometry, decode(data).odometry
    first.pose[0] += 1.0
    first.covariance[0, 0] += 1.0
    assert second.pose[0] != first.pose[0] and second.covariance[0, 0] != first.covariance[0, 0]


def test_two_decoded_readings_give_the_motion_between_them() -> None:
    """What a tracker does with it: Odometry.increment on two received readings."""
    earlier = Odometry(5, 20, np.array([10.0, 0.0, np.pi / 2]), np.diag([0.01, 0.02, 1e-4]))
    later = Odometry(5, 30, np.array([10.0, 5.0, np.pi / 2]), np.diag([0.03, 0.05, 2e-4]))
    graph = random_graph(5, n=3)
    a = decode(encode(graph, odometry=earlier, seq=1)).odometry
    b = decode(encode(graph, odometry=later, seq=2)).odometry
    motion, covariance = a.increment(b)
    np.testing.assert_allclose(motion, [5.0, 0.0, 0.0], atol=1e-5)  # float32 yaw: 4e-8 rad
    assert covariance.shape == (3, 3) and np.isfinite(covariance).all()


@pytest.mark.parametrize("rank", [0, 1, 2, 3])
def test_singular_and_zero_covariances_travel(rank: int) -> None:
    """At its reference step an odometry is exact (zero covariance); rank-deficient
    covariances (a J J^T of fewer columns) lose nothing either."""
    for seed in range(50):
        odometry = random_odometry(seed, rank=rank, reference_step=seed, step=seed + rank)
        received = decode(encode(random_graph(seed, n=2, d=8), odometry=odometry)).odometry
        np.testing.assert_array_equal(received.covariance, float32_image(odometry.covariance))


@deterministic(max_examples=300)
@given(
    log_sigma=st.lists(st.floats(-15, 15), min_size=3, max_size=3),
    mixing=st.lists(st.floats(-1, 1), min_size=9, max_size=9),
    rank=st.integers(1, 3),
)
def test_every_valid_float64_covariance_is_sent(log_sigma, mixing, rank) -> None:
    """The float32 rounding of a positive semi-definite covariance always passes the
    decoder's rule, whatever its scales and however close to singular (section 4.3)."""
    factor = np.array(mixing).reshape(3, 3)[:, :rank] * 10.0 ** np.array(log_sigma)[:, None]
    covariance = factor @ factor.T
    odometry = Odometry(0, 1, np.zeros(3), covariance)
    received = decode(encode(random_graph(0, n=1, d=4), odometry=odometry)).odometry
    np.testing.assert_array_equal(received.covariance, covariance_sent(covariance))


# --- validation at the sender --------------------------------------------------------------

GOOD_COVARIANCE = np.diag([0.1, 0.2, 0.003])


def odometry_with(**changes) -> Odometry:
    fields = dict(reference_step=3, step=9, pose=np.array([1.0, 2.0, 0.3]))
    fields["covariance"] = GOOD_COVARIANCE
    fields.update(changes)
    return Odometry(**fields)


INDEFINITE = np.array([[1.0, 0.9, 0.9], [0.9, 1.0, -0.9], [0.9, -0.9, 1.0]])  # pairs valid
REFUSED = {
    "not an Odometry": ((1, 2, np.zeros(3), np.eye(3)), "must be a nope.odometry.Odometry"),
    "reference after step": (odometry_with(reference_step=10), "is after its step"),
    "negative step": (odometry_with(reference_step=-1), "reference_step must be an integer"),
    "step beyond uint32": (odometry_with(step=2**32), "step must be an integer"),
    "float step": (odometry_with(step=9.0), "step must be an integer"),
    "bool step": (odometry_with(step=True), "step must be an integer"),
    "pose shape": (odometry_with(pose=np.zeros(2)), "pose must be \\[3\\]"),
    "covariance shape": (odometry_with(covariance=np.eye(2)), "covariance \\[3 x 3\\]"),
    "nan pose": (odometry_with(pose=np.array([np.nan, 0, 0])), "must be finite"),
    "inf covariance": (odometry_with(covariance=np.diag([np.inf, 1, 1])), "must be finite"),
    "beyond float32": (odometry_with(pose=np.array([1e39, 0, 0])), "beyond the float32 range"),
    "mean beyond float32": (
        odometry_with(covariance=np.diag([1e308, 1e308, 1.0]) * 1.7),
        "beyond the float32 range",
    ),
    "asymmetric": (
        odometry_with(covariance=GOOD_COVARIANCE + np.triu(np.full((3, 3), 0.01), 1)),
        "not symmetric",
    ),
    "negative variance": (odometry_with(covariance=np.diag([0.1, -0.2, 0.1])), "negative"),
    "correlation above 1": (
        odometry_with(covariance=np.array([[1.0, 1.001, 0], [1.001, 1.0, 0], [0, 0, 1.0]])),
        "not positive semi-definite",
    ),
    "indefinite": (odometry_with(covariance=INDEFINITE), "not positive semi-definite"),
    "zero variance, non-zero row": (  # judged as a variance of 2^-126: r_xy = 9e17
        odometry_with(covariance=np.array([[0.0, 0.1, 0], [0.1, 1.0, 0], [0, 0, 1.0]])),
        "not positive semi-definite",
    ),
}


@pytest.mark.parametrize("name", list(REFUSED))
def test_encode_refuses_an_odometry_the_decoder_would_reject(name: str) -> None:
    odometry, message = REFUSED[name]
    graph = random_graph(6, n=3, d=8)
    with pytest.raises(ValueError, match=message):
        encode(graph, odometry=odometry)
    with pytest.raises(ValueError, match=message):
        encoded_size(graph, "int8", odometry=odometry)


def test_negligible_variances_go_as_zero_with_their_row() -> None:
    covariance = np.array([[1e-40, 1e-21, 0.0], [1e-21, 1.0, 0.1], [0.0, 0.1, 0.5]])
    odometry = odometry_with(covariance=covariance)
    received = decode(encode(random_graph(7, n=2, d=8), odometry=odometry))
    expected = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.1], [0.0, 0.1, 0.5]])
    np.testing.assert_array_equal(received.odometry.covariance, float32_image(expected))


def test_steps_span_uint32_and_yaw_is_sent_as_given() -> None:
    odometry = odometry_with(reference_step=0, step=2**32 - 1, pose=np.array([0.0, 0.0, 7.0]))
    received = decode(encode(random_graph(7, n=2, d=8), odometry=odometry)).odometry
    assert (received.reference_step, received.step) == (0, 2**32 - 1)
    assert received.pose[2] == np.float32(7.0)
    same = odometry_with(reference_step=np.int64(4), step=np.uint32(4))
    assert decode(encode(random_graph(7, n=2, d=8), odometry=same)).odometry.step == 4


# --- budgets -------------------------------------------------------------------------------


def test_smallest_packet_with_odometry() -> None:
    for dim in (1, 12, 384):
        smallest = smallest_packet_size(dim, odometry=True)
        assert smallest == smallest_packet_size(dim) + ODOMETRY_BYTES_PER_PACKET
        empty = ObservationGraph.empty(dim)
        assert len(encode(empty, budget=smallest, odometry=odometry_with())) == smallest
        with pytest.raises(ValueError, match=f"below the minimum packet size of {smallest} "):
            encode(empty, budget=smallest - 1, odometry=odometry_with())
    pq = fit_pq_codebook(random_graph(8, n=300, d=48).features, 6, 3, iterations=2)
    assert smallest_packet_size(48, pq, odometry=True) == smallest_packet_size(48, pq) + 50


@pytest.mark.parametrize("n", [0, 1, 2, 5, 13, 30, 70])
def test_budgets_with_odometry_choose_as_without_it_50_bytes_lower(n: int) -> None:
    """Over budgets from below the minimum to above the full packet: the odometry costs a
    fixed 50 bytes in every layout, so a budget B with it keeps exactly the nodes and the
    quantizer that B - 50 keeps without it, never exceeds B, and never loses the odometry;
    where B - 50 is too small without it, B is too small with it."""
    graph, odometry = random_graph(100 + n, n=n), random_odometry(n)
    full = encoded_size(graph, "float32", odometry=odometry)
    budgets = set(np.linspace(150, full + 100, 60).astype(int).tolist())
    minimum = smallest_packet_size(384, odometry=True)
    budgets |= {minimum - 1, minimum, minimum + 1, full - 1, full}
    for budget in sorted(budgets):
        try:
            plain = encode(graph, budget=budget - ODOMETRY_BYTES_PER_PACKET)
        except ValueError as error:
            least = int(str(error).split("minimum packet size of ")[1].split()[0])
            with pytest.raises(ValueError, match=f"minimum packet size of {least + 50} bytes"):
                encode(graph, budget=budget, odometry=odometry)
            continue
        data = encode(graph, budget=budget, odometry=odometry)
        assert len(data) == len(plain) + ODOMETRY_BYTES_PER_PACKET <= budget
        with_odometry, without = decode(data), decode(plain)
        assert with_odometry.odometry is not None
        assert with_odometry.quantizer == without.quantizer
        np.testing.assert_array_equal(with_odometry.node_index, without.node_index)


def test_budgets_with_odometry_and_codebooks_and_edges() -> None:
    pq = fit_pq_codebook(random_graph(9, n=300, d=48).features, 12, 4, iterations=2)
    graph, odometry = random_graph(10, n=40, d=48), random_odometry(11)
    for budget in range(300, 3000, 97):
        kwargs = dict(codebook=pq, send_edges=budget % 2 == 0)
        plain = encode(graph, budget=budget - ODOMETRY_BYTES_PER_PACKET, **kwargs)
        data = encode(graph, budget=budget, odometry=odometry, **kwargs)
        assert len(data) == len(plain) + ODOMETRY_BYTES_PER_PACKET <= budget
        packet = decode(data, codebooks={4: pq})
        assert packet.odometry is not None
        np.testing.assert_array_equal(packet.node_index, decode(plain, {4: pq}).node_index)
