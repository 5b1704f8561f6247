"""Security bench: the audit's attacks on real emulator runs, and what security costs.

    python -m bench.security --out DIR [--quick]        (also: v2x bench security ...)

Three attacked runs of `v2x emulate --vehicles 5 --duration 20` (--quick: 8 s), each with
an attacker on this machine connected to the run's router (bench/attacks.py has the
attacks and the attacker models), one attack per phase of the run (a quiet baseline first,
then attacks 1 to 6; attack 7 kills the channel at 92 % of the duration):

- insecure (`--insecure`): anyone who reaches the router;
- secured: an outsider without credentials, an outsider with a certificate of another CA,
  and an insider with the run's vehicle-5 credential (the key store is issued here for
  vehicles 0..5 and ego 0, `--keys`; only vehicles 0..4 run) and ego-0's, to capture;
- relay (secured, no kill): the channel's own credential, as a compromised relay would
  have it. Not one of the bars' attacker models: the relay is the radio, so the cap on
  what reaches the egos cannot hold against it; what must hold is that nothing it forges,
  replays or tampers is scored.

What got through is measured at the ego (its per-process event log) and in the report:
accepted arrivals that are the attacker's (a seq of its range, ATTACK_SEQ0 and up, from a
vehicle it does not hold the key of; or a (sender, seq) seen before: a replay or a
tampered copy), the pairs scored from them (each pair traced back to its arrival through
the ego's queue, `attribute_pairs`), rejections by reason, fake vehicles joined, the
vehicles' budgets and the alive count behind them, the real vehicles' latency p50, the
busiest 1 s at the ego against the cap, run errors and exit status.

Bars, for the secured run (PASS/FAIL printed and in security.json): 0 forged or replayed
pairs scored, 0 fake vehicles joined, the busiest 1 s at the ego within the cap (the radio
model's bound, rate x 1 s + bucket depth + one packet, plus rate x the spread of the
channel-to-ego lag measured after the first second, as docs/emulator.md derives), and the
killed channel gives a non-zero exit status and a run error that names it. The insecure
run shows what they protect against.

The cost: Signer.seal and Verifier.open over real packets (vehicles 0..4 of the default
world at their auto budget for 5, each at 10 Hz with the certificate once a second), the
envelope's bytes, and the share of arriving pairs the ego scores, pairs / (pairs + skipped
pairs), with security on against `--insecure` at `--vehicles 4 --duration 20` (--quick:
4 s). Bar: the secured share at least 99 % of the insecure one.

The code: bench/attack_plan.py (the attacks, the models, the phases), bench/attacks.py
(the attacker), bench/security_runs.py (one emulation with its attackers),
bench/security_analysis.py (what got through, and the bars), bench/security_cost.py
(sealing, opening, bytes, the scored share) and bench/security_figure.py (the tables and
the PNG).

Writes DIR/security.json (every figure, the commands, the machine with its load before
and after), DIR/security.png, and DIR/runs/ (each run's report, the attackers' records,
the emulator's output).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from bench.attack_plan import ATTACK_SEQ0, ATTACKS, MODELS, kill_time, schedule
from bench.plots import write_json
from bench.security_analysis import analyse, bars, per_attack, timeline
from bench.security_cost import cost, share_runs
from bench.security_figure import bars_text, cost_text, plot, table
from bench.security_runs import RunResult, run_scenario, scenarios


def machine() -> dict[str, Any]:
    from bench.plots import machine as base

    info = base()
    info.pop("torch", None)
    info.pop("torch_threads", None)
    info["cpu_model"] = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return info


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench", help="directory for security.json/.png")
    parser.add_argument("--quick", action="store_true", help="8 s attacked runs, 4 s share runs")
    parser.add_argument("--checkpoint", help="NOPE checkpoint of the egos (default: shipped)")
    parser.add_argument("--keep-events", action="store_true", help="keep the runs' event logs")
    parser.add_argument(
        "--runs", help="comma-separated subset of: " + ", ".join(s.name for s in scenarios(False))
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    keep = out / "runs"
    keep.mkdir(parents=True, exist_ok=True)
    info = machine()
    print(
        f"machine: {info['platform']}, {info['cpu_model']}, {info['cores']} cores, python "
        f"{info['python']}, load average {info['load_average']}",
        flush=True,
    )
    started = time.time()
    print("cost: sealing and opening real packets ...", flush=True)
    cost_figures = cost(args.quick)
    print(cost_text(cost_figures), flush=True)
    runs: dict[str, RunResult] = {}
    scratch = Path(tempfile.mkdtemp(prefix="v2x-security-"))
    try:
        chosen = args.runs.split(",") if args.runs else None
        for scenario in scenarios(args.quick):
            if chosen is not None and scenario.name not in chosen:
                continue
            print(
                f"run {scenario.name}: {scenario.vehicles} vehicles, {scenario.duration_s:g} s, "
                f"{'insecure' if scenario.insecure else 'secured'}, attackers: "
                f"{', '.join(scenario.models) or 'none'}{', kill at ' if scenario.kill else ''}"
                f"{f'{kill_time(scenario.duration_s):g} s' if scenario.kill else ''}",
                flush=True,
            )
            runs[scenario.name] = run_scenario(
                scenario,
                scratch,
                keep,
                checkpoint=args.checkpoint,
                garbage=2000 if args.quick else 10_000,
            )
            r = runs[scenario.name]
            errors = "; ".join(
                f"{e.get('proc')} ({e.get('kind')})" for e in r.report["run"]["errors"]
            )
            print(
                f"  exit {r.status} after {r.wall_s:.0f} s; run errors: {errors or 'none'}"
                + ("; PROCESSES LEFT BEHIND (killed)" if r.left_behind else ""),
                flush=True,
            )
            if args.keep_events:
                shutil.copytree(scratch / scenario.name, keep / scenario.name, dirs_exist_ok=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    results: dict[str, Any] = {
        "machine": info,
        "quick": args.quick,
        "attacks": ATTACKS,
        "models": MODELS,
        "attack_seq_from": ATTACK_SEQ0,
        "phases": {
            name: [asdict(p) for p in schedule(r.scenario.duration_s)]
            for name, r in runs.items()
            if r.scenario.models
        },
        "commands": {name: " ".join(r.command) for name, r in runs.items()},
        "cost": cost_figures,
        "runs": {},
    }
    for name, r in runs.items():
        if not r.scenario.models:
            continue
        analysis = analyse(r)
        analysis["per_attack"] = per_attack(analysis, r.attackers)
        analysis["bars"] = bars(analysis, r.scenario)
        analysis["connections"] = [asdict(c) for a in r.attackers for c in a.connections]
        analysis["sent"] = [s for a in r.attackers for s in a.records()]
        analysis["wall_s"] = r.wall_s
        analysis["scenario"] = asdict(r.scenario)
        results["runs"][name] = analysis
    results["share"] = share_runs(runs)
    info["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    results["seconds"] = time.time() - started
    print()
    print(table(results))
    print()
    for name in ("secured", "relay"):
        for c in results["runs"].get(name, {}).get("connections", []):
            if not c["ok"]:
                print(f"{c['model']}: {c['how']}: refused after {c['seconds']:.1f} s: {c['error']}")
    print()
    print(bars_text(results))
    timelines = {name: timeline(r) for name, r in runs.items() if r.scenario.models}
    png = plot(results, timelines, out / "security.png")
    path = write_json(out / "security.json", results)
    print(
        f"\nwrote {path} and {png} ({results['seconds']:.0f} s; load average after "
        f"{info['load_average_after']})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
