"""encode(): an ObservationGraph to one packet that fits a byte budget.

Steps: validate and quantize the node attributes (`_Nodes`), choose a quantizer and the
nodes to keep from exact size arithmetic (`_choose`), then write header, msgpack body and
CRC (`_write`). The choice rules are in docs/wire-format.md, section 8.
"""

from __future__ import annotations

import functools
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import msgpack
import numpy as np

from codec.codebook import AnyCodebook, Codebook, PQCodebook
from codec.gravity import UP_BYTES, pack_up
from codec.odometry import ODOMETRY_BYTES, pack_odometry
from codec.quantizers import (
    CODEBOOK_QUANTIZERS,
    FIDELITY_ORDER,
    QUANTIZER_IDS,
    QUANTIZERS,
    layout,
    quantize,
)
from codec.sensor_noise import NOISE_BYTES, pack_noise
from codec.wire import (
    CRC,
    HEADER,
    MAGIC,
    MAX_NODES_WIRE,
    VERSION,
    Entry,
    FixedBin,
    Flag,
    pack_array,
    packet_size,
)
from nope.graph import ObservationGraph, delaunay_edges
from nope.odometry import Odometry

EDGES, DROPPED, ODOMETRY = int(Flag.EDGES), int(Flag.DROPPED), int(Flag.ODOMETRY)
NOISE, GRAVITY = int(Flag.NOISE), int(Flag.GRAVITY)
INT16_CM = 32767  # |position| <= 327.67 m travels as int16 cm, beyond that as int32 cm
INT32_CM = 2**31 - 1


def dequantize_positions(cm: np.ndarray) -> np.ndarray:
    """Metres from integer centimetres: float32(float64(cm) / 100), on both sides of the link.

    The receiver rebuilds the edges from exactly these numbers, so the sender must use the
    same formula when it sends or predicts edges.
    """
    return (cm.astype(np.float64) / 100.0).astype(np.float32)


class _Nodes:
    """The graph's node attributes, validated and in wire units, plus the drop order.

    The drop order is computed only when a budget forces dropping: encode() of a packet that
    fits stays a handful of numpy calls.
    """

    def __init__(self, graph: ObservationGraph) -> None:
        positions = np.asarray(graph.positions, dtype=np.float64)
        features = np.asarray(graph.features, dtype=np.float32)
        class_ids = np.ascontiguousarray(graph.class_ids, dtype=np.int64).reshape(-1)
        confidences = np.asarray(graph.confidences, dtype=np.float32).reshape(-1)
        n = len(positions)
        if positions.shape != (n, 3) or features.ndim != 2:
            raise ValueError("positions must be [N x 3] and features [N x D]")
        if not len(features) == len(class_ids) == len(confidences) == n:
            raise ValueError("graph arrays disagree on the node count")
        if n > MAX_NODES_WIRE:
            raise ValueError(f"at most {MAX_NODES_WIRE} nodes fit the wire format, got {n}")
        if not 1 <= features.shape[1] <= 0xFFFF:
            raise ValueError(f"feature dim must be in [1, 65535], got {features.shape[1]}")
        if not np.isfinite(features).all():
            raise ValueError("features must be finite")
        pos_cm = np.rint(positions * 100.0)
        peak, cls_max = 0.0, 0
        if n:
            peak = np.abs(pos_cm).max()
            if not peak <= INT32_CM:  # also catches NaN and inf
                raise ValueError("positions must be finite and within +-21474836 m")
            # Seen as uint64, negative ids become huge: one max() checks both ends.
            cls_max = int(class_ids.view(np.uint64).max())
            if cls_max > 0xFFFF:
                raise ValueError("class ids must be in [0, 65535]")
            if np.isnan(confidences).any():
                raise ValueError("confidences must not be NaN")
        self.positions = positions
        self.pos_cm = pos_cm  # [N x 3] float64 holding integer centimetres
        self.wide_pos = bool(peak > INT16_CM)  # int32 cm needed for all the nodes
        self.wide_cls = bool(cls_max > 0xFF)  # uint16 class ids needed for all the nodes
        self.class_ids = class_ids
        self.confidences = confidences
        clipped = np.minimum(np.maximum(confidences, np.float32(0)), np.float32(1))
        self.conf_u8 = np.rint(clipped * np.float32(255)).astype(np.uint8)
        self.features = features
        self.count = n
        self.dim = features.shape[1]

    @cached_property
    def priority(self) -> np.ndarray:
        """Node indices, most useful first: the last ones are dropped first.

        Low confidence goes first (false positives sit there and match nothing), then far
        from the sensor at the origin (noisier depth), then high index: a total order.
        """
        distance = np.sqrt((self.positions**2).sum(axis=1))
        return np.lexsort((np.arange(self.count), distance, -self.confidences.astype(np.float64)))

    @cached_property
    def _prefix_wide(self) -> tuple[list[bool], list[bool]]:
        """Along `priority`: do the first i+1 nodes need int32 positions / uint16 classes?"""
        order = self.priority
        wide_pos = np.logical_or.accumulate(np.abs(self.pos_cm[order]).max(axis=1) > INT16_CM)
        wide_cls = np.logical_or.accumulate(self.class_ids[order] > 0xFF)
        return wide_pos.tolist(), wide_cls.tolist()  # lists: a budget search reads a dozen

    def wide(self, n: int) -> tuple[bool, bool]:
        """(int32 positions needed, uint16 class ids needed) for the n most useful nodes."""
        if n == self.count:
            return self.wide_pos, self.wide_cls
        if n == 0 or not (self.wide_pos or self.wide_cls):
            return False, False  # no subset needs a wider type than the whole graph
        wide_pos, wide_cls = self._prefix_wide
        return wide_pos[n - 1], wide_cls[n - 1]

    def kept(self, n: int) -> np.ndarray | slice:
        """The n most useful nodes in their original (ascending) order; a slice for all."""
        if n == self.count:
            return slice(None)
        return np.sort(self.priority[:n])


