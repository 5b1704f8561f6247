"""The wire format as documented: an independent decoder, header offsets, size arithmetic."""

from __future__ import annotations

import hashlib
import struct
import zlib

import msgpack
import numpy as np
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.asymmetric.utils import encode_dss_signature
from helpers import deterministic
from hypothesis import given
from hypothesis import strategies as st

from codec import (
    QUANTIZERS,
    DecodeError,
    decode,
    encode,
    encoded_size,
    fit_pca_codebook,
    fit_pq_codebook,
)
from codec.envelope import Signer
from nope.graph import ObservationGraph
from nope.odometry import Odometry
from nope.sensor_noise import SensorNoise
from v2x.identity import issue

# --- a decoder written from docs/wire-format.md alone (no codec import) ---------------------

DOC_HEADER = "<4sBHIIQBHHHI"  # the header table of the page
DOC_QUANTIZERS = {1: "float32", 2: "float16", 3: "int8", 4: "int4", 5: "sign", 6: "pca", 7: "pq"}
DOC_ODOMETRY = "<II9f"  # section 4.3: reference_step, step, x, y, yaw, covariance upper triangle
DOC_ODOMETRY_FLAG = 0x0004
DOC_NOISE = "<ee"  # section 4.4: depth_rel_sigma, bearing_sigma_deg
DOC_NOISE_FLAG = 0x0008
DOC_CORRELATION_TOLERANCE = 2.0**-20


def doc_odometry(record: bytes) -> dict:
    """The odometry record of section 4.3, read and judged by the page's rule, with the
    eigenvalue reading of check 7 (the codec uses Sylvester's criterion instead)."""
    assert type(record) is bytes and len(record) == 44
    reference_step, step, x, y, yaw, xx, xy, xt, yy, yt, tt = struct.unpack(DOC_ODOMETRY, record)
    covariance = np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])
    return {
        "reference_step": reference_step,
        "step": step,
        "pose": np.array([x, y, yaw]),
        "covariance": covariance,
        "valid": reference_step <= step and doc_covariance_valid(covariance),
    }


def doc_covariance_valid(covariance: np.ndarray) -> bool:
    """Checks 4 to 7 of section 4.3 on a symmetric [3 x 3]."""
    if not np.isfinite(covariance).all():
        return False
    variances = np.diag(covariance)
    if (variances < 0).any():
        return False
    zero = variances == 0
    off_diagonal = covariance - np.diag(variances)
    if (off_diagonal[zero] != 0).any():
        return False
    sigma = np.where(zero, 1.0, np.sqrt(np.where(zero, 1.0, variances)))
    correlation = covariance / np.outer(sigma, sigma)
    np.fill_diagonal(correlation, 1.0)
    return bool(np.linalg.eigvalsh(correlation).min() > -DOC_CORRELATION_TOLERANCE)


