"""decode(): untrusted bytes to a Packet, or DecodeError naming what is wrong.

Every size is checked against the header before anything is allocated: expected shapes come
from the header's node count and feature dim (bounded by max_nodes and max_dim), never from
the body's own claims, and msgpack runs with explicit limits. Whatever the input, the only
exception that leaves decode() is DecodeError (bench/fuzz_codec.py hunts for others).
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import msgpack
import numpy as np

from codec.codebook import CODEBOOKS, AnyCodebook, PQCodebook
from codec.encoder import dequantize_positions
from codec.gravity import unpack_up
from codec.odometry import unpack_odometry
from codec.quantizers import QUANTIZER_NAMES, dequantize, layout, normalize_rows
from codec.sensor_noise import unpack_noise
from codec.wire import (
    CRC,
    CRC_SIZE,
    HEADER,
    HEADER_SIZE,
    ITEMSIZE,
    KNOWN_FLAGS,
    MAGIC,
    VERSION,
    Flag,
)
from nope.graph import ObservationGraph
from nope.odometry import Odometry

# plain ints: IntFlag ops cost ~5 us each
EDGES, DROPPED, ODOMETRY = int(Flag.EDGES), int(Flag.DROPPED), int(Flag.ODOMETRY)
NOISE, GRAVITY = int(Flag.NOISE), int(Flag.GRAVITY)
ARRAY_KEYS = frozenset(("dtype", "shape", "data"))
MAX_BODY_KEYS = 16
CONFIDENCE_TABLE = np.arange(256, dtype=np.float32) / np.float32(255)  # wire byte -> float32
MAX_STR_LEN = 32  # the longest string in a valid body is a 5-character key


class DecodeError(ValueError):
    """The bytes are not a valid packet; the message says why."""


@dataclass
class Packet:
    """A decoded packet: header fields, the graph, and where its nodes came from."""

    version: int
    flags: int  # Flag bits
    sender_id: int
    seq: int
    timestamp_ns: int
    quantizer: str  # one of QUANTIZERS
    codebook_id: int  # 0 unless quantizer is "pca" or "pq"
    graph: ObservationGraph
    node_index: np.ndarray  # [N] int64 index of each node in the sender's graph
    original_num_nodes: int  # node count of the sender's graph before dropping
    odometry: Odometry | None = None  # the sender's odometry (flag ODOMETRY), else None

    @property
    def dropped(self) -> bool:
        """True when the sender dropped nodes to fit its budget."""
        return bool(self.flags & Flag.DROPPED)


def _reject_ext(code: int, data: bytes) -> object:
    raise ValueError(f"msgpack ext type {code} is not allowed")


def _unique_map(pairs: list[tuple[object, object]]) -> dict[object, object]:
    result = dict(pairs)
    if len(result) != len(pairs):
        raise ValueError("duplicate map key")  # two decoders could disagree on which wins
    return result


def _unpack_body(body: bytes) -> dict[str, object]:
    try:
        obj = msgpack.unpackb(
            body,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_bin_len=len(body),
            max_str_len=MAX_STR_LEN,
            max_array_len=4,
            max_map_len=MAX_BODY_KEYS,
            max_ext_len=0,
            ext_hook=_reject_ext,
            object_pairs_hook=_unique_map,
        )
    except Exception as exc:  # msgpack raises a zoo of types (ExtraData, FormatError, ...)
        raise DecodeError(f"malformed msgpack body: {type(exc).__name__}: {exc}") from None
    if not isinstance(obj, dict):
        raise DecodeError(f"body must be a map, got {type(obj).__name__}")
    return obj


def _array(
    body: dict, key: str, dtypes: tuple[str, ...], shape: tuple[int, ...] | None
) -> np.ndarray:
    """body[key] as a read-only array view, after checking dtype, shape and byte length.

    shape=None accepts an [E x 2] shape of any E (edges); its bytes are still checked.
    """
    obj = body[key]
    if type(obj) is not dict or len(obj) != 3 or not ARRAY_KEYS.issuperset(obj):
        raise DecodeError(f"'{key}' must be a map with keys dtype, shape, data")
    dtype, got_shape, data = obj["dtype"], obj["shape"], obj["data"]
    if type(dtype) is not str or dtype not in dtypes:
        raise DecodeError(f"bad dtype {dtype!r} for '{key}' (allowed: {', '.join(dtypes)})")
    if not (isinstance(got_shape, list) and all(type(s) is int for s in got_shape)):
        raise DecodeError(f"'{key}' shape must be a list of integers, got {got_shape!r}")
    got_shape = tuple(got_shape)
    if shape is None:
        if len(got_shape) != 2 or got_shape[1] != 2 or got_shape[0] < 0:
            raise DecodeError(f"'{key}' shape must be [E, 2], got {list(got_shape)}")
    elif got_shape != shape:
        raise DecodeError(f"'{key}' shape {list(got_shape)} does not match header {list(shape)}")
    if type(data) is not bytes:
        raise DecodeError(f"'{key}' data must be binary, got {type(data).__name__}")
    expected = ITEMSIZE[dtype] * math.prod(got_shape)  # Python ints: no overflow
    if len(data) != expected:
        raise DecodeError(f"'{key}' has {len(data)} data bytes, dtype and shape need {expected}")
    return np.ndarray(got_shape, dtype, data)  # a read-only view: frombuffer + reshape in one


def _int(body: dict, key: str, lo: int, hi: int) -> int:
    value = body[key]
    if type(value) is not int or not lo <= value <= hi:
        raise DecodeError(f"'{key}' must be an integer in [{lo}, {hi}], got {value!r}")
    return value


@functools.lru_cache(maxsize=1024)
def _feature_specs(
    scalar: str, n: int, k: int
) -> tuple[tuple[str, tuple[str], tuple[int, ...]], ...]:
    """(key, allowed dtypes, shape) of each array of `layout(scalar, n, k)`."""
    return tuple((key, (dtype,), shape) for key, (dtype, shape) in layout(scalar, n, k).items())


@functools.lru_cache(maxsize=64)
def _expected_keys(quantizer: str, scalar: str | None, flags: int) -> frozenset[str]:
    """The body keys of a packet of `quantizer` whose features travel as scalar quantizer
    `scalar` (PCA's inner one; None for PQ), with header `flags`: no more, no fewer."""
    keys = {"pos", "cls", "conf", *(layout(scalar, 0, 1) if scalar else ("feat",))}
    if quantizer in ("pca", "pq"):
        keys.add("cb")
    if flags & DROPPED:
        keys |= {"idx", "n0"}
    if flags & EDGES:
        keys.add("edges")
    if flags & ODOMETRY:
        keys.add("odo")
    if flags & NOISE:
        keys.add("noise")
    if flags & GRAVITY:
        keys.add("up")
    return frozenset(keys)


def _features(body: dict, n: int, k: int, scalar: str) -> np.ndarray:
    """Dequantized [n x k] features (or PCA coefficients) of scalar quantizer `scalar`."""
    arrays = {
        key: _array(body, key, dtypes, shape) for key, dtypes, shape in _feature_specs(scalar, n, k)
    }
    if "scale" in arrays and n:
        scale = arrays["scale"]
        # min() is NaN when any scale is NaN, so one comparison rejects NaN and negatives
        if not (scale.min() >= 0 and scale.max() < np.inf):
            raise DecodeError("scales must be finite and >= 0")
    features = dequantize(scalar, arrays, k)
    # Checked after the cast to float32: float16 -> float32 keeps NaN and inf, and the
    # float32 check is several times faster than the float16 one.
    if scalar in ("float32", "float16") and not np.isfinite(features).all():
        raise DecodeError("features contain NaN or inf")
    return features


def _pq_features(body: dict, n: int, codebook: PQCodebook) -> np.ndarray:
    """Concatenated centroids named by the [n x m] codes, not yet renormalized."""
    codes = _array(body, "feat", ("|u1",), (n, codebook.subvectors))
    if codebook.size < 256 and n and codes.max() >= codebook.size:
        raise DecodeError(f"PQ code {codes.max()} out of range: the codebook has {codebook.size}")
    return codebook.reconstruct(codes)


def decode(
    data: bytes,
    codebooks: Mapping[int, AnyCodebook] | None = None,
    max_nodes: int = 1024,
    max_dim: int = 4096,
) -> Packet:
    """Parse and validate one packet; raise DecodeError if anything is off.

    codebooks maps ids to Codebook (PCA) or PQCodebook for the packets that name one
    (default: the CODEBOOKS registry).
    max_nodes and max_dim bound what a packet may make us allocate. Without flag EDGES the
    graph's edges are delaunay_edges of the decoded positions, which ObservationGraph builds
    when first asked for (the sender's edges are the same function of the same numbers; see
    docs/wire-format.md). With flag ODOMETRY the sender's odometry record is checked
    (docs/wire-format.md, 4.3) and returned as `Packet.odometry`; with flag NOISE the
    declared sensor noise (4.4) as the graph's `noise`; with flag GRAVITY the declared up
    direction (4.5) as the graph's `up`.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < HEADER_SIZE + CRC_SIZE:
        raise DecodeError(f"truncated: {len(data)} bytes, a packet has at least 38")
    (magic, version, flags, sender_id, seq, timestamp_ns, qid, codebook_id, n, d, body_len) = (
        HEADER.unpack_from(data)
    )
    if magic != MAGIC:
        raise DecodeError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise DecodeError(f"unknown version {version}, this decoder reads {VERSION}")
    total = HEADER_SIZE + body_len + CRC_SIZE
    if len(data) < total:
        raise DecodeError(f"truncated: header announces {total} bytes, got {len(data)}")
    if len(data) > total:
        raise DecodeError(f"length mismatch: header announces {total} bytes, got {len(data)}")
    (crc,) = CRC.unpack_from(data, total - CRC_SIZE)
    if zlib.crc32(memoryview(data)[: total - CRC_SIZE]) != crc:
        raise DecodeError("CRC mismatch: the packet is corrupted")
    if flags & ~KNOWN_FLAGS:
        raise DecodeError(f"unknown flag bits 0x{flags & ~KNOWN_FLAGS:04x}")
    if qid not in QUANTIZER_NAMES:
        raise DecodeError(f"unknown quantizer id {qid}")
    quantizer = QUANTIZER_NAMES[qid]
    if n > max_nodes:
        raise DecodeError(f"node count {n} exceeds max_nodes={max_nodes}")
    if not 1 <= d <= max_dim:
        raise DecodeError(f"feature dim {d} outside [1, max_dim={max_dim}]")
    codebook = None
    if quantizer in ("pca", "pq"):
        registry = CODEBOOKS if codebooks is None else codebooks
        codebook = registry.get(codebook_id)
        if codebook is None:
            raise DecodeError(f"unknown codebook {codebook_id}")
        kind = getattr(codebook, "kind", None)
        if kind != quantizer:
            raise DecodeError(
                f"codebook {codebook_id} is a {kind} codebook, packet says {quantizer}"
            )
        if codebook.dim != d:
            raise DecodeError(f"codebook {codebook_id} has D={codebook.dim}, packet says {d}")
    elif codebook_id != 0:
        raise DecodeError(f"codebook id {codebook_id} given for quantizer {quantizer}")

    body = _unpack_body(data[HEADER_SIZE : total - CRC_SIZE])
    scalar = None if quantizer == "pq" else codebook.inner if codebook is not None else quantizer
    expected_keys = _expected_keys(quantizer, scalar, flags)
    if body.keys() != expected_keys:
        raise DecodeError(f"body keys {sorted(map(str, body))} != expected {sorted(expected_keys)}")

    pos_cm = _array(body, "pos", ("<i2", "<i4"), (n, 3))
    class_ids = _array(body, "cls", ("|u1", "<u2"), (n,)).astype(np.int64)
    confidences = CONFIDENCE_TABLE.take(_array(body, "conf", ("|u1",), (n,)))
    if codebook is not None and _int(body, "cb", 0, 0xFFFFFFFF) != codebook.fingerprint:
        raise DecodeError(f"codebook {codebook_id} fingerprint mismatch: sender used another")
    # Hostile scales can overflow float32; that is caught below, so numpy need not warn (a
    # warning turned into an error by the caller's filters would escape as another type).
    with np.errstate(over="ignore", invalid="ignore"):
        if quantizer == "pq":
            features = _pq_features(body, n, codebook)
        elif codebook is not None:
            features = codebook.reconstruct(_features(body, n, codebook.k, scalar))
        else:
            features = _features(body, n, d, scalar)
        # float32 stays bit-exact and sign is unit norm already; the others are renormalized.
        # scale * code can overflow, and a non-finite value makes its row's norm non-finite.
        if quantizer not in ("float32", "sign"):
            norms = normalize_rows(features)
            if not math.isfinite(norms.sum()):  # norms are >= 0: finite sum, finite norms
                raise DecodeError("features overflow when dequantized")

    original = n
    node_index = np.arange(n, dtype=np.int64)
    if flags & DROPPED:
        original = _int(body, "n0", n + 1, 0xFFFF)
        node_index = _array(body, "idx", ("<u2",), (n,)).astype(np.int64)
        if n and (node_index[-1] >= original or (np.diff(node_index) <= 0).any()):
            raise DecodeError(f"'idx' must increase strictly and stay below n0={original}")

    edges = None
    if flags & EDGES:
        pairs = _array(body, "edges", ("<u2",), None).astype(np.int64)
        if len(pairs) > n * (n - 1) // 2:
            raise DecodeError(f"{len(pairs)} edges is more than {n} nodes can have")
        if len(pairs) and ((pairs[:, 0] >= pairs[:, 1]).any() or pairs[:, 1].max() >= n):
            raise DecodeError(f"edge indices out of range or not i < j for {n} nodes")
        if (np.diff(pairs[:, 0] * n + pairs[:, 1]) <= 0).any():
            raise DecodeError("edges must be sorted and unique")
        edges = pairs

    odometry = None
    if flags & ODOMETRY:
        odometry = unpack_odometry(body["odo"])
        if isinstance(odometry, str):  # why the record is invalid
            raise DecodeError(odometry)
    noise = None
    if flags & NOISE:
        noise = unpack_noise(body["noise"])
        if isinstance(noise, str):  # why the record is invalid
            raise DecodeError(noise)
    up = None
    if flags & GRAVITY:
        up = unpack_up(body["up"])
        if isinstance(up, str):  # why the record is invalid
            raise DecodeError(up)
    # Every array is already in the graph's dtype and shape, checked above; with edges=None
    # the graph builds delaunay_edges(positions) when first asked for.
    graph = ObservationGraph.from_checked(
        dequantize_positions(pos_cm), features, class_ids, confidences, edges, noise, up
    )
    return Packet(
        version,
        flags,
        sender_id,
        seq,
        timestamp_ns,
        quantizer,
        codebook_id,
        graph,
        node_index,
        original,
        odometry,
    )