@dataclass(frozen=True)
class _Plan:
    quantizer: str
    num_kept: int
    entries: tuple[Entry, ...]  # body layout
    size: int  # exact packet length, packet_size(entries)
    edges: np.ndarray | None  # [E x 2] when sent


Books = dict[str, AnyCodebook]  # codebook by the quantizer that uses it ("pca", "pq")


def _books(codebook: AnyCodebook | Sequence[AnyCodebook] | None) -> Books:
    """The codebooks a caller passed (None, one, or a sequence), by kind; one per kind."""
    if codebook is None:
        return {}
    if isinstance(codebook, Codebook | PQCodebook):
        given = [codebook]
    elif isinstance(codebook, Sequence) and not isinstance(codebook, str):
        given = list(codebook)
    else:
        raise ValueError(f"codebook must be a codebook or a sequence of them, got {codebook!r}")
    books: Books = {}
    for book in given:
        if not isinstance(book, Codebook | PQCodebook):
            raise ValueError(f"expected a Codebook or PQCodebook, got {type(book).__name__}")
        if book.kind in books:
            raise ValueError(f"at most one {book.kind} codebook may be given")
        books[book.kind] = book
    return books


class _Planner:
    """Body layouts and exact sizes for (quantizer, number of kept nodes) candidates."""

    def __init__(
        self,
        nodes: _Nodes,
        books: Books | AnyCodebook | None,
        send_edges: bool,
        send_odometry: bool = False,
        send_noise: bool = False,
        send_up: bool = False,
    ) -> None:
        self.nodes = nodes
        self.books = books if isinstance(books, dict) else _books(books)
        self.send_edges = send_edges
        self.send_odometry = send_odometry  # every layout then carries the "odo" record
        self.send_noise = send_noise  # ... and the "noise" record
        self.send_up = send_up  # ... and the "up" record
        self._edges: dict[int, np.ndarray] = {}  # by kept count: Delaunay is the costly part

    def edges(self, n: int) -> np.ndarray:
        if n not in self._edges:
            cm = self.nodes.pos_cm[self.nodes.kept(n)]
            self._edges[n] = delaunay_edges(dequantize_positions(cm))
        return self._edges[n]

    def entries(self, quantizer: str, n: int) -> tuple[Entry, ...]:
        """The body layout for the n most useful nodes under `quantizer`, in wire order."""
        nodes = self.nodes
        book = self.books.get(quantizer)
        if quantizer == "pca":
            features = (book.inner, book.k, book.fingerprint)
        elif quantizer == "pq":
            features = ("pq", book.subvectors, book.fingerprint)
        else:
            features = (quantizer, nodes.dim, None)
        edges = len(self.edges(n)) if self.send_edges else None
        dropped_from = nodes.count if n < nodes.count else None
        records = self.send_odometry, self.send_noise, self.send_up
        return _entries(*features, n, *nodes.wide(n), dropped_from, edges, *records)

    def size(self, quantizer: str, n: int) -> int:
        """Exact packet length, by arithmetic (plus a triangulation when edges are sent)."""
        return _size(self.entries(quantizer, n))

    def plan(self, quantizer: str, n: int) -> _Plan:
        entries = self.entries(quantizer, n)
        edges = self.edges(n) if self.send_edges else None
        return _Plan(quantizer, n, entries, _size(entries), edges)