def doc_decode(data: bytes, codebooks: dict | None = None) -> dict:
    """Positions, class ids, confidences, features and node indices, per the page."""
    fields = struct.unpack_from(DOC_HEADER, data, 0)
    magic, version, flags, sender, seq, stamp, qid, cbid, n, d, body_len = fields
    assert magic == b"NOPG" and version == 1
    assert len(data) == 34 + body_len + 4
    assert zlib.crc32(data[: 34 + body_len]) == struct.unpack_from("<I", data, 34 + body_len)[0]
    body = msgpack.unpackb(data[34 : 34 + body_len], raw=False)

    def array(key: str) -> np.ndarray:
        entry = body[key]
        return np.frombuffer(entry["data"], dtype=np.dtype(entry["dtype"])).reshape(entry["shape"])

    def scalar_dequantize(name: str, width: int) -> np.ndarray:
        codes = array("feat")
        if name in ("float32", "float16"):
            return codes.astype(np.float64)
        if name == "int8":
            return codes.astype(np.float64) * array("scale")[:, None]
        if name == "int4":
            nibbles = np.stack([codes & 0x0F, codes >> 4], axis=2).reshape(len(codes), -1)
            return (nibbles[:, :width].astype(np.float64) - 8) * array("scale")[:, None]
        if name == "sign":
            bits = np.unpackbits(codes, axis=1, bitorder="little")[:, :width]
            return (2.0 * bits - 1.0) / np.sqrt(width)
        raise AssertionError(name)

    quantizer = DOC_QUANTIZERS[qid]
    if quantizer == "pca":
        mean, basis, inner = codebooks[cbid]
        features = mean + scalar_dequantize(inner, len(basis)) @ basis
    elif quantizer == "pq":
        centroids = codebooks[cbid]  # [m x K x D/m]
        codes = array("feat")  # [N x m] uint8
        assert codes.shape == (n, len(centroids)) and "scale" not in body
        parts = [centroids[j][codes[:, j]] for j in range(len(centroids))]  # each [N x D/m]
        features = np.concatenate(parts, axis=1).reshape(n, d).astype(np.float64)
    else:
        features = scalar_dequantize(quantizer, d)
    if quantizer not in ("float32", "sign"):
        norms = np.linalg.norm(features, axis=1, keepdims=True)
        features = features / np.where(norms > 0, norms, 1)
    dropped = bool(flags & 0x0002)
    assert ("odo" in body) == bool(flags & DOC_ODOMETRY_FLAG)
    assert ("noise" in body) == bool(flags & DOC_NOISE_FLAG)
    return {
        "sender": sender,
        "seq": seq,
        "timestamp": stamp,
        "positions": array("pos").astype(np.float64) / 100.0,
        "class_ids": array("cls").astype(np.int64),
        "confidences": array("conf") / 255.0,
        "features": features,
        "node_index": array("idx") if dropped else np.arange(n),
        "original": body["n0"] if dropped else n,
        "edges": array("edges") if flags & 0x0001 else None,
        "odometry": doc_odometry(body["odo"]) if flags & DOC_ODOMETRY_FLAG else None,
        "noise": struct.unpack(DOC_NOISE, body["noise"]) if flags & DOC_NOISE_FLAG else None,
        "keys": list(body),
    }


def graph_for_test(seed: int, n: int = 30, d: int = 384) -> ObservationGraph:
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, d))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    positions = np.column_stack([rng.uniform(-80, 80, (n, 2)), rng.uniform(-1, 3, n)])
    return ObservationGraph(positions, features, rng.integers(0, 300, n), rng.uniform(0, 1, n))


@pytest.mark.parametrize("quantizer", ["float32", "float16", "int8", "int4", "sign", "pca", "pq"])
def test_independent_decoder_reads_codec_packets(quantizer: str) -> None:
    graph = graph_for_test(1, d=48)
    training = graph_for_test(2, n=300, d=48).features
    codebook = fit_pca_codebook(training, 12, 9, "int4")
    pq = fit_pq_codebook(training, 12, 10, iterations=3)
    data = encode(
        graph, quantizer=quantizer, codebook=[codebook, pq], sender_id=5, seq=6, timestamp_ns=7
    )
    ours = doc_decode(data, {9: (codebook.mean, codebook.basis, codebook.inner), 10: pq.centroids})
    theirs = decode(data, codebooks={9: codebook, 10: pq})
    assert (ours["sender"], ours["seq"], ours["timestamp"]) == (5, 6, 7)
    np.testing.assert_allclose(ours["positions"], graph.positions, atol=0.0051)
    np.testing.assert_array_equal(ours["class_ids"], graph.class_ids)  # 0..299: uint16 path
    np.testing.assert_allclose(ours["confidences"], graph.confidences, atol=1 / 510 + 1e-7)
    np.testing.assert_allclose(ours["features"], theirs.graph.features, atol=2e-6)
    if quantizer in ("float32", "float16", "int8"):
        np.testing.assert_allclose(ours["features"], graph.features, atol=0.01)
    np.testing.assert_array_equal(ours["node_index"], np.arange(30))


def test_independent_decoder_reads_dropped_nodes_and_edges() -> None:
    graph = graph_for_test(3)
    data = encode(graph, budget=1500, send_edges=True)
    ours, theirs = doc_decode(data), decode(data)
    assert 0 < len(ours["node_index"]) < 30 and ours["original"] == 30
    np.testing.assert_array_equal(ours["node_index"], theirs.node_index)
    np.testing.assert_allclose(ours["positions"], graph.positions[ours["node_index"]], atol=0.0051)
    np.testing.assert_array_equal(ours["edges"], theirs.graph.edges)


