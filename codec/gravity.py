"""The sender's declared up direction on the wire: one fixed 4-byte record (docs/wire-format.md,
section 4.5).

    up_x float16, up_y float16

little-endian (`struct` format "<ee"), carried as one msgpack bin under the body key "up"
when header flag GRAVITY is set: the world's up direction in the sender's frame, as its IMU
measures it (nope.gravity). up_z is not sent: the vector has unit length and points up, so
up_z = sqrt(1 - up_x^2 - up_y^2). float16 keeps the tilt to about 0.002 degrees near level.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from nope.gravity import MAX_TILT_DEG, up_problem

UP_RECORD = struct.Struct("<ee")
UP_BYTES = UP_RECORD.size  # 4
MAX_HORIZONTAL = math.sin(math.radians(MAX_TILT_DEG))  # |(up_x, up_y)| of the steepest tilt


def pack_up(up: np.ndarray) -> bytes:
    """The record for unit `up` [3]; ValueError when it is not one a decoder accepts."""
    problem = up_problem(up)
    if problem is not None:
        raise ValueError(problem)
    record = UP_RECORD.pack(float(up[0]), float(up[1]))
    if isinstance(unpack_up(record), str):  # rounding pushed it past the steepest tilt
        raise ValueError(f"declared up tilts more than {MAX_TILT_DEG:g} degrees after rounding")
    return record


def unpack_up(record: object) -> np.ndarray | str:
    """The unit up vector [3] in a received "up" value, or a string saying why it is invalid."""
    if type(record) is not bytes:
        return f"'up' must be binary, got {type(record).__name__}"
    if len(record) != UP_BYTES:
        return f"'up' has {len(record)} bytes, the record has {UP_BYTES}"
    x, y = UP_RECORD.unpack(record)
    if not (math.isfinite(x) and math.isfinite(y)):
        return "declared up contains NaN or inf"
    horizontal = math.hypot(x, y)
    if horizontal > MAX_HORIZONTAL:
        return f"declared up tilts more than {MAX_TILT_DEG:g} degrees from the frame's z axis"
    return np.array([x, y, math.sqrt(1.0 - horizontal * horizontal)])