# A layout is a pure function of these few numbers, and a budget search asks for a dozen
# sizes per packet, so both are cached: a size then costs one lookup, not a rebuild.
@functools.lru_cache(maxsize=4096)
def _entries(
    scalar: str,
    width: int,
    fingerprint: int | None,
    n: int,
    wide_pos: bool,
    wide_cls: bool,
    dropped_from: int | None,
    edges: int | None,
    odometry: bool = False,
    noise: bool = False,
    up: bool = False,
) -> tuple[Entry, ...]:
    """Body layout of n nodes: features as `scalar` ("pq": PQ codes) of `width` per node,
    with the codebook `fingerprint` (None without one), the node list when they are the
    kept ones of `dropped_from` nodes, `edges` edges when they are sent, the odometry record
    when `odometry`, the noise record when `noise` and the up record when `up` (fixed
    lengths: they never depend on the values)."""
    entries: list[Entry] = [
        ("pos", ("<i4" if wide_pos else "<i2", (n, 3))),
        ("cls", ("<u2" if wide_cls else "|u1", (n,))),
        ("conf", ("|u1", (n,))),
    ]
    if scalar == "pq":
        entries.append(("feat", ("|u1", (n, width))))
    else:
        entries += layout(scalar, n, width).items()
    if fingerprint is not None:
        entries.append(("cb", fingerprint))
    if dropped_from is not None:
        entries += [("idx", ("<u2", (n,))), ("n0", dropped_from)]
    if edges is not None:
        entries.append(("edges", ("<u2", (edges, 2))))
    if odometry:
        entries.append(("odo", FixedBin(ODOMETRY_BYTES)))
    if noise:
        entries.append(("noise", FixedBin(NOISE_BYTES)))
    if up:
        entries.append(("up", FixedBin(UP_BYTES)))
    return tuple(entries)


_size = functools.lru_cache(maxsize=4096)(packet_size)


def _candidates(quantizer: str | None, books: Books, dim: int) -> list[str]:
    """The quantizers encode() may use, most faithful first. Codebook quantizers are
    candidates only when their codebook is given; codebooks given together with a scalar
    quantizer are simply not used."""
    if quantizer is not None and quantizer not in QUANTIZERS:
        raise ValueError(f"unknown quantizer {quantizer!r}; choose from {QUANTIZERS}")
    if quantizer is not None and quantizer not in CODEBOOK_QUANTIZERS:
        return [quantizer]
    if quantizer is not None and quantizer not in books:
        kind = "Codebook" if quantizer == "pca" else "PQCodebook"
        raise ValueError(f"quantizer {quantizer!r} needs a codebook (a codec.{kind})")
    for kind, book in books.items():
        if quantizer in (None, kind) and book.dim != dim:
            raise ValueError(f"codebook {book.id} is for D={book.dim}, graph has D={dim}")
    if quantizer is not None:
        return [quantizer]
    return [q for q in FIDELITY_ORDER if q not in CODEBOOK_QUANTIZERS or q in books]


def _most_kept(planner: _Planner, quantizer: str, budget: int) -> int:
    """The largest number of the most useful nodes that fit `budget` under `quantizer` (whose
    empty packet fits but full one does not)."""
    everyone = planner.nodes.count
    empty = planner.size(quantizer, 0)
    # Search the kept count with `lo` fitting and `hi` not, so the result fits even if the
    # size were not monotone in n (with edges it follows the triangulation). The size grows
    # by a near-constant amount per node, so a linear guess usually settles it in two steps;
    # bisection finishes the job otherwise.
    lo, hi = 0, everyone
    if everyone > 1:
        per_node = (planner.size(quantizer, everyone - 1) - empty) / (everyone - 1)
        guess = min(max(int((budget - empty) / max(per_node, 1.0)), 1), everyone - 1)
        if planner.size(quantizer, guess) <= budget:
            lo = guess
            if guess + 1 < everyone and planner.size(quantizer, guess + 1) > budget:
                hi = guess + 1
        else:
            hi = guess
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if planner.size(quantizer, mid) <= budget:
            lo = mid
        else:
            hi = mid
    return lo


