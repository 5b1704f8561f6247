"""Emulation sweep: N vehicles on one shared 7.2 Mbit/s channel, a fixed budget against auto.

    python -m bench.emulation_sweep --out DIR [--quick] [--vehicles 2,4,8,16,32]
                                    [--duration 10] [--fixed-budget 16384] [--checkpoint CKPT]
                                    [--alternatives N]

For each N (default 2, 4, 8, 16, 32; --quick: 2 and 4 for 5 s) and each budget policy (a
fixed --fixed-budget bytes per packet, and `auto`: the share of the channel each of the N
vehicles may use at 10 Hz), one `v2x emulate` run: N vehicle processes at 10 Hz, the
channel process (shared mode, 7.2 Mbit/s, tail drop) and one ego (vehicle 0) running NOPE
on every teammate packet it receives. The run is a subprocess, `python -m v2x emulate ...
--report FILE`, and everything below comes from its report:

- delivered ratio: channel.delivered_packets / channel.offered_packets;
- latency p99: capture to arrival at the ego (latency_ms.p99);
- age of information p50 (age_of_information_ms.p50): now minus the capture time of the
  newest packet the ego holds from a teammate, sampled on a 10 ms grid;
- the ego's F1 (None when no true correspondence arrived: small fleets may share no
  object) and median position error (ego.f1, ego.pe_median_m);
- mean packet bytes offered and the budget the vehicles used.

More than 24 vehicles need a larger world: when N exceeds the default 24 connected
vehicles every run of the sweep uses a world configuration with enough of them (so all N
see the same world). Without --checkpoint the shipped model, else an untrained NOPE (the
figures then show the channel, not the method). A run that fails or times out is recorded
with its error. Writes DIR/emulation_sweep.json, DIR/emulation_sweep.png and each run's
report and log under DIR/runs/.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from v2x.world import WorldConfig

VEHICLES = (2, 4, 8, 16, 32)
QUICK_VEHICLES = (2, 4)
FIXED_BUDGET = 16384  # bytes: comfortable for a few vehicles, an overload for many
RATE_MBPS = 7.2
# The world's default fleet; larger sweeps run on a world config of their own (printed).
DEFAULT_CONNECTED = WorldConfig().connected_vehicles
EMULATOR = [sys.executable, "-m", "v2x", "emulate"]


def checkpoint_for(args, directory: Path) -> tuple[str, str]:
    """(path, description) of the model the ego runs."""
    from nope.checkpoint import DEFAULT_CHECKPOINT

    if args.checkpoint:
        return args.checkpoint, f"checkpoint {args.checkpoint}"
    if DEFAULT_CHECKPOINT.is_file():
        return str(DEFAULT_CHECKPOINT), "shipped default"
    from bench.inference import untrained_checkpoint

    path = untrained_checkpoint(directory / "untrained.pt")
    return str(path), "untrained NOPE dim 128 (the shipped model is missing)"


def run_once(
    command: list[str], vehicles: int, budget: int | None, args, extra: list[str], runs: Path
) -> dict[str, Any]:
    """One emulator run; its report's figures, or the error."""
    name = f"n{vehicles:02d}-{'auto' if budget is None else budget}"
    report, log = runs / f"{name}.json", runs / f"{name}.log"
    report.unlink(missing_ok=True)
    argv = command + [
        "--vehicles", str(vehicles),
        "--duration", str(args.duration),
        "--budget", "auto" if budget is None else str(budget),
        "--rate-mbps", str(RATE_MBPS),
        "--mode", "shared",
        "--seed", str(args.seed),
        "--report", str(report),
        "--quiet",
        *extra,
    ]  # fmt: skip
    timeout = args.duration + 120 + 6 * vehicles  # start-up grows with the process count
    began = time.time()
    with open(log, "w") as out:
        process = subprocess.Popen(
            argv, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            code = process.wait(timeout=timeout)
            error = None if code == 0 else f"exit status {code} (see {log})"
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)  # the run's own process group only
            process.wait()
            error = f"timed out after {timeout:.0f} s (see {log})"
    wall = time.time() - began
    row: dict[str, Any] = {
        "vehicles": vehicles,
        "budget": "auto" if budget is None else budget,
        "wall_s": wall,
        "report": str(report),
        "error": error,
    }
    if not report.is_file():
        row["error"] = error or f"no report written (see {log})"
        return row
    return {**row, **figures(json.loads(report.read_text()))}


