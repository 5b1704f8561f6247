"""The high level's matrix products alone, at the model's own shapes.

bench.inference's compute bound divides the high level's matrix-product FLOPs by the
GFLOP/s of one large 1024^3 product. The model's own products are smaller: [2B x N x d] by
[d x 3d] projections, per-head [N x 32] by [32 x N] attention products, and the
consensus's [B x N x M x r] by [r x 1]. Small products run below a large one's rate, so
the bound is not reachable by any implementation that keeps this architecture and
torch's kernels. `products_alone` measures how far below: it records every linear and
matmul call of the encoder and the assignment on one batch, then replays them in order
on fresh operands of the same shapes and strides, with nothing else in between.
"""

from __future__ import annotations

import time
from typing import Any

# The calls that carry the matrix products, as torch dispatches them under inference mode
# (linear and matmul arrive whole; other builds may hand over their decompositions).
PRODUCT_OPS = ("linear", "matmul", "mm", "addmm", "bmm", "baddbmm")


def record_products(call) -> list[tuple[Any, list[Any]]]:
    """(op, [shape and stride of each tensor argument, or the argument]) of every matrix
    product call() makes, in order."""
    from torch import Tensor
    from torch.utils._python_dispatch import TorchDispatchMode

    recorded: list[tuple[Any, list[Any]]] = []

    class Recorder(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            if func.overloadpacket.__name__ in PRODUCT_OPS:
                layout = [(a.shape, a.stride()) if isinstance(a, Tensor) else a for a in args]
                recorded.append((func, layout))
            return func(*args, **(kwargs or {}))

    with Recorder():
        call()
    return recorded


def products_alone(model, data, pairs: int, min_seconds: float, peak_gflops: float) -> dict:
    """Time the high level's matrix products of `data` (a collated batch of `pairs`
    pairs) replayed alone; their pairs/s and their share of `peak_gflops`."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    with torch.inference_mode():
        graph = model.stack(data)
        n, m = int(data["ego_mask"].shape[1]), int(data["mate_mask"].shape[1])

        def high_level():
            model.assign(model.encode(graph), graph, n, m)

        replay = [
            (op, [torch.empty_strided(*a).normal_() if isinstance(a, tuple) else a for a in args])
            for op, args in record_products(high_level)
        ]

        def products():
            for op, args in replay:
                op(*args)

        with FlopCounterMode(display=False) as counter:
            products()
        flop = counter.get_total_flops()
        products()  # warm
        calls, began = 0, time.perf_counter()
        while time.perf_counter() - began < min_seconds or calls < 3:
            products()
            calls += 1
        seconds = (time.perf_counter() - began) / calls
    gflops = flop / seconds / 1e9
    return {
        "products": len(replay),
        "mflop_per_pair": flop / pairs / 1e6,
        "ms_per_batch": seconds * 1e3,
        "pairs_per_s": pairs / seconds,
        "gflops": gflops,
        "share_of_peak": gflops / peak_gflops,
    }
