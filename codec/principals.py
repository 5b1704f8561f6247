"""Who is who in a secured run: the names its certificates carry.

Every process of a secured run holds an X.509 certificate from the run's certificate
authority (v2x.identity issues them). Its subject common name says who it is; Zenoh's
access control matches these names (`cert_common_names`), and a packet's signer must be
the vehicle that the packet's header names (codec.envelope). The names live here, in the
codec, because the codec's verifier reads them and the codec imports nothing from v2x.
"""

from __future__ import annotations

import re

ROUTER = "router"
CHANNEL = "channel"
_VEHICLE = re.compile(r"vehicle-(0|[1-9][0-9]{0,9})")
_EGO = re.compile(r"ego-(0|[1-9][0-9]{0,9})")


def vehicle_name(vehicle: int) -> str:
    """The common name of vehicle `vehicle`'s certificate, the only one that may sign its
    packets: "vehicle-3"."""
    if not 0 <= vehicle < 2**32:
        raise ValueError(f"vehicle id must be in [0, 2^32), got {vehicle}")
    return f"vehicle-{vehicle}"


def ego_name(ego: int) -> str:
    """The common name of ego process `ego`'s certificate (it receives, it never signs)."""
    if not 0 <= ego < 2**32:
        raise ValueError(f"ego id must be in [0, 2^32), got {ego}")
    return f"ego-{ego}"


def vehicle_of_name(name: str) -> int | None:
    """The vehicle id a common name certifies, or None when it names no vehicle."""
    match = _VEHICLE.fullmatch(name)
    if match is None or int(match.group(1)) >= 2**32:
        return None
    return int(match.group(1))