def _choose(planner: _Planner, candidates: Sequence[str], budget: int | None) -> _Plan:
    """The most faithful candidate that fits every node, else the most compact one (fewest
    bytes per node) with as many of the most useful nodes as fit."""
    everyone = planner.nodes.count
    if budget is None:
        return planner.plan(candidates[0], everyone)
    sizes = [planner.size(q, everyone) for q in candidates]
    for quantizer, size in zip(candidates, sizes):
        if size <= budget:
            return planner.plan(quantizer, everyone)
    # Nothing fits everyone. Keeping more nodes beats finer features (matching needs the
    # geometry of many objects more than precise descriptors), so take the fewest bytes per
    # node among the candidates whose empty packet fits. Among equals (sign and a PQ code of
    # as many bytes) the one that keeps more nodes wins, then the more faithful one.
    empties = [planner.size(q, 0) for q in candidates]
    feasible = [i for i, empty in enumerate(empties) if empty <= budget]
    if not feasible:
        # (a tiny graph sent whole can be smaller than an empty packet that lists drops)
        minimum = min(*empties, *sizes)
        raise ValueError(
            f"budget of {budget} bytes is below the minimum packet size of {minimum} bytes"
        )
    per_node = {i: sizes[i] - empties[i] for i in feasible}  # (x everyone, a common factor)
    cheapest = min(per_node.values())
    ties = [candidates[i] for i in feasible if per_node[i] == cheapest]
    if len(ties) == 1:
        return planner.plan(ties[0], _most_kept(planner, ties[0], budget))
    kept = [_most_kept(planner, q, budget) for q in ties]
    best = int(np.argmax(kept))  # argmax: the first, i.e. most faithful, on ties
    return planner.plan(ties[best], kept[best])


def _check_uint(name: str, value: int, bits: int) -> None:
    if type(value) is int and 0 <= value < 1 << bits:
        return  # the common case, without the slower isinstance over numpy's types
    if not (isinstance(value, int | np.integer) and 0 <= value < 2**bits):
        raise ValueError(f"{name} must be an integer in [0, 2**{bits}), got {value!r}")


def _write(
    nodes: _Nodes,
    plan: _Plan,
    books: Books,
    sender_id: int,
    seq: int,
    timestamp_ns: int,
    records: dict[str, bytes],
) -> bytes:
    kept = nodes.kept(plan.num_kept)
    features = nodes.features[kept]
    book = books.get(plan.quantizer)  # a codebook quantizer's codebook, else None
    if plan.quantizer == "pca":
        arrays = quantize(book.inner, book.project(features))
    elif plan.quantizer == "pq":
        arrays = {"feat": book.encode(features)}
    else:
        arrays = quantize(plan.quantizer, features)
    arrays["pos"] = nodes.pos_cm[kept]
    arrays["cls"] = nodes.class_ids[kept]
    arrays["conf"] = nodes.conf_u8[kept]
    flags = 0  # a plain int: IntFlag arithmetic costs microseconds per operation
    if plan.num_kept < nodes.count:
        flags |= DROPPED
        arrays["idx"] = kept
    if plan.edges is not None:
        flags |= EDGES
        arrays["edges"] = plan.edges
    if "odo" in records:
        flags |= ODOMETRY
    if "noise" in records:
        flags |= NOISE
    if "up" in records:
        flags |= GRAVITY
    body: dict[str, object] = {}
    for key, value in plan.entries:
        if isinstance(value, int):
            body[key] = value
        elif isinstance(value, FixedBin):
            body[key] = records[key]  # a fixed-length record; its length is checked below
        else:
            body[key] = pack_array(arrays[key], value)
    body_bytes = msgpack.packb(body, use_bin_type=True)
    header = HEADER.pack(
        MAGIC,
        VERSION,
        flags,
        int(sender_id),
        int(seq),
        int(timestamp_ns),
        QUANTIZER_IDS[plan.quantizer],
        0 if book is None else book.id,
        plan.num_kept,
        nodes.dim,
        len(body_bytes),
    )
    packet = header + body_bytes
    packet += CRC.pack(zlib.crc32(packet))
    if len(packet) != plan.size:
        # The budget guarantee rests on this arithmetic; never ship a packet that breaks it.
        raise RuntimeError(f"codec bug: predicted {plan.size} bytes, wrote {len(packet)}")
    return packet