def test_independent_decoder_reads_the_declared_noise() -> None:
    graph = graph_for_test(4)
    graph.noise = SensorNoise(0.1, 0.5)
    data = encode(graph, budget=1200, odometry=odometry_for_test(2))
    ours, theirs = doc_decode(data), decode(data)
    assert struct.unpack_from("<H", data, 5)[0] & DOC_NOISE_FLAG
    assert 0 < len(ours["node_index"]) < 30  # nodes dropped, the record stayed, last
    assert ours["keys"][-2:] == ["odo", "noise"]
    assert ours["noise"] == (np.float16(0.1), np.float16(0.5))
    received = theirs.graph.noise
    assert (received.depth_rel_sigma, received.bearing_sigma_deg) == ours["noise"]
    declared = encode(graph, quantizer="int8")
    assert len(declared) == encoded_size(graph, "int8")
    graph.noise = None
    assert len(declared) - len(encode(graph, quantizer="int8")) == 12  # the page's cost


def test_header_byte_offsets_match_the_page() -> None:
    graph = graph_for_test(4, n=5, d=8)
    graph.class_ids[:] = [1, 2, 3, 4, 255]  # all fit uint8
    data = encode(
        graph,
        quantizer="int8",
        sender_id=0x01020304,
        seq=0x0A0B0C0D,
        timestamp_ns=0x1122334455667788,
    )
    assert data[0:4] == b"NOPG" and data[4] == 1
    assert struct.unpack_from("<H", data, 5)[0] == 0  # flags
    assert struct.unpack_from("<I", data, 7)[0] == 0x01020304
    assert struct.unpack_from("<I", data, 11)[0] == 0x0A0B0C0D
    assert struct.unpack_from("<Q", data, 15)[0] == 0x1122334455667788
    assert data[23] == 3  # int8
    assert struct.unpack_from("<HHHI", data, 24) == (0, 5, 8, len(data) - 38)
    body = msgpack.unpackb(data[34:-4])
    assert list(body) == ["pos", "cls", "conf", "feat", "scale"]  # fixed order: determinism
    assert body["pos"]["dtype"] == "<i2" and body["cls"]["dtype"] == "|u1"


# --- size arithmetic -----------------------------------------------------------------------


@deterministic(max_examples=120)
@given(
    n=st.integers(0, 300),
    d=st.sampled_from([1, 3, 16, 100, 255, 256, 384, 1000]),
    quantizer=st.sampled_from([q for q in QUANTIZERS if q not in ("pca", "pq")]),
    wide=st.booleans(),
    seed=st.integers(0, 1000),
)
def test_size_arithmetic_matches_msgpack(n, d, quantizer, wide, seed) -> None:
    """encoded_size must equal the real length, across msgpack's int/bin size classes."""
    graph = graph_for_test(seed, n=n, d=d)
    if wide and n:
        graph.positions[0, 0] = 400.0  # int32 centimetres
        graph.class_ids[-1] = 1000  # uint16 class ids
    assert len(encode(graph, quantizer=quantizer)) == encoded_size(graph, quantizer)
    budget = encoded_size(graph, quantizer) - 1
    if n and budget >= 200:
        # one byte short: nodes are dropped to fit, or, when even the smallest packet that
        # says nodes were dropped is longer (tiny graphs), a clear error
        try:
            data = encode(graph, quantizer=quantizer, budget=budget)
        except ValueError as error:
            assert "below the minimum packet size" in str(error)
        else:
            assert len(data) <= budget


