"""The sender's odometry on the wire: one fixed 44-byte record (docs/wire-format.md, 4.3).

    reference_step uint32, step uint32, then 9 float32: x, y, yaw, and the upper triangle
    of the symmetric (x, y, yaw) covariance, row by row: xx, xy, xyaw, yy, yyaw, yawyaw

all little-endian (`struct` format "<II9f"), carried as one msgpack bin under the body key
"odo" when header flag ODOMETRY is set. The record has a fixed length, so the packet's size
does not depend on the values and budgets are predictable.

The covariance rule is shared by both sides: the encoder refuses to send what the decoder
would refuse, so every packet it writes decodes. See `covariance_problem`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np

from nope.odometry import Odometry

ODOMETRY_RECORD = struct.Struct("<II9f")
ODOMETRY_BYTES = ODOMETRY_RECORD.size  # 44
UINT32_MAX = 0xFFFFFFFF
FLOAT32_SMALLEST_NORMAL = 2.0**-126  # about 1.2e-38
# Covariance entries in wire order: (row, column) of the upper triangle, row by row.
UPPER_TRIANGLE = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
# The correlation matrix of a received covariance may have an eigenvalue down to minus
# this (float32 rounding of a valid covariance moves them by less than 2^-21.7; section 4.3).
CORRELATION_TOLERANCE = 2.0**-20


def covariance_problem(upper: Sequence[float]) -> str | None:
    """Why the symmetric 3 x 3 covariance with this upper triangle (xx, xy, xyaw, yy, yyaw,
    yawyaw; finite floats) is not one, or None when it is.

    The rule (docs/wire-format.md, 4.3): every variance >= 0; a zero variance has zero
    covariances in its row; and the correlation matrix R (unit diagonal, r_ij = c_ij /
    sqrt(c_ii c_jj), 0 where a variance is 0) has no eigenvalue at or below
    -CORRELATION_TOLERANCE, i.e. R + CORRELATION_TOLERANCE * I is positive definite, which
    Sylvester's criterion tests with two leading minors. Plain float64 arithmetic, no numpy
    call: products of finite float32 values cannot overflow, and NaN fails every test.
    """
    xx, xy, xt, yy, yt, tt = upper
    if not (xx >= 0 and yy >= 0 and tt >= 0):
        return f"negative variance on the covariance's diagonal ({xx!r}, {yy!r}, {tt!r})"
    if (
        (xx == 0 and (xy != 0 or xt != 0))
        or (yy == 0 and (xy != 0 or yt != 0))
        or (tt == 0 and (xt != 0 or yt != 0))
    ):
        return "a zero variance with a non-zero covariance in its row"
    # sqrt(a) * sqrt(b), not sqrt(a * b): the product of two tiny float64 variances can
    # underflow to 0, theirs cannot (and a non-zero covariance has positive variances here)
    r_xy = xy / (math.sqrt(xx) * math.sqrt(yy)) if xy else 0.0
    r_xt = xt / (math.sqrt(xx) * math.sqrt(tt)) if xt else 0.0
    r_yt = yt / (math.sqrt(yy) * math.sqrt(tt)) if yt else 0.0
    a = 1.0 + CORRELATION_TOLERANCE  # the diagonal of R + tolerance * I
    minor2 = a * a - r_xy * r_xy
    minor3 = a * (minor2 - r_xt * r_xt - r_yt * r_yt) + 2.0 * r_xy * r_xt * r_yt
    if not (minor2 > 0 and minor3 > 0):
        return "the covariance is not positive semi-definite"
    return None


def _step(name: str, value: object) -> int:
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        if 0 <= value <= UINT32_MAX:
            return int(value)
    raise ValueError(f"odometry {name} must be an integer in [0, 2**32), got {value!r}")


def pack_odometry(odometry: Odometry) -> bytes:
    """The 44-byte record for `odometry`; ValueError if it is not one a decoder accepts.

    The covariance must be symmetric to 1e-6 of its largest entry and pass
    `covariance_problem` as given (each off-diagonal entry taken as the mean of the two
    mirror entries, each variance below 2^-126 as 2^-126). The pose and the upper triangle
    are then rounded to float32, a variance below 2^-126 going as 0 together with its row;
    the rounded values must pass `covariance_problem` too, which a valid covariance always
    does (docs/wire-format.md, 4.3).
    """
    if not isinstance(odometry, Odometry):
        raise ValueError(f"odometry must be a nope.odometry.Odometry, got {odometry!r}")
    reference_step = _step("reference_step", odometry.reference_step)
    step = _step("step", odometry.step)
    if reference_step > step:
        raise ValueError(f"odometry reference_step {reference_step} is after its step {step}")
    pose = np.asarray(odometry.pose, dtype=np.float64)
    covariance = np.asarray(odometry.covariance, dtype=np.float64)
    if pose.shape != (3,) or covariance.shape != (3, 3):
        raise ValueError("odometry pose must be [3] (x, y, yaw) and covariance [3 x 3]")
    # Python floats from here: a handful of scalars is faster without numpy calls.
    x, y, yaw = pose.tolist()
    (xx, xy, xt), (yx, yy, yt), (tx, ty, tt) = covariance.tolist()
    entries = (x, y, yaw, xx, xy, xt, yx, yy, yt, tx, ty, tt)
    if not all(map(math.isfinite, entries)):
        raise ValueError("odometry pose and covariance must be finite")
    asymmetry = max(abs(xy - yx), abs(xt - tx), abs(yt - ty))
    if asymmetry > 1e-6 * max(map(abs, entries[3:])):
        raise ValueError(f"odometry covariance is not symmetric (off by {asymmetry:.3g})")
    upper = [xx, (xy + yx) / 2, (xt + tx) / 2, yy, (yt + ty) / 2, tt]
    # A variance below float32's normal range (float64 noise around 0 included) would lose
    # its relative precision in float32, so that its row could fail the rule. It is judged
    # as if it were that bound, which a valid covariance's row must then respect, and goes
    # as 0 with its row: zeroing a row and column keeps a covariance one.
    negligible = [abs(v) < FLOAT32_SMALLEST_NORMAL for v in (xx, yy, tt)]
    if any(negligible):
        judged = upper.copy()
        for i, diagonal in enumerate((0, 3, 5)):
            if negligible[i]:
                judged[diagonal] = FLOAT32_SMALLEST_NORMAL
        problem = covariance_problem(judged)
        upper = [
            0.0 if negligible[i] or negligible[j] else value
            for (i, j), value in zip(UPPER_TRIANGLE, upper)
        ]
    else:
        problem = covariance_problem(upper)  # the covariance as given, in float64
    if problem is not None:
        raise ValueError(f"odometry covariance refused: {problem}")
    try:  # struct rounds each double to the nearest float32, as numpy's astype does
        record = ODOMETRY_RECORD.pack(reference_step, step, x, y, yaw, *upper)
    except OverflowError:  # rounds beyond float32's largest value
        record = b""
    sent = ODOMETRY_RECORD.unpack(record)[2:] if record else [math.inf]
    if not all(map(math.isfinite, sent)):  # (a mean of two huge entries can be inf)
        raise ValueError("odometry pose or covariance is beyond the float32 range")
    problem = covariance_problem(sent[3:])  # what the receiver will judge
    if problem is not None:
        raise ValueError(f"odometry covariance refused after rounding to float32: {problem}")
    return record


def unpack_odometry(record: object) -> Odometry | str:
    """The Odometry in a received "odo" value, or a string saying why it is invalid.

    pose [3] and covariance [3 x 3] are new float64 arrays holding the float32 values
    exactly; the covariance is exactly symmetric.
    """
    if type(record) is not bytes:
        return f"'odo' must be binary, got {type(record).__name__}"
    if len(record) != ODOMETRY_BYTES:
        return f"'odo' has {len(record)} bytes, the record has {ODOMETRY_BYTES}"
    reference_step, step, x, y, yaw, xx, xy, xt, yy, yt, tt = ODOMETRY_RECORD.unpack(record)
    if reference_step > step:
        return f"odometry reference_step {reference_step} is after its step {step}"
    if not all(map(math.isfinite, (x, y, yaw, xx, xy, xt, yy, yt, tt))):
        return "odometry contains NaN or inf"
    problem = covariance_problem((xx, xy, xt, yy, yt, tt))
    if problem is not None:
        return f"odometry: {problem}"
    covariance = np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])
    return Odometry(reference_step, step, np.array([x, y, yaw]), covariance)
