"""The ego process's counters, as its `ego_stop` event and the report read them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from nope.metrics import MatchCounts
from v2x.trust import Rejections


@dataclass
class EgoStats:
    received: int = 0  # samples on rx/**, own and garbage included
    received_bytes: int = 0
    decoded: int = 0
    decode_errors: int = 0
    own: int = 0
    pairs: int = 0
    overlap_correct: int = 0
    skipped: dict[str, int] = field(default_factory=dict)  # skipped pairs by reason
    ticks_skipped: int = 0  # world steps the ego was too late to observe
    counts: MatchCounts = field(default_factory=MatchCounts)
    tracker_s: float = 0.0  # the tracker's time in the ego process
    tracking_errors: int = 0
    verified: int = 0  # samples whose envelope passed every check (secured runs)
    rejections: Rejections = field(default_factory=Rejections)

    def as_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "received_bytes": self.received_bytes,
            "decoded": self.decoded,
            "decode_errors": self.decode_errors,
            "own": self.own,
            "pairs": self.pairs,
            "overlap_correct": self.overlap_correct,
            "skipped_pairs": dict(self.skipped),
            "ticks_skipped": self.ticks_skipped,
            "f1": self.counts.f1,
            "tracker_s": self.tracker_s,
            "tracking_errors": self.tracking_errors,
            "verified": self.verified,
            "rejected": dict(self.rejections.by_reason),
            "unknown_signers": dict(self.rejections.unknown_signers),
        }
