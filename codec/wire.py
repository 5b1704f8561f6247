"""The fixed header, the flags and exact msgpack size arithmetic (docs/wire-format.md).

A packet is HEADER (34 bytes) + msgpack body (body_length bytes) + CRC32 (4 bytes, LE) of
everything before it. Sizes are computed arithmetically from the body layout, so the encoder
can fit a byte budget without encoding in a loop; tests check the arithmetic against
msgpack's real output.
"""

from __future__ import annotations

import enum
import functools
import math
import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from codec.quantizers import Spec

MAGIC = b"NOPG"
VERSION = 1

# magic, version, flags, sender_id, seq, timestamp_ns, quantizer, codebook, nodes, dim, body_len
HEADER = struct.Struct("<4sBHIIQBHHHI")
HEADER_SIZE = HEADER.size  # 34
CRC_SIZE = 4
CRC = struct.Struct("<I")
MAX_NODES_WIRE = 0xFFFF  # node count and node indices travel as uint16


class Flag(enum.IntFlag):
    """Header flags bitfield (uint16). Every other bit is reserved and must be zero."""

    EDGES = 0x0001  # body has "edges": the Delaunay edges as uint16 pairs
    DROPPED = 0x0002  # nodes were dropped to fit the budget: body has "idx" and "n0"
    ODOMETRY = 0x0004  # body has "odo": the sender's odometry record (codec/odometry.py)
    NOISE = 0x0008  # body has "noise": the sender's declared sensor noise (codec/sensor_noise.py)
    GRAVITY = 0x0010  # body has "up": the sender's declared up direction (codec/gravity.py)


KNOWN_FLAGS = int(Flag.EDGES | Flag.DROPPED | Flag.ODOMETRY | Flag.NOISE | Flag.GRAVITY)


class FixedBin(NamedTuple):
    """A body value that is one msgpack bin of exactly `length` bytes (a fixed record:
    "odo", "noise" or "up").

    A NamedTuple, so that the cached size lookups hash it in C."""

    length: int


# Body entries, in the order the encoder writes them. A value is an array Spec, an int
# (msgpack uint) or a FixedBin.
BODY_KEYS = (
    *("pos", "cls", "conf", "feat", "scale", "cb", "idx", "n0", "edges", "odo", "noise", "up"),
)
Entry = tuple[str, "Spec | int | FixedBin"]


def _uint_size(v: int) -> int:
    """msgpack's smallest encoding of a non-negative int."""
    if v < 0x80:
        return 1
    if v < 0x100:
        return 2
    if v < 0x10000:
        return 3
    if v < 0x100000000:
        return 5
    return 9


def _str_size(s: str) -> int:
    n = len(s)  # every string in a body is ASCII
    if n < 32:
        return 1 + n
    return (2 if n < 0x100 else 3 if n < 0x10000 else 5) + n


def _bin_size(n: int) -> int:
    return (2 if n < 0x100 else 3 if n < 0x10000 else 5) + n


def _container_header_size(n: int) -> int:
    """Header of a msgpack array or map with n items (fix form up to 15)."""
    return 1 if n < 16 else 3 if n < 0x10000 else 5


ITEMSIZE = {"|u1": 1, "|i1": 1, "<u2": 2, "<i2": 2, "<f2": 2, "<i4": 4, "<f4": 4}
# {"dtype": ..., "shape": ..., "data": ...}: fixmap header plus its three keys
_ARRAY_FIXED = (
    _container_header_size(3) + _str_size("dtype") + _str_size("shape") + _str_size("data")
)


@functools.lru_cache(maxsize=4096)  # budget searches ask for the same few specs repeatedly
def array_size(spec: Spec) -> int:
    """Packed size of {"dtype": d, "shape": [...], "data": bin}."""
    dtype, shape = spec
    nbytes = ITEMSIZE[dtype] * math.prod(shape)
    return (
        _ARRAY_FIXED
        + _str_size(dtype)
        + _container_header_size(len(shape))
        + sum(_uint_size(s) for s in shape)
        + _bin_size(nbytes)
    )


_KEY_SIZE = {key: _str_size(key) for key in BODY_KEYS}


def body_size(entries: Sequence[Entry]) -> int:
    """Packed size of the body map made of `entries`."""
    size = _container_header_size(len(entries))
    for key, value in entries:
        size += _KEY_SIZE[key]
        if type(value) is int:
            size += _uint_size(value)
        elif type(value) is FixedBin:
            size += _bin_size(value.length)
        else:
            size += array_size(value)
    return size


def packet_size(entries: Sequence[Entry]) -> int:
    """Total packet bytes for a body made of `entries`."""
    return HEADER_SIZE + body_size(entries) + CRC_SIZE


def pack_array(array: np.ndarray, spec: Spec) -> dict[str, object]:
    """One array as the body carries it under spec (dtype, shape): raw C-order bytes."""
    dtype, shape = spec
    if array.size != math.prod(shape):
        raise ValueError(f"array of {array.size} values does not fit the shape {list(shape)}")
    return {"dtype": dtype, "shape": list(shape), "data": array.astype(dtype, copy=False).tobytes()}
