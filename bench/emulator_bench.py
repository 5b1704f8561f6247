"""Emulator benchmark: can this machine run N vehicles at 10 Hz in real time?

python -m bench.emulator_bench --out DIR [--quick] [--vehicles N] [--duration S]
                               [--checkpoint CKPT]

One `v2x emulate` run (default 20 vehicles, 30 s, auto budget, shared 7.2 Mbit/s, one ego)
with its event log, then the figures that say whether it kept up, each over the first and
the last third of the run so that a growing backlog shows as growth:

- vehicles: frames skipped (a vehicle that wakes up after its next slot began skips to the
  present), lateness = publish time minus the step's capture time;
- channel: its own publish lag (publish time minus the model's delivery time) and the time
  packets spend in the radio model (delivery minus arrival);
- end to end: capture to arrival at the ego;
- ego: pairs scored per second, pairs skipped by reason, the age of the packets it scores;
- CPU seconds per second of run, by process kind, and the machine's load average.

Two verdicts: "keeps real time" when at most 1 % of the frames were skipped, and "backlog
grows" when the end-to-end latency p50 or the vehicles' lateness p95 of the last third
exceed those of the first third by more than 50 ms. Prints the machine and a table, writes
DIR/emulator.json (and the run's report and event log next to it).
Without --checkpoint it uses the shipped model, or an untrained NOPE when that is missing
(inference costs the same whatever the weights, up to how often the learned pose runs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from v2x.emulator.options import EmulateOptions
from v2x.emulator.orchestrator import emulate

GROWTH_LIMIT_MS = 50.0
SKIP_LIMIT = 0.01


def default_checkpoint(directory: Path) -> tuple[str, str]:
    """(path, description): the shipped model, or an untrained NOPE saved in `directory`."""
    from nope.checkpoint import DEFAULT_CHECKPOINT, checkpoint_state, save_checkpoint

    if DEFAULT_CHECKPOINT.is_file():
        return str(DEFAULT_CHECKPOINT), "shipped default"
    from nope.model import NOPE

    path = directory / "untrained.pt"
    save_checkpoint(path, checkpoint_state(NOPE()))
    return str(path), "untrained NOPE (the shipped model is missing)"


def thirds(items: list[tuple[float, float]], duration: float) -> tuple[list[float], list[float]]:
    """Values of (time, value) pairs in the first and in the last third of the run."""
    first = [v for t, v in items if t < duration / 3]
    last = [v for t, v in items if t >= 2 * duration / 3]
    return first, last


def pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def analyse(events: list[dict[str, Any]], report: dict[str, Any], duration: float) -> dict:
    sent = [e for e in events if e["event"] == "sent"]
    delivered = [e for e in events if e["proc"] == "channel" and e["event"] == "delivered"]
    arrivals = [e for e in events if e["event"] == "arrival"]
    pairs = [e for e in events if e["event"] == "pair"]
    vehicles = len(report["vehicles"])
    expected = vehicles * int(round(duration * 10))
    skipped = sum(v["skipped_frames"] for v in report["vehicles"].values())

    def split(items: list[tuple[float, float]]) -> dict[str, Any]:
        first, last = thirds(items, duration)
        return {
            "first_p50": pct(first, 50),
            "first_p95": pct(first, 95),
            "last_p50": pct(last, 50),
            "last_p95": pct(last, 95),
            "all_p99": pct([v for _, v in items], 99),
        }

    lateness = split([(e["t"], 1e3 * e["lateness_s"]) for e in sent])
    e2e = split([(e["t_arrival"], 1e3 * (e["t_arrival"] - e["capture"])) for e in arrivals])
    in_model = split([(e["t"], 1e3 * (e["delivered"] - e["arrival"])) for e in delivered])
    publish_lag = split([(e["t"], 1e3 * (e["published"] - e["delivered"])) for e in delivered])
    pair_age = split([(e["t"], 1e3 * e["age_s"]) for e in pairs])
    growth = [
        (e2e["last_p50"] or 0) - (e2e["first_p50"] or 0),
        (lateness["last_p95"] or 0) - (lateness["first_p95"] or 0),
    ]
    cpu = report["cpu_s"]
    seconds = report["run"]["seconds"]
    return {
        "vehicles": vehicles,
        "frames_expected": expected,
        "frames_sent": len(sent),
        "frames_skipped": skipped,
        "skipped_share": skipped / expected if expected else 0.0,
        "vehicle_lateness_ms": lateness,
        "end_to_end_ms": e2e,
        "time_in_radio_model_ms": in_model,
        "channel_publish_lag_ms": publish_lag,
        "ego_pair_age_ms": pair_age,
        "ego_pairs_per_s": len(pairs) / duration,
        "ego_skipped_pairs": report["ego"]["skipped_pairs"],
        "ego_ticks_skipped": sum(
            (x.get("ticks_skipped") or 0) for x in report["ego"]["per_ego"].values()
        ),
        "pending_at_stop": report["channel"]["pending_at_stop"],
        "cpu_per_s": {  # vehicles run for the duration, egos for the grace period more
            "vehicles": cpu["vehicles"] / duration,
            "per_vehicle": cpu["vehicles"] / duration / max(1, vehicles),
            "egos": cpu["egos"] / (duration + report["run"]["grace_s"]),
            # start-up included (imports, building worlds, loading the model):
            "all_processes_with_startup": (cpu["all_processes"] or 0) / seconds,
        },
        "keeps_real_time": skipped <= SKIP_LIMIT * expected,
        "backlog_grows": max(growth) > GROWTH_LIMIT_MS,
    }


def machine() -> dict[str, Any]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_before": os.getloadavg(),
    }


def table(a: dict[str, Any]) -> str:
    def ms(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    rows = [
        ("frames sent / expected", f"{a['frames_sent']} / {a['frames_expected']}"),
        ("frames skipped", f"{a['frames_skipped']} ({100 * a['skipped_share']:.2f} %)"),
    ]
    for label, key in (
        ("vehicle lateness, ms", "vehicle_lateness_ms"),
        ("capture to ego arrival, ms", "end_to_end_ms"),
        ("time in the radio model, ms", "time_in_radio_model_ms"),
        ("channel publish lag, ms", "channel_publish_lag_ms"),
        ("age of scored packets, ms", "ego_pair_age_ms"),
    ):
        x = a[key]
        rows.append(
            (
                label,
                f"p50 {ms(x['first_p50'])} -> {ms(x['last_p50'])}, "
                f"p95 {ms(x['first_p95'])} -> {ms(x['last_p95'])} (first -> last third), "
                f"p99 {ms(x['all_p99'])}",
            )
        )
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(a["ego_skipped_pairs"].items()))
    rows += [
        ("ego pairs scored per s", f"{a['ego_pairs_per_s']:.1f} (skipped: {skipped or 'none'})"),
        ("ego world steps skipped", str(a["ego_ticks_skipped"])),
        ("packets in the channel at stop", str(a["pending_at_stop"])),
        (
            "CPU s per s",
            f"vehicles {a['cpu_per_s']['vehicles']:.2f} "
            f"({a['cpu_per_s']['per_vehicle']:.3f} each), egos {a['cpu_per_s']['egos']:.2f}, "
            f"all processes with start-up {a['cpu_per_s']['all_processes_with_startup']:.2f}",
        ),
        ("keeps real time (<= 1 % frames skipped)", "yes" if a["keeps_real_time"] else "no"),
        ("backlog grows (> 50 ms, first -> last third)", "yes" if a["backlog_grows"] else "no"),
    ]
    return "\n".join(["| measure | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="directory for emulator.json")
    parser.add_argument("--quick", action="store_true", help="5 vehicles for 5 s (a smoke run)")
    parser.add_argument("--vehicles", type=int, help="default 20 (5 with --quick)")
    parser.add_argument("--duration", type=float, help="seconds, default 30 (5 with --quick)")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: shipped, else untrained)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vehicles = args.vehicles or (5 if args.quick else 20)
    duration = args.duration or (5.0 if args.quick else 30.0)
    info = machine()
    print(f"machine: {info}")
    with tempfile.TemporaryDirectory(prefix="v2x-emulator-bench-") as scratch:
        checkpoint, model = (
            (args.checkpoint, args.checkpoint)
            if args.checkpoint
            else default_checkpoint(Path(scratch))
        )
        events_path = out / "emulator-events.jsonl"  # kept: the run in detail
        options = EmulateOptions(
            vehicles=vehicles,
            duration_s=duration,
            seed=2,
            checkpoint=checkpoint,
            events_path=str(events_path),
            report_path=str(out / "emulator-report.json"),
        )
        started = time.monotonic()
        report, status = emulate(options, printer=lambda line: print(line, flush=True))
        wall = time.monotonic() - started
        if status != 0:
            print(f"the run failed (status {status})")
            return 1
        events = [json.loads(line) for line in events_path.read_text().splitlines()]
    analysis = analyse(events, report, duration)
    info["load_average_after"] = os.getloadavg()
    print(f"\n{vehicles} vehicles at 10 Hz for {duration:.0f} s, model: {model}\n")
    print(table(analysis))
    result = {
        "machine": info,
        "vehicles": vehicles,
        "duration_s": duration,
        "model": model,
        "wall_s": wall,
        "analysis": analysis,
        "report": report,
    }
    (out / "emulator.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {out / 'emulator.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
