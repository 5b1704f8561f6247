"""The wire format as documented: an independent decoder, header offsets, size arithmetic."""

from __future__ import annotations

import struct
import zlib

import msgpack
import numpy as np
import pytest
from helpers import deterministic
from hypothesis import given
from hypothesis import strategies as st

from codec import QUANTIZERS, decode, encode, encoded_size, fit_pca_codebook, fit_pq_codebook
from nope.graph import ObservationGraph

# --- a decoder written from docs/wire-format.md alone (no codec import) ---------------------

DOC_HEADER = "<4sBHIIQBHHHI"  # the header table of the page
DOC_QUANTIZERS = {1: "float32", 2: "float16", 3: "int8", 4: "int4", 5: "sign", 6: "pca", 7: "pq"}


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
