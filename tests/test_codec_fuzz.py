"""Untrusted input: whatever the bytes, decode() returns a sane Packet or raises DecodeError.

Random bit flips almost always stop at the CRC, so the body parser is also attacked with the
CRC recomputed after mutating, and with hand-crafted msgpack bodies under a valid CRC.
"""

from __future__ import annotations

import struct
import zlib

import msgpack
import numpy as np
import pytest
from helpers import deterministic
from hypothesis import given
from hypothesis import strategies as st

from codec import DecodeError, Packet, decode, encode, fit_pca_codebook, fit_pq_codebook
from nope.graph import ObservationGraph
from nope.odometry import Odometry

FUZZ = deterministic(max_examples=1000)
HEADER = struct.Struct("<4sBHIIQBHHHI")


def small_graph(seed: int, n: int, d: int) -> ObservationGraph:
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, d))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    return ObservationGraph(
        rng.uniform(-50, 50, (n, 3)), features, rng.integers(0, 9, n), rng.uniform(0, 1, n)
    )


CODEBOOK = fit_pca_codebook(small_graph(0, 64, 12).features, 4, 3, "int8")
# 6 sub-vectors of 2 dims with 40 centroids each: codes 40..255 are invalid, so that a
# mutated code byte can land out of range
PQ = fit_pq_codebook(small_graph(1, 64, 12).features, 6, 4, iterations=3, centroids=40)
CODEBOOKS = {3: CODEBOOK, 4: PQ}
ODOMETRY_COVARIANCE = np.array([[2.0, 0.3, 0.01], [0.3, 1.0, -0.02], [0.01, -0.02, 0.001]])
ODOMETRY = Odometry(7, 19, np.array([812.5, -40.25, 2.5]), ODOMETRY_COVARIANCE)


def _valid_packets() -> list[bytes]:
    packets = []
    for i, quantizer in enumerate(["float32", "float16", "int8", "int4", "sign", "pca", "pq"]):
        graph = small_graph(i, n=1 + 2 * i, d=12)
        packets.append(encode(graph, quantizer=quantizer, codebook=[CODEBOOK, PQ]))
    graph = small_graph(9, n=10, d=12)
    packets.append(encode(graph, quantizer="int8", send_edges=True))
    packets.append(encode(graph, quantizer="sign", budget=300, send_edges=True))  # dropped
    packets.append(encode(ObservationGraph.empty(12)))
    # with the sender's odometry: whole, dropped with edges, empty, and under PQ
    packets.append(encode(graph, quantizer="int8", odometry=ODOMETRY))
    packets.append(encode(graph, budget=350, send_edges=True, odometry=ODOMETRY))
    packets.append(encode(ObservationGraph.empty(12), odometry=ODOMETRY))
    packets.append(encode(graph, quantizer="pq", codebook=PQ, odometry=ODOMETRY))
    return packets


def _pq_packets() -> list[bytes]:
    packets = []
    for i, (n, budget, edges) in enumerate([(1, None, False), (9, None, True), (20, 320, False)]):
        graph = small_graph(20 + i, n=n, d=12)
        packets.append(encode(graph, budget, quantizer="pq", codebook=PQ, send_edges=edges))
    packets.append(encode(ObservationGraph.empty(12), quantizer="pq", codebook=PQ))
    return packets


PQ_PACKETS = _pq_packets()
PACKETS = _valid_packets() + PQ_PACKETS


def seal(without_crc: bytes) -> bytes:
    """Append the CRC the decoder expects."""
    return without_crc + struct.pack("<I", zlib.crc32(without_crc))


def reseal(packet: bytes, body: bytes | None = None, **header) -> bytes:
    """Packet with header fields and/or body replaced; body_length and CRC made consistent."""
    fields = dict(
        zip(
            [
                "magic",
                "version",
                "flags",
                "sender",
                "seq",
                "stamp",
                "qid",
                "cb",
                "n",
                "d",
                "length",
            ],
            HEADER.unpack_from(packet),
        )
    )
    body = packet[HEADER.size : -4] if body is None else body
    fields.update(length=len(body), **header)
    return seal(HEADER.pack(*fields.values()) + body)


