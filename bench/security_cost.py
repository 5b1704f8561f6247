"""What security costs, for `bench.security`: sealing and opening real packets, the
envelope's bytes, and the share of arriving pairs the ego scores with it on and off.
"""

from __future__ import annotations

import gc
import tempfile
import time
from collections import defaultdict
from typing import Any

import numpy as np

from bench.security_runs import RATE_BPS, SEED, RunResult

SHARE_BAR = 0.99  # the secured scored share, relative to the insecure one


def cost(quick: bool) -> dict[str, Any]:
    """Signer.seal and Verifier.open in microseconds, and the envelope's bytes, over real
    packets: vehicles 0..4 of the default world at their auto budget for 5 (less the
    envelope, as a vehicle does), each at 10 Hz with its certificate once a second."""
    import codec
    from codec.envelope import Verifier, envelope_overhead
    from codec.principals import vehicle_name
    from v2x.identity import issue
    from v2x.shaper import auto_budget
    from v2x.trust import CERTIFICATE_PERIOD_S, signer_for
    from v2x.world import World

    vehicles = 5
    steps = 20 if quick else 80  # observations per vehicle
    repeats = 5  # each observation sent with this many seqs: 500 / 2000 packets
    budget = auto_budget(RATE_BPS, 10.0, vehicles)
    with tempfile.TemporaryDirectory(prefix="v2x-security-cost-") as keys:
        store = issue(keys, range(vehicles), [0])
        signers = [signer_for(keys, v) for v in range(vehicles)]
        verifier = Verifier(store.ca_certificate())
        der = store.certificate_der(vehicle_name(0))
    world = World(None, SEED)
    graphs: list[list[Any]] = [[] for _ in range(vehicles)]
    for _ in range(steps):
        world.step()
        for v in range(vehicles):
            graphs[v].append((world.observe(v).graph, world.odometry(v)))
    t0 = time.time_ns()  # the certificates are valid from now
    seal_us: dict[str, list[float]] = defaultdict(list)
    open_us: dict[str, list[float]] = defaultdict(list)
    overhead: dict[str, list[int]] = defaultdict(list)
    packet_bytes = []
    first_seen: set[int] = set()
    gc.collect()
    gc.disable()  # the timings are OpenSSL's and the envelope's, not the collector's
    try:
        for tick in range(steps * repeats):
            now = t0 + tick * 100_000_000  # 10 Hz
            for v in range(vehicles):
                graph, odometry = graphs[v][tick % steps]
                signer = signers[v]
                packet = codec.encode(
                    graph,
                    budget=budget - signer.overhead(now),
                    sender_id=v,
                    seq=tick,
                    timestamp_ns=now,
                    odometry=odometry,
                )
                kind = "certificate" if signer.certificate_due(now) else "digest"
                start = time.perf_counter_ns()
                sealed = signer.seal(packet, now)
                seal_us[kind].append((time.perf_counter_ns() - start) / 1e3)
                start = time.perf_counter_ns()
                verifier.open(sealed, now + 30_000_000, sender=v)
                spent = (time.perf_counter_ns() - start) / 1e3
                if kind == "certificate" and v not in first_seen:
                    first_seen.add(v)
                    open_us["first certificate"].append(spent)  # the chain is checked once
                else:
                    open_us[kind].append(spent)
                overhead[kind].append(len(sealed) - len(packet))
                packet_bytes.append(len(sealed))
    finally:
        gc.enable()

    def stats(values: list[float]) -> dict[str, Any]:
        v = np.asarray(values)
        return {
            "count": int(v.size),
            "median_us": float(np.median(v)),
            "p95_us": float(np.percentile(v, 95)),
            "mean_us": float(v.mean()),
        }

    every = [x for k in overhead for x in overhead[k]]
    per_second = CERTIFICATE_PERIOD_S * 10  # packets per certificate at 10 Hz
    computed_mean = ((per_second - 1) * envelope_overhead(None) + envelope_overhead(len(der))) / (
        per_second
    )
    return {
        "packets": len(packet_bytes),
        "vehicles": vehicles,
        "budget_bytes": budget,
        "sealed_bytes_mean": float(np.mean(packet_bytes)),
        "seal": {k: stats(v) for k, v in seal_us.items()},
        "seal_all": stats([x for v in seal_us.values() for x in v]),
        "open": {k: stats(v) for k, v in open_us.items()},
        "open_all": stats([x for v in open_us.values() for x in v]),
        "envelope_bytes": {
            "digest": envelope_overhead(None),
            "certificate": envelope_overhead(len(der)),
            "certificate_der": len(der),
            "mean_measured": float(np.mean(every)),
            "mean_at_one_certificate_per_second": computed_mean,
            "per_second_per_vehicle": 10 * computed_mean,
            "share_of_budget": computed_mean / budget,
        },
    }


def share_runs(results: dict[str, RunResult]) -> dict[str, Any]:
    """Scored share with security on and off, from the two unattacked runs' reports."""
    out: dict[str, Any] = {}
    if not {"share-secured", "share-insecure"} <= set(results):
        return {"ratio": None, "pass": None}  # not run (--runs)
    for name in ("share-secured", "share-insecure"):
        report = results[name].report
        skipped = sum(report["ego"]["skipped_pairs"].values())
        pairs = report["ego"]["pairs"]
        out[name] = {
            "pairs": pairs,
            "skipped": skipped,
            "skipped_by_reason": report["ego"]["skipped_pairs"],
            "share": pairs / max(1, pairs + skipped),
            "latency_p50_ms": report["latency_ms"]["p50"],
            "exit_status": results[name].status,
            "security": report.get("security"),
            "cpu_s": report["cpu_s"],
        }
    secured, insecure = out["share-secured"]["share"], out["share-insecure"]["share"]
    ratio = secured / insecure if insecure else None
    out["ratio"] = ratio
    out["pass"] = ratio is not None and ratio >= SHARE_BAR
    return out
