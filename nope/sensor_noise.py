"""A sensor's position noise as data: what a sender declares, and what the matcher then assumes.

A monocular detector places an object along its viewing ray by an estimated depth, so its
error is mostly along the ray, a share of the range, and small across it (nope.geometry's
noise model). How large both are differs per camera, per depth network and per scene: a
matcher that assumes one fixed level rejects true matches of a noisier sensor and admits
look-alikes of a sharper one. So each graph may carry its sensor's `SensorNoise`, the
sender declares it in the packet (codec, docs/wire-format.md), and the geometric matcher
and the pose fit use each side's own (`with_noise`). A graph that declares nothing is
assumed to have nope.geometry.default_conf's noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

# What a declaration may say: a share of range up to 100 %, and a bearing error up to
# 10 degrees; a zero would make a match's covariance singular along the ray.
DEPTH_REL_SIGMA_RANGE = (1e-3, 1.0)
BEARING_SIGMA_DEG_RANGE = (1e-3, 10.0)


@dataclass(frozen=True)
class SensorNoise:
    """One standard deviation of a sensor's position error."""

    depth_rel_sigma: float  # along the viewing ray, as a share of the range
    bearing_sigma_deg: float  # across the viewing ray, an angle

    def problem(self) -> str | None:
        """Why this is not a valid declaration, or None when it is."""
        for name, (lo, hi) in (
            ("depth_rel_sigma", DEPTH_REL_SIGMA_RANGE),
            ("bearing_sigma_deg", BEARING_SIGMA_DEG_RANGE),
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                return f"declared noise {name} must be within [{lo:g}, {hi:g}], got {value!r}"
        return None

    def conf(self) -> dict[str, float]:
        """The nope.geometry settings this noise stands for."""
        return {
            "depth_rel_sigma": self.depth_rel_sigma,
            "bearing_sigma_deg": self.bearing_sigma_deg,
        }


def with_noise(conf: dict[str, Any] | None, noise: SensorNoise | None) -> dict[str, Any]:
    """nope.geometry settings `conf` with a side's declared noise in place of the assumed."""
    return {**(conf or {}), **(noise.conf() if noise is not None else {})}