def check(data: bytes) -> Packet | None:
    """Decode; a DecodeError is fine, any other exception fails the test; sanity-check results."""
    try:
        packet = decode(data, codebooks=CODEBOOKS)
    except DecodeError:
        return None
    graph = packet.graph
    n = graph.num_nodes
    assert graph.positions.shape == (n, 3) and np.isfinite(graph.positions).all()
    assert graph.features.ndim == 2 and len(graph.features) == n
    assert np.isfinite(graph.features).all()
    assert ((graph.confidences >= 0) & (graph.confidences <= 1)).all()
    assert packet.node_index.shape == (n,) and packet.original_num_nodes >= n
    assert (packet.node_index < packet.original_num_nodes).all()
    edges = graph.edges
    assert edges.shape[1] == 2 and (len(edges) == 0 or edges.max() < n)
    odometry = packet.odometry
    if odometry is not None:
        assert 0 <= odometry.reference_step <= odometry.step < 2**32
        assert np.isfinite(odometry.pose).all() and np.isfinite(odometry.covariance).all()
        covariance = odometry.covariance
        assert (covariance == covariance.T).all() and (np.diag(covariance) >= 0).all()
        sigma = np.sqrt(np.diag(covariance))
        correlation = covariance / np.outer(*[np.where(sigma > 0, sigma, 1)] * 2)
        np.fill_diagonal(correlation, 1)
        assert np.linalg.eigvalsh(correlation).min() > -2e-6
    return packet


def test_valid_packets_decode() -> None:
    for data in PACKETS:
        assert check(data) is not None


@FUZZ
@given(
    st.one_of(
        st.binary(max_size=300),
        st.binary(max_size=300).map(lambda tail: b"NOPG\x01" + tail),
        st.tuples(st.binary(min_size=29, max_size=29), st.binary(max_size=300)).map(
            lambda parts: reseal(b"NOPG\x01" + parts[0] + b"\0" * 4, body=parts[1])
        ),
    )
)
def test_arbitrary_bytes_only_raise_decode_error(data: bytes) -> None:
    check(data)


@FUZZ
@given(
    packet=st.sampled_from(PACKETS),
    position=st.integers(0, 10**6),
    bit=st.integers(0, 7),
    cut=st.booleans(),
)
def test_truncations_and_bit_flips_are_rejected(packet, position, bit, cut) -> None:
    position %= len(packet)
    if cut:
        mutated = packet[:position]
    else:
        mutated = bytearray(packet)
        mutated[position] ^= 1 << bit
    with pytest.raises(DecodeError):  # CRC32 catches every single-bit error
        decode(bytes(mutated), codebooks=CODEBOOKS)


MUTATION = st.tuples(
    st.sampled_from(["flip", "set", "insert", "delete"]), st.integers(0, 10**6), st.integers(0, 255)
)


@FUZZ
@given(
    packet=st.sampled_from(PACKETS),
    mutations=st.lists(MUTATION, min_size=1, max_size=4),
    fix_length=st.booleans(),
)
def test_body_mutations_behind_a_valid_crc(packet, mutations, fix_length) -> None:
    """Mutate header fields (after magic and version) and body, then recompute the CRC."""
    data = bytearray(packet[:-4])
    for kind, position, value in mutations:
        position = 5 + position % (len(data) - 5)
        if kind == "flip":
            data[position] ^= 1 << (value % 8)
        elif kind == "set":
            data[position] = value
        elif kind == "insert":
            data.insert(position, value)
        elif len(data) > HEADER.size:
            del data[position]
    if fix_length:
        struct.pack_into("<I", data, 30, len(data) - HEADER.size)
    check(seal(bytes(data)))