def test_pq_body_layout_and_fingerprint_match_the_page() -> None:
    graph = graph_for_test(5, n=7, d=12)
    pq = fit_pq_codebook(graph_for_test(6, n=50, d=12).features, 3, 0x0102, centroids=20)
    data = encode(graph, quantizer="pq", codebook=pq)
    assert data[23] == 7 and struct.unpack_from("<H", data, 24)[0] == 0x0102
    body = msgpack.unpackb(data[34:-4])
    assert list(body) == ["pos", "cls", "conf", "feat", "cb"]
    assert (body["feat"]["dtype"], body["feat"]["shape"]) == ("|u1", [7, 3])
    # the fingerprint formula of section 6, from the centroids alone
    crc = zlib.crc32(struct.pack("<H", 0x0102) + b"pq" + struct.pack("<HHH", 3, 20, 4))
    crc = zlib.crc32(pq.centroids.astype("<f4").tobytes(), crc)
    assert body["cb"] == crc == pq.fingerprint


@deterministic(max_examples=60)
@given(n=st.integers(0, 300), m=st.sampled_from([1, 2, 8, 16, 48, 96, 384]), wide=st.booleans())
def test_pq_size_arithmetic_matches_msgpack(n, m, wide) -> None:
    graph = graph_for_test(n + m, n=n, d=384)
    if wide and n:
        graph.positions[0, 0] = 400.0
        graph.class_ids[-1] = 1000
    pq = PQ_BY_M[m]
    assert len(encode(graph, quantizer="pq", codebook=pq)) == encoded_size(graph, "pq", pq)
    budget = encoded_size(graph, "pq", pq) - 1
    if n and budget >= 220:
        assert len(encode(graph, quantizer="pq", codebook=pq, budget=budget)) <= budget


PQ_BY_M = {
    m: fit_pq_codebook(graph_for_test(m, n=40, d=384).features, m, m, iterations=1, centroids=16)
    for m in (1, 2, 8, 16, 48, 96, 384)
}


# --- the odometry record (section 4.3) -----------------------------------------------------


def odometry_for_test(seed: int, reference_step: int = 120, step: int = 181) -> Odometry:
    rng = np.random.default_rng(seed)
    spread = rng.normal(size=(3, 3)) * [[0.5], [0.3], [0.01]]
    pose = np.array([*rng.uniform(-3000, 3000, 2), rng.uniform(-np.pi, np.pi)])
    return Odometry(reference_step, step, pose, spread @ spread.T)


