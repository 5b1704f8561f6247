"""The camera's two visibility tests, compiled with numba (plain loops over objects).

v2x.world.sensor decides what a camera sees; these are the two tests it runs on every
nearby object, at every step, for every vehicle and for the ego's ground truth of every
teammate. As numpy they were arrays of [K x 25 x K] and [K x B x 2] built for a few dozen
objects, 0.24 and 0.15 ms a call, half of a detection's cost. Compiled, each is a few
microseconds. The arithmetic is the numpy version's, operation for operation (no fused
multiply-add, no reordering: numba leaves fastmath off), so worlds are unchanged bit for
bit. Cached on disk (cache=True): a new process loads them instead of compiling.
"""

from __future__ import annotations

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True)

NEARER_M = 0.3  # an object hides another only if it is this much nearer to the camera


@jit
def occluded_fraction(boxes, distance, samples):
    """[K] share of each image box [K x (u0, v0, u1, v1)] covered by the boxes of objects
    at least NEARER_M nearer (distance [K]), on a samples x samples grid of box points."""
    k = len(boxes)
    out = np.zeros(k)
    for i in range(k):
        covered = 0
        for a in range(samples):
            u = boxes[i, 0] + ((a + 0.5) / samples) * (boxes[i, 2] - boxes[i, 0])
            for b in range(samples):
                v = boxes[i, 1] + ((b + 0.5) / samples) * (boxes[i, 3] - boxes[i, 1])
                for j in range(k):
                    if (
                        distance[j] < distance[i] - NEARER_M
                        and boxes[j, 0] <= u <= boxes[j, 2]
                        and boxes[j, 1] <= v <= boxes[j, 3]
                    ):
                        covered += 1
                        break
        out[i] = covered / (samples * samples)
    return out


@jit
def segments_blocked(start, ends, boxes):
    """[K] bool: does the ground segment start [2] -> ends[k] cross any axis-aligned box
    [B x (x0, y0, x1, y1, ...)]? The slab test: the segment's entry into the box (the
    later of its entries into the two slabs) comes before its exit, after its start and
    before its end."""
    blocked = np.zeros(len(ends), np.bool_)
    for k in range(len(ends)):
        dx, dy = ends[k, 0] - start[0], ends[k, 1] - start[1]
        dx = 1e-9 if abs(dx) < 1e-9 else dx
        dy = 1e-9 if abs(dy) < 1e-9 else dy
        for b in range(len(boxes)):
            tx0, tx1 = (boxes[b, 0] - start[0]) / dx, (boxes[b, 2] - start[0]) / dx
            ty0, ty1 = (boxes[b, 1] - start[1]) / dy, (boxes[b, 3] - start[1]) / dy
            enter = max(min(tx0, tx1), min(ty0, ty1))
            leave = min(max(tx0, tx1), max(ty0, ty1))
            if enter <= leave and leave > 0 and enter < 1:
                blocked[k] = True
                break
    return blocked


def warm() -> None:
    """Compile (or load from the cache) both kernels for the argument types the sensor
    passes, before processes that need them start."""
    box = np.array([[0.0, 0.0, 1.0, 1.0]])
    occluded_fraction(box, np.ones(1), 5)
    segments_blocked(np.zeros(2), np.ones((1, 2)), np.array([[0.0, 0.0, 1.0, 1.0, 1.0]]))