@FUZZ
@given(
    packet=st.sampled_from(PQ_PACKETS),
    mutations=st.lists(MUTATION, min_size=1, max_size=4),
    fix_length=st.booleans(),
    header=st.sampled_from([{}, {}, {"qid": 6}, {"qid": 3}, {"cb": 3}, {"cb": 5}, {"d": 24}]),
)
def test_pq_packet_mutations_behind_a_valid_crc(packet, mutations, fix_length, header) -> None:
    """PQ packets: code bytes, shapes, the fingerprint, the codebook id and the quantizer id
    mutated, CRC fixed; decode returns a sane Packet or raises DecodeError, nothing else."""
    data = bytearray(reseal(packet, **header)[:-4])
    for kind, position, value in mutations:
        position = HEADER.size + position % max(1, len(data) - HEADER.size)
        if kind == "flip":
            data[position % len(data)] ^= 1 << (value % 8)
        elif kind == "set":
            data[position % len(data)] = value
        elif kind == "insert":
            data.insert(position, value)
        elif len(data) > HEADER.size:
            del data[position % len(data)]
    if fix_length:
        struct.pack_into("<I", data, 30, len(data) - HEADER.size)
    data = seal(bytes(data))
    packet = check(data)
    if packet is not None and packet.quantizer == "pq":  # the features are the codes' centroids
        feat = msgpack.unpackb(data[HEADER.size : -4])["feat"]
        codes = np.frombuffer(feat["data"], np.uint8).reshape(feat["shape"])
        expected = normalize(PQ.reconstruct(codes))
        np.testing.assert_allclose(packet.graph.features, expected, rtol=1e-6, atol=1e-7)


def normalize(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-30)


# --- hand-crafted bodies under a valid CRC -------------------------------------------------


def array(dtype: str, shape: list, data: bytes | None = None) -> dict:
    size = np.dtype(dtype).itemsize * int(np.prod(shape)) if data is None else None
    return {"dtype": dtype, "shape": shape, "data": b"\0" * size if data is None else data}


def good_body(n: int = 2, d: int = 4) -> dict:
    """A valid int8 body for n nodes of width d (scales of 1)."""
    return {
        "pos": array("<i2", [n, 3]),
        "cls": array("|u1", [n]),
        "conf": array("|u1", [n]),
        "feat": array("|i1", [n, d], np.ones(n * d, np.int8).tobytes()),
        "scale": array("<f4", [n], np.ones(n, "<f4").tobytes()),
    }


def crafted(body: object, raw: bytes | None = None, **header) -> bytes:
    fields = {
        "magic": b"NOPG",
        "version": 1,
        "flags": 0,
        "sender": 0,
        "seq": 0,
        "stamp": 0,
        "qid": 3,
        "cb": 0,
        "n": 2,
        "d": 4,
    }
    fields.update(header)
    body_bytes = msgpack.packb(body, use_bin_type=True) if raw is None else raw
    return seal(HEADER.pack(*fields.values(), len(body_bytes)) + body_bytes)


def edited(**changes) -> dict:
    body = good_body()
    for key, value in changes.items():
        if value is None:
            body.pop(key)
        else:
            body[key] = value
    return body


def field(key: str, **changes) -> dict:
    body = good_body()
    body[key] = {**body[key], **changes}
    return body


NAN = np.array([np.nan, 1, 1, 1] * 2, "<f4").tobytes()


def pq_body(n: int = 2, codes: bytes | None = None, cb: int = PQ.fingerprint, **changes) -> dict:
    """A valid PQ body for codebook PQ (id 4, D = 12, m = 6), with entries replaced."""
    body = {
        "pos": array("<i2", [n, 3]),
        "cls": array("|u1", [n]),
        "conf": array("|u1", [n]),
        "feat": array("|u1", [n, 6], codes),
        "cb": cb,
    }
    body.update(changes)
    return {key: value for key, value in body.items() if value is not None}


def pq_packet(body: dict, **header) -> bytes:
    return crafted(body, **{"qid": 7, "cb": 4, "d": 12, **header})


def odometry_record(reference_step: int = 2, step: int = 5, pose=(1.0, 2.0, 0.5), **cov):
    """An "odo" value (docs/wire-format.md 4.3): a diagonal covariance unless changed."""
    upper = {"xx": 0.04, "xy": 0.0, "xt": 0.0, "yy": 0.01, "yt": 0.0, "tt": 1e-4, **cov}
    return struct.pack("<II9f", reference_step, step, *pose, *upper.values())


