"""The sender's declared sensor noise on the wire: one fixed 4-byte record (docs/wire-format.md,
section 4.4).

    depth_rel_sigma float16, bearing_sigma_deg float16

little-endian (`struct` format "<ee"), carried as one msgpack bin under the body key "noise"
when header flag NOISE is set. float16 keeps three significant digits, more than any
declaration of a sensor's error means, for 4 bytes; the record's length never depends on
its values, so budgets stay predictable.
"""

from __future__ import annotations

import struct

from nope.sensor_noise import SensorNoise

NOISE_RECORD = struct.Struct("<ee")
NOISE_BYTES = NOISE_RECORD.size  # 4


def pack_noise(noise: SensorNoise) -> bytes:
    """The record for `noise`; ValueError when it, or its float16 rounding, is not valid."""
    if not isinstance(noise, SensorNoise):
        raise ValueError(f"noise must be a nope.sensor_noise.SensorNoise, got {noise!r}")
    problem = noise.problem()
    if problem is None:
        record = NOISE_RECORD.pack(noise.depth_rel_sigma, noise.bearing_sigma_deg)
        problem = SensorNoise(*NOISE_RECORD.unpack(record)).problem()  # what the receiver reads
    if problem is not None:
        raise ValueError(problem)
    return record


def unpack_noise(record: object) -> SensorNoise | str:
    """The SensorNoise in a received "noise" value, or a string saying why it is invalid."""
    if type(record) is not bytes:
        return f"'noise' must be binary, got {type(record).__name__}"
    if len(record) != NOISE_BYTES:
        return f"'noise' has {len(record)} bytes, the record has {NOISE_BYTES}"
    noise = SensorNoise(*NOISE_RECORD.unpack(record))
    return noise.problem() or noise