def as_float32(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("quantizer", ["float32", "int8", "sign", "pq"])
@pytest.mark.parametrize("budget", [None, 500])
def test_independent_decoder_reads_the_odometry(quantizer: str, budget: int | None) -> None:
    graph = graph_for_test(7, d=48)
    pq = fit_pq_codebook(graph_for_test(8, n=300, d=48).features, 12, 10, iterations=3)
    odometry = odometry_for_test(9)
    data = encode(graph, budget, quantizer=quantizer, codebook=pq, odometry=odometry)
    assert len(data) <= (budget or len(data))
    assert struct.unpack_from("<H", data, 5)[0] & DOC_ODOMETRY_FLAG
    ours, theirs = doc_decode(data, {10: pq.centroids}), decode(data, codebooks={10: pq})
    if budget is not None:
        assert len(ours["node_index"]) < 30  # dropped nodes, and the odometry stayed
    record = ours["odometry"]
    assert record["valid"]
    assert (record["reference_step"], record["step"]) == (120, 181)
    assert (theirs.odometry.reference_step, theirs.odometry.step) == (120, 181)
    # bit-exact float32 on both readers: the pose and the mean of the mirror entries
    expected_covariance = as_float32((odometry.covariance + odometry.covariance.T) / 2)
    np.testing.assert_array_equal(record["pose"], as_float32(odometry.pose))
    np.testing.assert_array_equal(record["covariance"], expected_covariance)
    np.testing.assert_array_equal(theirs.odometry.pose, record["pose"])
    np.testing.assert_array_equal(theirs.odometry.covariance, record["covariance"])
    np.testing.assert_array_equal(ours["node_index"], theirs.node_index)


def test_odometry_worked_example_matches_the_page() -> None:
    """Section 11's packet, without and with the odometry, byte for byte."""
    graph = ObservationGraph(
        np.array([[12.34, -5, 0.5], [40, 2.25, 1]]),
        np.array([[0.5, 0.5, 0.5, 0.5], [1, 0, 0, 0]], np.float32),
        np.array([3, 7]),
        np.array([0.9, 0.4]),
    )
    header = dict(quantizer="int8", sender_id=7, seq=42, timestamp_ns=1_700_000_000 * 10**9)
    plain = encode(graph, **header)
    assert len(plain) == 227 and plain[-4:] == bytes.fromhex("9f81f0f3")
    assert plain[:34] == bytes.fromhex(
        "4e4f5047 01 0000 07000000 2a000000 00002a36fe9c9717 03 0000 0200 0400 bd000000"
    )
    covariance = [[0.0625, 0.0078125, 0], [0.0078125, 0.015625, 0.001953125]]
    covariance.append([0, 0.001953125, 0.0009765625])
    odometry = Odometry(40, 57, np.array([12.5, -0.75, 0.125]), np.array(covariance))
    data = encode(graph, **header, odometry=odometry)
    assert len(data) == 277 == len(plain) + 50
    assert data[5:7] == b"\x04\x00" and data[30:34] == bytes.fromhex("ef000000")
    assert data[34] == 0x86 and plain[34] == 0x85  # one more map entry
    assert data[35:-54] == plain[35:-4]  # the five entries of the plain packet, unchanged
    assert data[-54:] == bytes.fromhex(
        "a36f646f c42c 28000000 39000000 00004841 000040bf 0000003e"
        "0000803d 0000003c 00000000 0000803c 0000003b 0000803a be7aef16"
    )


def test_body_order_puts_odo_last() -> None:
    data = encode(graph_for_test(10), budget=2000, send_edges=True, odometry=odometry_for_test(1))
    body = msgpack.unpackb(data[34:-4])
    assert list(body) == ["pos", "cls", "conf", "feat", "idx", "n0", "edges", "odo"]
    assert type(body["odo"]) is bytes and len(body["odo"]) == 44


@deterministic(max_examples=80)
@given(
    n=st.integers(0, 300),
    d=st.sampled_from([1, 16, 384]),
    quantizer=st.sampled_from([q for q in QUANTIZERS if q not in ("pca", "pq")]),
    wide=st.booleans(),
    steps=st.sampled_from([(0, 0), (5, 127), (128, 65536), (2**32 - 2, 2**32 - 1)]),
    seed=st.integers(0, 1000),
)
def test_odometry_size_arithmetic_matches_msgpack(n, d, quantizer, wide, steps, seed) -> None:
    """The odometry adds exactly 50 bytes, whatever the steps (a fixed-length record)."""
    graph = graph_for_test(seed, n=n, d=d)
    if wide and n:
        graph.positions[0, 0] = 400.0
        graph.class_ids[-1] = 1000
    odometry = odometry_for_test(seed, *steps)
    data = encode(graph, quantizer=quantizer, odometry=odometry)
    assert len(data) == encoded_size(graph, quantizer, odometry=odometry)
    assert len(data) == encoded_size(graph, quantizer) + 50
    budget = len(data) - 1
    if n and budget >= 250:
        try:
            data = encode(graph, quantizer=quantizer, budget=budget, odometry=odometry)
        except ValueError as error:
            assert "below the minimum packet size" in str(error)
        else:
            assert len(data) <= budget and decode(data).odometry is not None


def _with_record(packet: bytes, record: bytes) -> bytes:
    """The packet with its odometry record (the body's last 44 bytes) replaced, CRC fixed."""
    without_crc = packet[:-48] + record
    return without_crc + struct.pack("<I", zlib.crc32(without_crc))


COVARIANCE_CASES = st.tuples(
    st.lists(st.floats(-12, 12), min_size=3, max_size=3),  # log10 of the standard deviations
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),  # correlations xy, xyaw, yyaw
    st.sampled_from([1.0, 1.0, 1 - 1e-6, 1 + 1e-7, 1 + 1e-6, 1 + 1e-5, 1.01]),  # stretch
    st.sampled_from([0, 0, 0, 1, 2, 4]),  # which variances to zero (a bit mask)
)


