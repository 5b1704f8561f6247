"""Long random fuzz of codec.decode: only DecodeError may escape, and what decodes is sane.

    python -m bench.fuzz_codec --cases 200000 [--seed 0] [--out DIR] [--quick]

Cases rotate through mutators of valid packets (bit flips, truncations, body and header
edits with the CRC recomputed), random bytes, and msgpack bodies built from a grammar of
near-valid objects under a valid header and CRC. Any other exception, or a decoded packet
that breaks an invariant, is a failure: the first few are printed with their input, and the
exit status is 1.
"""

from __future__ import annotations

import argparse
import json
import random
import re
import struct
import sys
import time
import traceback
import zlib
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np

from codec import DecodeError, Packet, decode, encode, fit_pca_codebook, fit_pq_codebook
from nope.graph import ObservationGraph
from nope.odometry import Odometry

HEADER = struct.Struct("<4sBHIIQBHHHI")
ODOMETRY_RECORD = struct.Struct("<II9f")  # docs/wire-format.md 4.3
KEYS = ["pos", "cls", "conf", "feat", "scale", "cb", "idx", "n0", "edges", "odo", "x", ""]
DTYPES = ["<i2", "<i4", "|u1", "<u2", "|i1", "<f4", "<f2", "<f8", "|O", "<U3", "|b1", "", "x"]


def _graph(rng: np.random.Generator, n: int, d: int) -> ObservationGraph:
    features = rng.normal(size=(n, d))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    spread = rng.choice([1.0, 80.0, 400.0])  # 400 m forces int32 positions
    return ObservationGraph(
        rng.uniform(-spread, spread, (n, 3)),
        features,
        rng.integers(0, rng.choice([10, 300]), n),  # 300 forces uint16 class ids
        rng.uniform(0, 1, n),
    )


def _odometry(rng: np.random.Generator) -> Odometry:
    """A valid odometry: a random pose and a covariance J J^T of rank 0 to 3."""
    factor = rng.normal(size=(3, int(rng.integers(0, 4)))) * rng.choice([1e-3, 1.0, 1e3])
    start = int(rng.integers(0, 2**32))
    steps = sorted([start, int(rng.integers(start, 2**32))])
    return Odometry(*steps, rng.uniform(-1e4, 1e4, 3), factor @ factor.T)


def seal(without_crc: bytes) -> bytes:
    return without_crc + struct.pack("<I", zlib.crc32(without_crc))


