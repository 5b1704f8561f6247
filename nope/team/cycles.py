"""The cycle check: relative poses must agree around every loop of the team's graph.

A single pairwise track cannot tell a look-alike's alignment from the truth when both are
self-consistent over time. Around a loop, though, the relative poses compose to the
identity when all of them are right: ego -> A -> B -> ego. Each loop's composed error,
whitened by its first-order covariance (nope.team.edges.compose_walk), is a chi-square of
3 degrees of freedom; above `cycle_chi2` the loop is inconsistent and one of its edges is
wrong.

Which one: the loops checked are the fundamental cycles of a spanning tree that follows the
most certain edges (one loop per edge outside the tree). Every loop votes: each of its
edges gains a vote against it when the loop is inconsistent and one for it when it is
consistent. The edge with the most votes against, net, is removed; ties go against an edge
between two teammates before one of the ego's own, then against the one with fewer fixes
behind it. The tree and its loops are then rebuilt, until every loop agrees. A wrong edge
on a lone loop has no consistent loop to clear the others, so the tie rule alone picks it:
such a removal is a guess the report counts with the others.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from dataclasses import dataclass

import gtsam
import numpy as np

from nope.team.edges import DIRECT, Edge, compose_walk


@dataclass(frozen=True)
class SpanningTree:
    """Parent links of a shortest-path forest: node -> (parent, index of the edge)."""

    parent: dict[int, tuple[int, int] | None]
    depth: dict[int, int]

    def path_up(self, node: int) -> list[int]:
        """Edge indices from `node` up to its root."""
        out = []
        while (link := self.parent[node]) is not None:
            node, index = link
            out.append(index)
        return out


def edge_weight(edge: Edge) -> float:
    """How uncertain an edge is: the trace of its position covariance (m^2)."""
    return float(np.trace(edge.covariance[:2, :2]))


def spanning_tree(edges: list[Edge], roots: list[int]) -> SpanningTree:
    """The most certain paths (Dijkstra on `edge_weight`) from the first of `roots` that
    reaches each node; nodes no root reaches start trees of their own, smallest first."""
    adjacent: dict[int, list[int]] = defaultdict(list)
    for index, edge in enumerate(edges):
        adjacent[edge.a].append(index)
        adjacent[edge.b].append(index)
    parent: dict[int, tuple[int, int] | None] = {}
    depth: dict[int, int] = {}
    for root in [*roots, *sorted(adjacent)]:
        if root in parent:
            continue
        parent[root], depth[root] = None, 0
        queue = [(0.0, root)]
        done = set()
        cost = {root: 0.0}
        while queue:
            distance, node = heapq.heappop(queue)
            if node in done:
                continue
            done.add(node)
            for index in adjacent[node]:
                other = edges[index].joins(node)
                if other in done or (other in parent and other not in cost):
                    continue  # settled, or in an earlier tree
                candidate = distance + edge_weight(edges[index])
                if candidate < cost.get(other, np.inf):
                    cost[other] = candidate
                    parent[other], depth[other] = (node, index), depth[node] + 1
                    heapq.heappush(queue, (candidate, other))
    return SpanningTree(parent, depth)


def fundamental_cycles(edges: list[Edge], roots: list[int]) -> list[tuple[int, list[int]]]:
    """One loop per edge outside the spanning tree: (start node, edge indices in walking
    order), closing back at the start."""
    tree = spanning_tree(edges, roots)
    in_tree = {link[1] for link in tree.parent.values() if link is not None}
    loops = []
    for index, edge in enumerate(edges):
        if index in in_tree:
            continue
        up_a, up_b = tree.path_up(edge.a), tree.path_up(edge.b)
        # Drop the shared part above the lowest common ancestor.
        while up_a and up_b and up_a[-1] == up_b[-1]:
            up_a.pop()
            up_b.pop()
        # a -> ... -> ancestor -> ... -> b -> a
        loops.append((edge.a, [*up_a, *reversed(up_b), index]))
    return loops


def loop_chi2(start: int, walk: list[Edge]) -> float:
    """The whitened squared error of a loop that should compose to the identity."""
    total, covariance, end = compose_walk(start, walk)
    if end != start:
        raise ValueError("the walk does not close")
    error = gtsam.Pose2.Logmap(total)
    return float(error @ np.linalg.solve(covariance, error))


@dataclass(frozen=True)
class CycleCheck:
    """What the cycle check kept and removed."""

    kept: list[Edge]
    removed: list[Edge]
    loops: int  # loops checked before the first removal
    inconsistent: int  # of them, inconsistent


def check_cycles(edges: list[Edge], roots: list[int], chi2_bound: float) -> CycleCheck:
    """Remove edges until every loop agrees within `chi2_bound` (the module's rule)."""
    kept, removed = list(edges), []
    loops = inconsistent = None
    while True:
        against: dict[int, int] = defaultdict(int)
        suspects: set[int] = set()  # the edges of inconsistent loops
        cycles = fundamental_cycles(kept, roots)
        bad = 0
        for start, walk in cycles:
            wrong = loop_chi2(start, [kept[i] for i in walk]) > chi2_bound
            if wrong:
                bad += 1
                suspects.update(walk)
            for index in walk:
                against[index] += 1 if wrong else -1
        if loops is None:
            loops, inconsistent = len(cycles), bad
        if not suspects:
            return CycleCheck(kept, removed, loops, inconsistent)
        worst = max(
            suspects,
            key=lambda i: (against[i], kept[i].source != DIRECT, -kept[i].support, -i),
        )
        removed.append(kept.pop(worst))


def vouched(edge: Edge, trusted: list[Edge], chi2_bound: float) -> bool:
    """Do `trusted` edges already join the ends of `edge`, along a path that agrees with it
    within `chi2_bound`? The path is the most certain one; a loop of this edge and trusted
    ones only is a check of this edge alone, where two doubtful edges could agree with
    each other (two vehicles that see the same look-alike)."""
    tree = spanning_tree(trusted, [edge.a])
    if edge.b not in tree.parent or edge.a == edge.b:
        return False
    up = tree.path_up(edge.b)  # edge indices from b up to its root
    node = edge.b
    for index in up:
        node = trusted[index].joins(node)
    if node != edge.a:
        return False  # b's tree has another root: nothing trusted joins it to a
    walk = [trusted[index] for index in reversed(up)]  # a -> ... -> b
    return loop_chi2(edge.a, [*walk, edge]) <= chi2_bound