def encode(
    graph: ObservationGraph,
    budget: int | None = None,
    sender_id: int = 0,
    seq: int = 0,
    timestamp_ns: int = 0,
    quantizer: str | None = None,
    codebook: AnyCodebook | Sequence[AnyCodebook] | None = None,
    send_edges: bool = False,
    odometry: Odometry | None = None,
) -> bytes:
    """One packet for `graph`, at most `budget` bytes long (no limit when budget is None).

    codebook: a PCA `Codebook`, a `PQCodebook`, or a sequence holding at most one of each.
    quantizer=None picks the most faithful of FIDELITY_ORDER that fits every node ("pca" and
    "pq" are candidates only when their codebook is given); when none does, nodes are
    dropped (lowest confidence, then farthest, then highest index first) under the most
    compact one (fewest bytes per node). A fixed quantizer drops nodes the same way.
    send_edges=True adds the Delaunay edges of the sent positions (flag EDGES).
    odometry: the sender's own odometry (flag ODOMETRY, body key "odo", a fixed 50 bytes
    more); it counts in the budget and always stays when nodes are dropped. The graph's
    declared sensor noise, when it has one, goes the same way (flag NOISE, body key
    "noise", a fixed 12 bytes more), and so does its declared up direction (flag GRAVITY,
    body key "up", 9 bytes). Raises
    ValueError for invalid input (an odometry a decoder would refuse included) or a budget
    below the smallest possible packet. Same input, same bytes.
    """
    _check_uint("sender_id", sender_id, 32)
    _check_uint("seq", seq, 32)
    _check_uint("timestamp_ns", timestamp_ns, 64)
    if budget is not None and not isinstance(budget, int | np.integer):
        raise ValueError(f"budget must be an integer or None, got {budget!r}")
    records = {}
    if odometry is not None:
        records["odo"] = pack_odometry(odometry)
    if graph.noise is not None:
        records["noise"] = pack_noise(graph.noise)
    if graph.up is not None:
        records["up"] = pack_up(graph.up)
    nodes = _Nodes(graph)
    books = _books(codebook)
    candidates = _candidates(quantizer, books, nodes.dim)
    planner = _Planner(
        nodes, books, send_edges, *(key in records for key in ("odo", "noise", "up"))
    )
    plan = _choose(planner, candidates, budget)
    return _write(nodes, plan, books, sender_id, seq, timestamp_ns, records)


def encoded_size(
    graph: ObservationGraph,
    quantizer: str,
    codebook: AnyCodebook | Sequence[AnyCodebook] | None = None,
    send_edges: bool = False,
    odometry: Odometry | None = None,
) -> int:
    """Exact length of encode(graph, quantizer=quantizer, ...) with no budget, by arithmetic.

    An odometry adds its fixed 50 bytes whatever its values; it is validated as encode
    validates it, so both raise the same ValueError for one a decoder would refuse; so is
    the graph's declared noise."""
    if odometry is not None:
        pack_odometry(odometry)
    if graph.noise is not None:
        pack_noise(graph.noise)
    if graph.up is not None:
        pack_up(graph.up)
    nodes = _Nodes(graph)
    books = _books(codebook)
    (quantizer,) = _candidates(quantizer, books, nodes.dim)
    records = odometry is not None, graph.noise is not None, graph.up is not None
    planner = _Planner(nodes, books, send_edges, *records)
    return planner.size(quantizer, nodes.count)


def smallest_packet_size(
    dim: int,
    codebook: AnyCodebook | Sequence[AnyCodebook] | None = None,
    odometry: bool = False,
    noise: bool = False,
    up: bool = False,
) -> int:
    """The fewest bytes any packet of `dim`-wide features takes: no nodes, under the most
    compact quantizer, with the odometry record when `odometry` (50 bytes more) and the
    noise record when `noise` (12 bytes more) and the up record when `up` (9 bytes). A
    budget below it can carry nothing (encode raises ValueError)."""
    empty = ObservationGraph(
        np.zeros((0, 3)), np.zeros((0, dim), np.float32), np.zeros(0, np.int64), np.zeros(0)
    )
    books = _books(codebook)
    planner = _Planner(_Nodes(empty), books, False, bool(odometry), bool(noise), bool(up))
    return min(planner.size(q, 0) for q in _candidates(None, books, dim))