def figures(r: dict[str, Any]) -> dict[str, Any]:
    """The sweep's figures from one `v2x emulate` report."""
    c, lat, aoi, ego = r["channel"], r["latency_ms"], r["age_of_information_ms"], r["ego"]
    offered = c.get("offered_packets") or 0
    budgets = [v.get("budget") for v in r.get("vehicles", {}).values() if v.get("budget")]
    seconds = r.get("run", {}).get("duration_s") or 0
    return {
        "offered_packets": offered,
        "delivered_packets": c.get("delivered_packets"),
        "delivered_ratio": c["delivered_packets"] / offered if offered else None,
        "packet_bytes_mean": c["offered_bytes"] / offered if offered else None,
        "offered_mbps": 8 * c["offered_bytes"] / seconds / 1e6 if seconds else None,
        "throughput_mbps": c.get("throughput_bps", 0) / 1e6,
        "budget_mean": sum(budgets) / len(budgets) if budgets else None,
        "drops": r.get("drops"),
        "latency_p50_ms": lat.get("p50"),
        "latency_p99_ms": lat.get("p99"),
        "aoi_p50_ms": aoi.get("p50"),
        "aoi_p95_ms": aoi.get("p95"),
        "ego_pairs": ego.get("pairs"),
        "ego_f1": ego.get("f1"),  # None when no true correspondence arrived
        "ego_true_matches": ego.get("tp", 0) + ego.get("fn", 0),
        "ego_overlap_accuracy": ego.get("overlap_accuracy"),
        "ego_pe_median_m": ego.get("pe_median_m"),
        "skipped_frames": sum(v.get("skipped_frames", 0) for v in r.get("vehicles", {}).values()),
        "run_errors": r.get("run", {}).get("errors", []),
    }


