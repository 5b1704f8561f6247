"""The ego reasons over its whole team: teammates matched with one another, one pose graph.

Pure library code, on nope.tracking: no clock, no I/O, neither the codec nor the emulator.
nope.team.team is the ego's side (TeamEgo); docs/team.md is the user documentation.

- nope.team.edges: a relative pose between two members, and chains of them;
- nope.team.cycles: the cycle check that removes edges inconsistent around loops;
- nope.team.pose_graph: the GTSAM pose graph that gives every reachable teammate a pose;
- nope.team.schedule: which teammate pairs the ego decides per frame, under a budget.
"""

from nope.team.config import TeamConfig
from nope.team.cycles import CycleCheck, check_cycles
from nope.team.edges import DIRECT, RELAYED, Edge
from nope.team.pose_graph import TeamPose, solve
from nope.team.schedule import PairSchedule
from nope.team.team import TeamEgo, TeamFrame, direct_edges

__all__ = [
    "DIRECT",
    "RELAYED",
    "CycleCheck",
    "Edge",
    "PairSchedule",
    "TeamConfig",
    "TeamEgo",
    "TeamFrame",
    "TeamPose",
    "check_cycles",
    "direct_edges",
    "solve",
]