class Fuzzer:
    """Holds the valid packets and the random source; each mutator returns one input."""

    def __init__(self, seed: int) -> None:
        self.random = random.Random(seed)
        self.reasons: Counter[str] = Counter()  # how often each kind of DecodeError came up
        rng = np.random.default_rng(seed)
        self.codebook = fit_pca_codebook(_graph(rng, 80, 16).features, 6, 5, "int4")
        # PQ: 4 sub-vectors of 4 dims, 50 centroids (so codes 50..255 are out of range)
        self.pq = fit_pq_codebook(_graph(rng, 80, 16).features, 4, 6, iterations=3, centroids=50)
        self.codebooks = {5: self.codebook, 6: self.pq}
        books = [self.codebook, self.pq]
        self.packets = []
        for i in range(70):
            quantizer = ["float32", "float16", "int8", "int4", "sign", "pca", "pq"][i % 7]
            d = 16 if quantizer in ("pca", "pq") else 1 + i
            graph = _graph(rng, int(rng.integers(0, 25)), d)
            budget = (
                None
                if i % 3
                else max(400, len(encode(graph, quantizer=quantizer, codebook=books)) // 2)
            )
            self.packets.append(
                encode(
                    graph,
                    budget=budget,
                    quantizer=quantizer,
                    codebook=books,
                    send_edges=i % 4 == 0,
                    sender_id=i,
                    seq=i * 7,
                    odometry=_odometry(rng) if i % 5 == 0 else None,
                )
            )
        self.mutators: list[tuple[str, Callable[[], bytes]]] = [
            ("random bytes", self.random_bytes),
            ("random after magic", self.random_after_magic),
            ("random body, valid crc", self.random_body),
            ("bit flips", self.bit_flips),
            ("truncate or extend", self.truncate),
            ("body edits, crc fixed", self.body_edits),
            ("header field, crc fixed", self.header_field),
            ("grammar body, crc fixed", self.grammar_body),
        ]

    # -- mutators ----------------------------------------------------------------------------

    def _bytes(self, size: int) -> bytes:
        return self.random.randbytes(size)

    def random_bytes(self) -> bytes:
        return self._bytes(self.random.randrange(0, 400))

    def random_after_magic(self) -> bytes:
        return b"NOPG\x01" + self._bytes(self.random.randrange(0, 400))

    def _header(self, body: bytes, **fields: int) -> bytes:
        r = self.random
        values = {
            "magic": b"NOPG",
            "version": 1,
            "flags": r.choice([0, 0, 1, 2, 3, 4, 5, 6, 7, r.randrange(65536)]),
            "sender": r.randrange(2**32),
            "seq": r.randrange(2**32),
            "stamp": r.randrange(2**64),
            "qid": r.choice([1, 2, 3, 4, 5, 6, 7, r.randrange(256)]),
            "cb": r.choice([0, 0, 5, 6, r.randrange(65536)]),
            "n": r.choice([0, 1, 2, 3, r.randrange(30), r.randrange(65536)]),
            "d": r.choice([1, 2, 4, 16, r.randrange(70), r.randrange(65536)]),
        }
        values.update(fields)
        return seal(HEADER.pack(*values.values(), len(body)) + body)

    def random_body(self) -> bytes:
        return self._header(self._bytes(self.random.randrange(0, 300)))

    def bit_flips(self) -> bytes:
        data = bytearray(self.random.choice(self.packets))
        # distinct bits, so that two flips never cancel out into the original packet
        for bit in self.random.sample(range(8 * len(data)), self.random.randrange(1, 9)):
            data[bit // 8] ^= 1 << (bit % 8)
        return bytes(data)

    def truncate(self) -> bytes:
        data = self.random.choice(self.packets)
        if self.random.random() < 0.8:
            return data[: self.random.randrange(len(data))]
        return data + self._bytes(self.random.randrange(1, 20))

    def body_edits(self) -> bytes:
        r = self.random
        data = bytearray(r.choice(self.packets)[:-4])
        for _ in range(r.randrange(1, 6)):
            at = r.randrange(HEADER.size, len(data) + 1)
            kind = r.randrange(5)
            if kind == 0 and at < len(data):
                data[at] ^= 1 << r.randrange(8)
            elif kind == 1 and at < len(data):
                data[at] = r.choice([0x00, 0x7F, 0x80, 0xC0, 0xC1, 0xC4, 0xCF, 0xDE, 0xFF])
            elif kind == 2:
                data[at:at] = self._bytes(r.randrange(1, 6))
            elif kind == 3:
                del data[at : at + r.randrange(1, 6)]
            else:
                start = r.randrange(HEADER.size, len(data) + 1)
                data[at:at] = data[start : start + r.randrange(1, 40)]
        if r.random() < 0.7:
            struct.pack_into("<I", data, 30, max(0, len(data) - HEADER.size))
        return seal(bytes(data))

    def header_field(self) -> bytes:
        r = self.random
        packet = r.choice(self.packets)
        fields = list(HEADER.unpack_from(packet))
        index = r.choice([2, 6, 7, 8, 9])  # flags, quantizer, codebook, nodes, dim
        width = {2: 16, 6: 8, 7: 16, 8: 16, 9: 16}[index]
        fields[index] = (
            r.choice(
                [
                    0,
                    1,
                    fields[index] + 1,
                    max(0, fields[index] - 1),
                    r.randrange(2**width),
                    2**width - 1,
                ]
            )
            % 2**width
        )
        return seal(HEADER.pack(*fields) + packet[HEADER.size : -4])

    def _value(self, depth: int = 0) -> object:
        r = self.random
        kind = r.randrange(10 if depth < 3 else 7)
        if kind == 0:
            return r.choice([0, 1, -1, 255, 65535, 2**31, 2**63, 2**64 - 1, -(2**63)])
        if kind == 1:
            return r.choice([0.0, -1.5, float("nan"), float("inf"), 1e308])
        if kind == 2:
            return r.choice(KEYS + DTYPES + ["\u00e9", "a" * 40])
        if kind == 3:
            return self._bytes(r.choice([0, 1, 3, 12, r.randrange(200)]))
        if kind == 4:
            return r.choice([True, False, None])
        if kind == 5:
            return msgpack.ExtType(r.randrange(128), self._bytes(r.randrange(5)))
        if kind == 6:
            return self._array()
        if kind == 7:
            return [self._value(depth + 1) for _ in range(r.randrange(5))]
        return {r.choice(KEYS): self._value(depth + 1) for _ in range(r.randrange(5))}

    def _array(self, n: int | None = None, d: int | None = None) -> object:
        r = self.random
        dtype = r.choice(DTYPES[:7] * 3 + DTYPES)
        n = r.randrange(4) if n is None else n
        d = r.randrange(1, 20) if d is None else d
        shape = r.choice(
            [
                [n],
                [n, 3],
                [n, d],
                [n, (d + 1) // 2],
                [n, (d + 7) // 8],
                [n, 2],
                [r.randrange(-2, 2**40)],
                [],
                [n, d, 2],
            ]
        )
        size = np.dtype(dtype).itemsize if dtype in DTYPES[:7] else 1
        count = int(np.prod(shape)) if all(0 <= s < 1000 for s in shape) else 1
        data = self._bytes(size * count if r.random() < 0.8 else r.randrange(64))
        entry = {"dtype": dtype, "shape": shape, "data": data}
        if r.random() < 0.1:
            entry[r.choice(["dtype", "shape", "data", "extra"])] = self._value(2)
        return entry

    def _odometry_value(self) -> object:
        """An "odo" value: mostly a record of plausible or hostile numbers, sometimes not
        44 bytes, sometimes not a bin at all."""
        r = self.random
        kind = r.randrange(6)
        if kind == 0:
            return self._bytes(44)
        if kind == 1:
            return self._bytes(r.choice([0, 43, 45, r.randrange(100)]))
        if kind == 2:
            return self._value()
        special = [0.0, -0.0, 1.0, -1.0, 1e-45, 1e-38, 3.4e38, float("nan"), float("inf")]
        steps = [r.randrange(2**32) for _ in range(2)]
        if r.random() < 0.7:
            steps.sort()
        values = [r.choice(special) if r.random() < 0.2 else r.uniform(-2, 2) for _ in range(9)]
        for i in (3, 6, 8):  # variances: mostly non-negative
            values[i] = abs(values[i]) if r.random() < 0.9 else values[i]
        return ODOMETRY_RECORD.pack(*steps, *values)

    def grammar_body(self) -> bytes:
        """Half near-valid bodies (right keys for the quantizer, mostly right arrays), half
        looser ones, so that both the shallow and the deep checks get exercised."""
        r = self.random
        n, d = r.randrange(5), r.randrange(1, 20)
        qid = r.randrange(1, 8)
        cb = 0
        if qid == 6:
            qid = 7  # PQ bodies (PCA ones are near-duplicates of the scalar ones)
        if qid == 7:
            d, cb = r.choice([(16, 6), (16, 6), (16, 5), (r.randrange(1, 20), 6)])
        feat = {
            1: ("<f4", [n, d]),
            2: ("<f2", [n, d]),
            3: ("|i1", [n, d]),
            4: ("|u1", [n, (d + 1) // 2]),
            5: ("|u1", [n, (d + 7) // 8]),
            7: ("|u1", [n, 4]),
        }[qid]
        specs = {"pos": ("<i2", [n, 3]), "cls": ("|u1", [n]), "conf": ("|u1", [n]), "feat": feat}
        if qid in (3, 4):
            specs["scale"] = ("<f4", [n])
        flags = r.choice([0, 1, 2, 3, 4, 5, 6, 7])
        if flags & 1:
            specs["edges"] = ("<u2", [r.randrange(4), 2])
        if flags & 2:
            specs["idx"] = ("<u2", [n])
        body: dict[str, object] = {}
        near_valid = r.random() < 0.5
        for key, (dtype, shape) in specs.items():
            if near_valid and r.random() < 0.9:
                data = self._bytes(np.dtype(dtype).itemsize * int(np.prod(shape)))
                body[key] = {"dtype": dtype, "shape": shape, "data": data}
            else:
                body[key] = self._array(n, d) if r.random() < 0.85 else self._value()
        if flags & 2:
            body["n0"] = r.choice([n + 1, n + 5, n, 70000, True])
        if flags & 4 or r.random() < 0.05:  # now and then the key without the flag
            body["odo"] = self._odometry_value()
        if qid == 7:
            fingerprint = self.pq.fingerprint
            body["cb"] = r.choice([fingerprint, fingerprint, fingerprint ^ 1, -1, "cb", None])
        if not near_valid:
            for key in r.sample(KEYS, r.randrange(3)):
                body[key] = self._value()
        raw = msgpack.packb(body, use_bin_type=True)
        return self._header(raw, n=n, d=d, qid=qid, flags=flags, cb=cb)

    # -- checking ----------------------------------------------------------------------------

    def check(self, data: bytes) -> str:
        """'ok' or 'DecodeError'; raises AssertionError when a decoded packet is not sane."""
        try:
            packet = decode(data, codebooks=self.codebooks)
        except DecodeError as error:
            # the message with names, lists and numbers blanked, so that reasons group up
            self.reasons[re.sub(r"'[^']*'|\[[^\]]*\]|\d+", "_", str(error))[:60]] += 1
            return "DecodeError"
        _assert_sane(packet)
        return "ok"


def _assert_sane(packet: Packet) -> None:
    graph = packet.graph
    n = graph.num_nodes
    assert graph.positions.shape == (n, 3) and np.isfinite(graph.positions).all()
    assert graph.features.ndim == 2 and len(graph.features) == n
    assert np.isfinite(graph.features).all()
    assert graph.class_ids.shape == (n,) and graph.confidences.shape == (n,)
    assert ((graph.confidences >= 0) & (graph.confidences <= 1)).all()
    assert packet.node_index.shape == (n,) and packet.original_num_nodes >= n
    assert n == 0 or packet.node_index.max() < packet.original_num_nodes
    edges = graph.edges
    assert edges.ndim == 2 and edges.shape[1] == 2
    assert len(edges) == 0 or (edges.min() >= 0 and edges.max() < n)
    odometry = packet.odometry
    assert (odometry is not None) == bool(packet.flags & 4)
    if odometry is not None:
        assert 0 <= odometry.reference_step <= odometry.step < 2**32
        assert odometry.pose.shape == (3,) and np.isfinite(odometry.pose).all()
        covariance = odometry.covariance
        assert covariance.shape == (3, 3) and np.isfinite(covariance).all()
        assert (covariance == covariance.T).all() and (np.diag(covariance) >= 0).all()
        sigma = np.sqrt(np.diag(covariance))
        scale = np.where(sigma > 0, sigma, 1.0)
        correlation = covariance / np.outer(scale, scale)
        np.fill_diagonal(correlation, 1.0)
        assert np.linalg.eigvalsh(correlation).min() > -2e-6  # the rule's -2^-20, rounded


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Random fuzz of codec.decode")
    parser.add_argument("--cases", type=int, default=None, help="default 200000 (--quick 20000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--show", type=int, default=5, help="failures to print in full")
    parser.add_argument("--out", type=Path, default=None, help="directory for fuzz.json")
    parser.add_argument("--quick", action="store_true", help="20000 cases unless --cases")
    args = parser.parse_args(argv)
    if args.cases is None:
        args.cases = 20000 if args.quick else 200000

    fuzzer = Fuzzer(args.seed)
    outcomes: Counter[tuple[str, str]] = Counter()
    failures = 0
    start = time.perf_counter()
    for case in range(args.cases):
        name, mutator = fuzzer.mutators[case % len(fuzzer.mutators)]
        data = mutator()
        try:
            outcome = fuzzer.check(data)
        except Exception:  # noqa: BLE001 - this is exactly what the fuzzer hunts for
            failures += 1
            outcome = "FAILURE"
            if failures <= args.show:
                print(f"--- failure in case {case} ({name}), input {data.hex()}")
                traceback.print_exc(file=sys.stdout)
        outcomes[(name, outcome)] += 1
    elapsed = time.perf_counter() - start

    print(f"{args.cases} cases in {elapsed:.1f} s ({args.cases / elapsed:.0f}/s), seed {args.seed}")
    for name, _ in fuzzer.mutators:
        counts = {o: outcomes[(name, o)] for o in ("ok", "DecodeError", "FAILURE")}
        print(f"  {name:<26} " + "  ".join(f"{o} {c}" for o, c in counts.items()))
    print("most frequent DecodeError reasons:")
    for reason, count in fuzzer.reasons.most_common(15):
        print(f"  {count:>7}  {reason}")
    print(f"distinct reasons: {len(fuzzer.reasons)}")
    print(f"non-DecodeError exceptions or insane packets: {failures}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        report = {
            "cases": args.cases,
            "seed": args.seed,
            "seconds": elapsed,
            "failures": failures,
            "outcomes": {f"{name}: {outcome}": n for (name, outcome), n in outcomes.items()},
            "decode_error_reasons": dict(fuzzer.reasons.most_common(50)),
        }
        (args.out / "fuzz.json").write_text(json.dumps(report, indent=1))
        print(f"wrote {args.out / 'fuzz.json'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