@deterministic(max_examples=400)
@given(case=COVARIANCE_CASES)
def test_codec_covariance_rule_is_the_page_rule(case) -> None:
    """decode accepts a covariance exactly when the page's eigenvalue rule does, away from
    float64 rounding of the threshold, on matrices near and beyond the boundary."""
    log_sigma, correlations, stretch, zeroed = case
    sigma = 10.0 ** np.array(log_sigma)
    r_xy, r_xt, r_yt = (np.clip(correlations, -1, 1) * stretch).tolist()
    correlation = np.array([[1, r_xy, r_xt], [r_xy, 1, r_yt], [r_xt, r_yt, 1]])
    for i in range(3):
        if zeroed >> i & 1:
            correlation[i, :] = correlation[:, i] = 0
    covariance = correlation * np.outer(sigma, sigma)
    upper = covariance[np.triu_indices(3)]
    record = struct.pack(DOC_ODOMETRY, 3, 4, 1.0, 2.0, 0.5, *upper)
    carrier = encode(graph_for_test(0, n=3, d=8), odometry=odometry_for_test(0))
    packet = _with_record(carrier, record)
    ours = doc_odometry(record)
    eigen = np.linalg.eigvalsh(correlation.astype(np.float32).astype(np.float64))
    if abs(eigen.min() + DOC_CORRELATION_TOLERANCE) < 1e-12:
        return  # on the threshold within rounding: either answer is allowed
    try:
        decode(packet)
    except DecodeError as error:
        assert not ours["valid"], error
    else:
        assert ours["valid"]


# --- the security envelope of section 13, opened from the page alone ------------------------

DOC_ENVELOPE_PREFIX = "<4sBBQ"  # magic, version, signer_kind, generation_time_ns


def doc_open_envelope(data: bytes, ca_public_key, known: dict) -> dict:
    """Section 13's layout and checks 1, 4 (certificate signature, common name) and 6;
    `known` maps digests to certificates seen before (kind 1)."""
    magic, version, kind, generation_ns = struct.unpack_from(DOC_ENVELOPE_PREFIX, data)
    assert (magic, version) == (b"NOPS", 1)
    at = 14
    if kind == 2:
        (length,) = struct.unpack_from("<H", data, at)
        der = data[at + 2 : at + 2 + length]
        at += 2 + length
        certificate = x509.load_der_x509_certificate(der)
        ca_public_key.verify(
            certificate.signature,
            certificate.tbs_certificate_bytes,
            ec.ECDSA(certificate.signature_hash_algorithm),
        )
        known[hashlib.sha256(der).digest()[-8:]] = certificate
    else:
        assert kind == 1
        certificate = known[data[at : at + 8]]
        at += 8
    (payload_length,) = struct.unpack_from("<I", data, at)
    at += 4
    packet = data[at : at + payload_length]
    signature = data[at + payload_length :]
    assert len(signature) == 64
    r, s = int.from_bytes(signature[:32], "big"), int.from_bytes(signature[32:], "big")
    certificate.public_key().verify(
        encode_dss_signature(r, s), data[: at + payload_length], ec.ECDSA(hashes.SHA256())
    )
    name = certificate.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value
    return {"kind": kind, "generation_ns": generation_ns, "signer": name, "packet": packet}


def test_independent_reader_opens_signed_packets(tmp_path) -> None:
    store = issue(tmp_path / "keys", vehicles=[3], egos=[])
    signer = Signer(store.load_private_key("vehicle-3"), store.certificate_der("vehicle-3"))
    ca_key = store.ca_certificate().public_key()
    known: dict = {}
    t0 = 1_800_000_000 * 10**9
    for k, dt_s in enumerate([0.0, 0.1, 1.0]):
        packet = encode(graph_for_test(k), sender_id=3, seq=k, timestamp_ns=k)
        opened = doc_open_envelope(signer.seal(packet, t0 + round(dt_s * 1e9)), ca_key, known)
        assert opened["packet"] == packet and opened["signer"] == "vehicle-3"
        assert opened["kind"] == (1 if k == 1 else 2)  # the certificate again after 1 s
        assert opened["generation_ns"] == t0 + round(dt_s * 1e9)
        assert doc_decode(opened["packet"])["sender"] == 3
