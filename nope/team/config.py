"""How the ego reasons over its whole team: every default in one place."""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class TeamConfig:
    """The team layer's settings (nope.team); the pairwise tracks keep TrackerConfig's."""

    # Compute budget: teammate-to-teammate pairs the ego decides per frame, on top of its
    # own pairs with every teammate. At 10 Hz, 24 pairs per frame cost the ego 240 pairs/s
    # of matching; docs/team.md measures what a frame costs at 8, 16 and 32 vehicles.
    pairs_per_frame: int = 24
    # Of that budget, the share kept for exploration: pairs nothing predicts to overlap,
    # tried in turn, so that every pair of a team of N is tried every
    # N (N - 1) / 2 / (share * budget) frames (12 s for 16 vehicles at the defaults).
    exploration_share: float = 0.25
    # Two teammates are predicted to overlap when their team poses are this close: the
    # camera's range (the built-in world's detector sees to 80 m).
    overlap_range_m: float = 80.0
    # A loop whose composed error exceeds this chi-square (3 degrees of freedom, 99 %) is
    # inconsistent: one of its relative poses is wrong.
    cycle_chi2: float = 11.34
    # Huber's threshold (whitened units) in the team's pose graph: an edge that slips past
    # the cycle check pulls with a bounded force.
    robust_threshold: float = 2.8
    # Two rules keep look-alike alignments out of the graph; both were chosen on towns of
    # seeds apart from the bench's (6001-6009 at 8 vehicles, 6011-6013 at 16), as
    # docs/team.md tells. Fixes a confident track needs behind it to be an edge, unless
    # edges that have them join its ends and agree with it (nope.team.cycles.vouched):
    # there, tracks more than 5 m off had 5 to 7 fixes (10th to 90th percentile), right
    # ones 8 to 136.
    min_edge_fixes: int = 10
    # Negative evidence (nope.team.contradiction): a confident track whose pose puts at
    # least this many of one view's objects in the other's field of view, decided this
    # many times in a row without a fix it accepts, is contradicted and no longer an edge.
    # Availability / false-pose rate at 8 and 16 vehicles: 10 fixes and no such rule
    # 0.853 / 0.015 and 0.709 / 0; with it after 10 decisions 0.782 / 0 and 0.677 / 0.008;
    # after 20, 0.818 / 0.0003 and 0.699 / 0. (5 fixes and 10 decisions: 0.815 / 0.088.)
    contradiction_min_covisible: int = 3
    contradiction_frames: int = 20
    # A pose of the team's graph is given only while it is this certain. The graph's
    # covariances are optimistic (its edges share odometry noise, and long coasts drift
    # past their ellipses): with a track's 3 m, poses reached through others 5 to 6 m
    # off were given. Chosen on towns of `v2x bench team --seed 5100` and `--seed 3100`
    # (never the bench's default seeds): false-pose rate at 8 / 16 vehicles, 3 m:
    # 0 / 5.1 % and 19 / 1.5 %; 1.5 m: 0 / 1.7 % and 9.1 / 0 %, with the same
    # availability (0.608 / 0.503 and 0.848 / 0.749); 1 m: 0 / 0 and 6.2 / 0 %, but
    # availability 0.719 instead of 0.749 at 16 vehicles on the second.
    max_position_sigma_m: float = 1.5
    max_yaw_sigma_deg: float = 15.0

    def validate(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name in ("pairs_per_frame", "min_edge_fixes", "contradiction_min_covisible"):
                if value < 0:
                    raise ValueError(f"team.{field.name} must be >= 0, got {value}")
            elif field.name == "exploration_share":
                if not 0 <= value <= 1:
                    raise ValueError(f"team.exploration_share must be in [0, 1], got {value}")
            elif not value > 0:
                raise ValueError(f"team.{field.name} must be > 0, got {value}")