def plot(rows: list[dict], vehicles, path: Path, title: str) -> Path:
    from bench.plots import colour, figure, log2_bytes_axis, log2_count_axis, save

    panels = [
        ("delivered_ratio", "delivered packets (share)"),
        ("latency_p99_ms", "latency p99 (ms)"),
        ("aoi_p50_ms", "age of information p50 (ms)"),
        ("ego_f1", "ego F1"),
        ("ego_pe_median_m", "ego median position error (m)"),
        ("packet_bytes_mean", "mean packet (bytes)"),
    ]
    fig, axes = figure(2, 3, width=3.8, height=3.0)
    for ax, (key, label) in zip(axes, panels):
        for policy in ("fixed", "auto"):
            mine = [r for r in rows if (r["budget"] == "auto") == (policy == "auto")]
            good = [r for r in mine if r.get(key) is not None]
            if good:
                name = policy if policy == "auto" else f"fixed {mine[0]['budget']} B"
                xs, ys = [r["vehicles"] for r in good], [r[key] for r in good]
                ax.plot(xs, ys, marker="o", color=colour(policy), label=name)
        log2_count_axis(ax, list(vehicles), label="vehicles on the channel")
        ax.set_ylabel(label)
        if key == "delivered_ratio":
            ax.set_ylim(0, 1.05)
        if key == "packet_bytes_mean":
            for policy in ("fixed", "auto"):
                mine = [r for r in rows if (r["budget"] == "auto") == (policy == "auto")]
                mine = [r for r in mine if r.get("budget_mean") is not None]
                xs, ys = [r["vehicles"] for r in mine], [r["budget_mean"] for r in mine]
                ax.plot(
                    xs,
                    ys,
                    ":",
                    marker="_",
                    color=colour(policy),
                    linewidth=1,
                    label=f"{policy} budget",
                )
            sizes = [r[k] for r in rows for k in (key, "budget_mean") if r.get(k)]
            if sizes:
                log2_bytes_axis(ax, min(sizes), max(sizes), axis="y", label=label)
            ax.legend(loc="lower left")
    axes[0].legend(loc="lower left")
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="2 and 4 vehicles, 5 s each")
    parser.add_argument("--vehicles", help="comma-separated counts (default 2,4,8,16,32)")
    parser.add_argument("--duration", type=float, help="seconds per run (default 10, quick 5)")
    parser.add_argument("--fixed-budget", type=int, default=FIXED_BUDGET, help="bytes")
    parser.add_argument("--checkpoint", help="the ego's model (default: shipped, else untrained)")
    parser.add_argument("--seed", type=int, default=0, help="world seed")
    parser.add_argument(
        "--alternatives", type=int, help="the ego matcher's alternative poses (default: model's)"
    )
    args = parser.parse_args(argv)
    from bench.plots import fmt, print_machine, write_json

    info = print_machine()
    if args.vehicles:
        vehicles = tuple(sorted(int(v) for v in args.vehicles.split(",")))
    else:
        vehicles = QUICK_VEHICLES if args.quick else VEHICLES
    if args.duration is None:
        args.duration = 5.0 if args.quick else 10.0
    command = EMULATOR
    out = Path(args.out)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    checkpoint, description = checkpoint_for(args, runs)
    extra = ["--checkpoint", checkpoint]
    if args.alternatives is not None:
        extra += ["--alternatives", str(args.alternatives)]
    if max(vehicles) > DEFAULT_CONNECTED:
        config = runs / "world.json"
        config.write_text(json.dumps({"world": {"connected_vehicles": max(vehicles)}}))
        extra += ["--config", str(config)]
        print(
            f"the default world has {DEFAULT_CONNECTED} connected vehicles: the runs use "
            f"{config} (connected_vehicles {max(vehicles)}); by hand: v2x emulate --config "
            f"{config} ..."
        )
    print(
        f"emulator: {' '.join(command[1:])}; {len(vehicles)} vehicle counts x 2 budgets, "
        f"{args.duration:g} s each, shared {RATE_MBPS} Mbit/s; ego model: {description}"
    )
    start = time.time()
    rows = []
    for n in vehicles:
        for budget in (args.fixed_budget, None):
            row = run_once(command, n, budget, args, extra, runs)
            rows.append(row)
            status = f"error: {row['error']}" if row.get("error") else "ok"
            print(f"  N={n:2d} budget {row['budget']!s:>6s}: {row['wall_s']:5.1f} s, {status}")
    print(
        f"{'N':>3s} {'budget':>7s} {'packet B':>9s} {'offered':>8s} {'delivered':>9s} "
        f"{'lat p99':>8s} {'AoI p50':>8s} {'pairs':>6s} {'F1':>6s} {'PE med':>7s}"
    )
    for r in rows:
        print(
            f"{r['vehicles']:3d} {r['budget']!s:>7s} {fmt(r.get('packet_bytes_mean'), ',.0f', 9)} "
            f"{fmt(r.get('offered_mbps'), '.2f', 5)}Mb/s {fmt(r.get('delivered_ratio'), '.3f', 9)}"
            f" {fmt(r.get('latency_p99_ms'), '.0f', 5)} ms {fmt(r.get('aoi_p50_ms'), '.0f', 5)} ms"
            f" {fmt(r.get('ego_pairs'), 'd', 6)} {fmt(r.get('ego_f1'), '.3f', 6)} "
            f"{fmt(r.get('ego_pe_median_m'), '.2f', 5)} m"
        )
    model_name = Path(checkpoint).name if args.checkpoint else description.split(" (")[0]
    title = (
        f"{args.duration:g} s per run, shared {RATE_MBPS} Mbit/s, 10 Hz; ego model: {model_name}"
    )
    png = plot(rows, vehicles, out / "emulation_sweep.png", title)
    path = write_json(
        out / "emulation_sweep.json",
        {
            "machine": info,
            "emulator": command[1:],
            "vehicles": list(vehicles),
            "duration_s": args.duration,
            "fixed_budget": args.fixed_budget,
            "rate_mbps": RATE_MBPS,
            "seed": args.seed,
            "model": description,
            "rows": rows,
            "seconds": time.time() - start,
        },
    )
    print(f"wrote {path} and {png}")
    return 1 if any(r.get("error") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