def with_odometry(record: object = None, flags: int = 4) -> bytes:
    body = {**good_body(), "odo": odometry_record() if record is None else record}
    return crafted(body, flags=flags)


INF = float("inf")


CASES = {
    "good": (crafted(good_body()), None),
    "not a map": (crafted([1, 2, 3]), "body must be a map"),
    "missing key": (crafted(edited(scale=None)), "body keys"),
    "extra key": (crafted(edited(junk=1)), "body keys"),
    "bytes key": (crafted({**good_body(), b"pos": 1}), "body keys"),
    "int key": (crafted(b"", raw=b"\x81\x01\x02"), "malformed msgpack"),
    "array not a map": (crafted(edited(pos=[1, 2])), "'pos' must be a map"),
    "unknown dtype": (crafted(field("pos", dtype="<f8")), "bad dtype"),
    "object dtype": (crafted(field("pos", dtype="|O")), "bad dtype"),
    "dtype not str": (crafted(field("pos", dtype=5)), "bad dtype"),
    "shape of strings": (crafted(field("pos", shape=["2", "3"])), "shape must be a list"),
    "shape of bools": (crafted(field("cls", shape=[True])), "shape must be a list"),
    "shape negative": (crafted(field("cls", shape=[-2])), "does not match header"),
    "huge shape": (crafted(field("pos", shape=[2**40, 3])), "does not match header"),
    "huge uint64 shape": (crafted(field("cls", shape=[2**64 - 1])), "does not match header"),
    "shape vs header": (crafted(good_body(n=3)), "does not match header"),
    "data too short": (crafted(field("pos", data=b"\0" * 11)), "data bytes"),
    "data as str": (crafted(field("pos", data="x" * 12)), "data must be binary"),
    "nan scale": (
        crafted(field("scale", data=np.array([np.nan, 1], "<f4").tobytes())),
        "scales must be finite",
    ),
    "negative scale": (
        crafted(field("scale", data=np.array([-1, 1], "<f4").tobytes())),
        "scales must be finite",
    ),
    "overflowing scale": (
        crafted(
            {
                **good_body(),
                "feat": array("|i1", [2, 4], b"\x7f" * 8),
                "scale": array("<f4", [2], np.array([3e38, 1], "<f4").tobytes()),
            }
        ),
        "overflow",
    ),
    "nan float32 features": (
        crafted({**edited(scale=None), "feat": array("<f4", [2, 4], NAN)}, qid=1),
        "NaN or inf",
    ),
    "unknown quantizer": (crafted(good_body(), qid=0), "unknown quantizer"),
    "unknown quantizer 200": (crafted(good_body(), qid=200), "unknown quantizer"),
    "codebook id on int8": (crafted(good_body(), cb=3), "codebook id 3"),
    "unknown codebook": (crafted(good_body(), qid=6, cb=77), "unknown codebook 77"),
    "codebook dim": (crafted(good_body(), qid=6, cb=3, d=5), "has D=12"),
    "unknown flags": (crafted(good_body(), flags=0x0100), "unknown flag bits"),
    "bad magic": (crafted(good_body(), magic=b"NOPE"), "bad magic"),
    "version 2": (crafted(good_body(), version=2), "unknown version"),
    "zero dim": (crafted(good_body(), d=0), "feature dim"),
    "too many nodes": (crafted(good_body(), n=5000), "max_nodes"),
    "ext type": (crafted(edited(pos=msgpack.ExtType(1, b"abc"))), "malformed msgpack"),
    "empty ext": (crafted(edited(pos=msgpack.ExtType(5, b""))), "malformed msgpack"),
    "timestamp ext": (crafted(b"", raw=b"\x81\xa3pos\xd6\xff\0\0\0\0"), "malformed msgpack"),
    "deep nesting": (crafted(b"", raw=b"\x91" * 100000 + b"\xc0"), "malformed msgpack"),
    "duplicate key": (crafted(b"", raw=b"\x82\xa3pos\x01\xa3pos\x02"), "malformed msgpack"),
    "invalid utf8": (crafted(b"", raw=b"\x81\xa2\xff\xfe\x01"), "malformed msgpack"),
    "huge bin claim": (crafted(b"", raw=b"\x81\xa3pos\xc6\xff\xff\xff\xff"), "malformed msgpack"),
    "trailing data": (crafted(b"", raw=msgpack.packb(good_body()) + b"\xc0"), "malformed msgpack"),
    "reserved byte": (crafted(b"", raw=b"\xc1"), "malformed msgpack"),
    "edges out of range": (
        crafted({**good_body(), "edges": array("<u2", [1, 2], b"\0\0\5\0")}, flags=1),
        "edge indices",
    ),
    "edges i == j": (
        crafted({**good_body(), "edges": array("<u2", [1, 2], b"\1\0\1\0")}, flags=1),
        "edge indices",
    ),
    "edges unsorted": (
        crafted(
            {
                **good_body(n=3),
                "edges": array("<u2", [2, 2], np.array([[1, 2], [0, 1]], "<u2").tobytes()),
            },
            flags=1,
            n=3,
        ),
        "sorted and unique",
    ),
    "too many edges": (
        crafted({**good_body(), "edges": array("<u2", [5, 2])}, flags=1),
        "more than",
    ),
    "edges shape": (crafted({**good_body(), "edges": array("<u2", [3])}, flags=1), "[E, 2]"),
    "idx not increasing": (
        crafted({**good_body(), "idx": array("<u2", [2], b"\3\0\1\0"), "n0": 5}, flags=2),
        "'idx'",
    ),
    "idx beyond n0": (
        crafted({**good_body(), "idx": array("<u2", [2], b"\1\0\7\0"), "n0": 5}, flags=2),
        "'idx'",
    ),
    "n0 too small": (
        crafted({**good_body(), "idx": array("<u2", [2], b"\0\0\1\0"), "n0": 2}, flags=2),
        "'n0'",
    ),
    "n0 bool": (
        crafted({**good_body(), "idx": array("<u2", [2], b"\0\0\1\0"), "n0": True}, flags=2),
        "'n0'",
    ),
    "cb fingerprint": (
        crafted(
            {
                "pos": array("<i2", [1, 3]),
                "cls": array("|u1", [1]),
                "conf": array("|u1", [1]),
                "feat": array("|i1", [1, 4]),
                "scale": array("<f4", [1]),
                "cb": 1,
            },
            qid=6,
            cb=3,
            n=1,
            d=12,
        ),
        "fingerprint mismatch",
    ),
    "pq good": (pq_packet(pq_body()), None),
    "pq unknown codebook": (pq_packet(pq_body(), cb=77), "unknown codebook 77"),
    "pq no codebook id": (pq_packet(pq_body(), cb=0), "unknown codebook 0"),
    "pq names a pca codebook": (pq_packet(pq_body(), cb=3), "is a pca codebook, packet says pq"),
    "pca names a pq codebook": (crafted(good_body(), qid=6, cb=4, d=12), "is a pq codebook"),
    "pq codebook dim": (pq_packet(pq_body(), d=13), "has D=12"),
    "pq fingerprint": (pq_packet(pq_body(cb=PQ.fingerprint ^ 1)), "fingerprint mismatch"),
    "pq cb missing": (pq_packet(pq_body(cb=None)), "body keys"),
    "pq cb negative": (pq_packet(pq_body(cb=-1)), "'cb'"),
    "pq cb as str": (pq_packet(pq_body(cb="x")), "'cb'"),
    "pq extra scale": (pq_packet(pq_body(scale=array("<f4", [2]))), "body keys"),
    "pq code out of range": (pq_packet(pq_body(codes=bytes([0] * 11 + [40]))), "out of range"),
    "pq code 255": (pq_packet(pq_body(codes=bytes([255] * 12))), "out of range"),
    "pq feat int8": (pq_packet(pq_body(feat=array("|i1", [2, 6]))), "bad dtype"),
    "pq feat shape": (pq_packet(pq_body(feat=array("|u1", [2, 12]))), "does not match header"),
    "pq feat short": (pq_packet(pq_body(feat=array("|u1", [2, 6], b"\0" * 11))), "data bytes"),
    "pq empty": (pq_packet(pq_body(n=0), n=0), None),
    "odo good": (with_odometry(), None),
    "odo with edges and dropped": (
        crafted(
            {
                **good_body(),
                "idx": array("<u2", [2], b"\0\0\3\0"),
                "n0": 5,
                "edges": array("<u2", [1, 2], b"\0\0\1\0"),
                "odo": odometry_record(),
            },
            flags=7,
        ),
        None,
    ),
    "odo zero covariance": (with_odometry(odometry_record(xx=0, yy=0, tt=0)), None),
    "odo correlation 1": (with_odometry(odometry_record(xx=1, yy=1, xy=1)), None),
    "odo correlation 1 + 2^-22": (with_odometry(odometry_record(xx=1, yy=1, xy=1 + 2**-22)), None),
    "odo subnormal variance": (with_odometry(odometry_record(xx=1e-45)), None),
    "odo equal steps": (with_odometry(odometry_record(9, 9)), None),
    "odo flag without key": (crafted(good_body(), flags=4), "body keys"),
    "odo key without flag": (with_odometry(flags=0), "body keys"),
    "odo key with another flag": (with_odometry(flags=1), "body keys"),
    "odo as long str": (with_odometry("x" * 44), "max_str_len"),
    "odo as str": (with_odometry("x" * 20), "must be binary"),
    "odo as int": (with_odometry(5), "must be binary"),
    "odo as array map": (with_odometry(array("<f4", [11])), "must be binary"),
    "odo short": (with_odometry(odometry_record()[:43]), "has 43 bytes"),
    "odo long": (with_odometry(odometry_record() + b"\0"), "has 45 bytes"),
    "odo empty": (with_odometry(b""), "has 0 bytes"),
    "odo reference after step": (with_odometry(odometry_record(6, 5)), "after its step"),
    "odo nan pose": (with_odometry(odometry_record(pose=(np.nan, 0, 0))), "NaN or inf"),
    "odo inf yaw": (with_odometry(odometry_record(pose=(0, 0, INF))), "NaN or inf"),
    "odo inf covariance": (with_odometry(odometry_record(xy=INF)), "NaN or inf"),
    "odo nan variance": (with_odometry(odometry_record(tt=np.nan)), "NaN or inf"),
    "odo negative variance": (with_odometry(odometry_record(yy=-1e-30)), "negative variance"),
    "odo zero variance, covariance": (
        with_odometry(odometry_record(xx=0, xt=1e-9)),
        "zero variance with a non-zero covariance",
    ),
    "odo correlation 1 + 2^-19": (
        with_odometry(odometry_record(xx=1, yy=1, xy=1 + 2**-19)),
        "not positive semi-definite",
    ),
    "odo correlation -1.5": (
        with_odometry(odometry_record(xx=4, yy=9, xy=-9)),
        "not positive semi-definite",
    ),
    "odo indefinite with valid pairs": (
        with_odometry(odometry_record(xx=1, yy=1, tt=1, xy=0.9, xt=0.9, yt=-0.9)),
        "not positive semi-definite",
    ),
    "odo huge correlation over tiny variances": (
        with_odometry(odometry_record(xx=1e-45, yy=1e-45, xy=3e38)),
        "not positive semi-definite",
    ),
    "truncated header": (b"NOPG\x01\x00", "truncated"),
    "length beyond data": (crafted(good_body())[:-1], "truncated"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_crafted_bodies(name: str) -> None:
    data, message = CASES[name]
    if message is None:
        assert check(data) is not None
        return
    with pytest.raises(DecodeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        decode(data, codebooks=CODEBOOKS)


def test_wrong_input_types_raise_decode_error() -> None:
    for value in (None, "NOPG", 5, [1, 2]):
        with pytest.raises(DecodeError):
            decode(value)
    assert decode(bytearray(PACKETS[2]), codebooks=CODEBOOKS).graph.num_nodes == 5
    assert decode(memoryview(PACKETS[2]), codebooks=CODEBOOKS).graph.num_nodes == 5
