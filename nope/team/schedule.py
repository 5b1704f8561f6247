"""Which teammate-to-teammate pairs the ego decides in a frame, under a compute budget.

The ego always decides its own pair with every teammate. A team of N also has
N' (N' - 1) / 2 pairs of teammates (N' = N - 1), 105 at N = 16: more than the ego can match
at 10 Hz beside its own (docs/team.md measures the cost). Each frame it decides at most
`pairs_per_frame` of them, in this order:

1. pairs with a live track, oldest decided first: a track needs fixes to stay confident;
2. pairs the team's poses predict to overlap (both teammates have a pose, and they are
   within `overlap_range_m`), oldest decided first, then nearest;
3. exploration: every other pair in turn, round robin, so that a pair nothing predicts is
   still tried every so often. `exploration_share` of the budget is kept for it whenever
   such pairs exist, and it also takes what the first two leave.

A pair is written (a, b) with a < b: the ego matches b's graph against a's and tracks b in
a's frame (nope.team.team).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from nope.team.config import TeamConfig

Pair = tuple[int, int]


def all_pairs(members: Iterable[int]) -> list[Pair]:
    ordered = sorted(set(members))
    return [(a, b) for i, a in enumerate(ordered) for b in ordered[i + 1 :]]


class PairSchedule:
    """The policy above, with what it remembers: when each pair was last decided."""

    def __init__(self, conf: TeamConfig) -> None:
        self.conf = conf
        self._last: dict[Pair, int] = {}
        self._cursor = 0  # exploration's place in the round robin

    def choose(
        self,
        step: int,
        present: Iterable[int],
        tracked: Iterable[Pair],
        positions: dict[int, np.ndarray],
        budget: int | None = None,
    ) -> list[Pair]:
        """The pairs to decide at `step`: of the teammates `present` (a packet of this
        step), with live tracks on `tracked`, and `positions` [2] in the ego frame of the
        teammates with a team pose. `budget` (at most the conf's) may lower this frame's."""
        budget = (
            self.conf.pairs_per_frame if budget is None else min(budget, self.conf.pairs_per_frame)
        )
        candidates = all_pairs(present)
        if budget == 0 or not candidates:
            return []
        live = set(tracked)
        never = -(10**9)

        def last(pair: Pair) -> int:
            return self._last.get(pair, never)

        distance = {p: self._predicted(p, positions) for p in candidates if p not in live}
        first = sorted((p for p in candidates if p in live), key=last)
        predicted = sorted(
            (p for p, d in distance.items() if d is not None), key=lambda p: (last(p), distance[p])
        )
        rest = [p for p, d in distance.items() if d is None]
        explore = min(len(rest), math.ceil(self.conf.exploration_share * budget))
        chosen = (first + predicted)[: budget - explore]
        chosen += self._explore(rest, budget - len(chosen), exclude=set(chosen))
        for pair in chosen:
            self._last[pair] = step
        return chosen

    def _predicted(self, pair: Pair, positions: dict[int, np.ndarray]) -> float | None:
        """The predicted distance of the pair (m) when it is within range, else None."""
        a, b = pair
        if a not in positions or b not in positions:
            return None
        distance = float(np.linalg.norm(positions[a] - positions[b]))
        return distance if distance <= self.conf.overlap_range_m else None

    def _explore(self, rest: list[Pair], count: int, exclude: set[Pair]) -> list[Pair]:
        """`count` pairs of `rest` in round-robin order."""
        pool = [p for p in rest if p not in exclude]
        if count <= 0 or not pool:
            return []
        start = self._cursor % len(pool)
        taken = (pool[start:] + pool[:start])[:count]
        self._cursor = start + len(taken)
        return taken

    def forget(self, member: int) -> None:
        """A teammate left: its pairs start afresh."""
        self._last = {p: s for p, s in self._last.items() if member not in p}
