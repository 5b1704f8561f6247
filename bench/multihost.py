"""The secured multi-host recipe on namespaces acting as hosts, longer, with its figures.

python -m bench.multihost --out DIR [--quick] [--duration S] [--vehicles-b N]
    [--vehicles-c N] [--lead S] [--seed S] [--own-keys-only]

v2x.multihost builds a router namespace with a veth to each of four host namespaces:
vehicles on host B and host C, the channel and ego 0 on host D (`--vehicles 0 --egos 1`),
and an intruder. The key store is issued once (`v2x keys --host` the router's addresses),
each host gets a copy without ca-key.pem, the router runs `v2x router --keys --run` and
each host `v2x emulate --connect tls/<router>:7447 --keys` with one epoch. The intruder
tries a plain tcp/ session, TLS with another CA's certificate, and with a stolen vehicle
certificate puts on rx/0 and tx/7 and a token alive/9.

Writes DIR/multihost.json (per host: sent, delivered, received and verified at the ego,
latency p50/p95/p99, rejected; the intruder's attempts and outcomes; the machine, its load
before and after; the exact commands), DIR/multihost.png, and every host's files under
DIR/multihost-run/. Default 20 s with 3 + 3 vehicles; --quick 8 s with 2 + 2. Skips
(exit 0, with the reason) where namespaces are unavailable; exit 1 when the run shows a
problem (v2x.multihost_analysis.problems), which it prints.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

from v2x.multihost import RecipeConfig, run_recipe, unavailable_reason
from v2x.multihost_analysis import problems

# One meaning per colour (Okabe-Ito): three for the counts, one per vehicle host.
COLOURS = {
    "sent": "#56B4E9",  # sky blue: sent by the vehicle
    "delivered": "#0072B2",  # blue: delivered by the channel (on host D)
    "verified": "#009E73",  # bluish green: received and verified at the ego
    "hostb": "#E69F00",  # orange: host B
    "hostc": "#CC79A7",  # reddish purple: host C
}
HOST_LABEL = {"hostb": "host B", "hostc": "host C", "hostd": "host D"}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
    }


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} ms"


def table(result: dict[str, Any]) -> str:
    lines = [
        "| host | runs | sent | delivered | received at ego | verified | rejected "
        "| latency p50 | p95 | p99 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ego = result["ego"]
    for name, host in result["hosts"].items():
        if host["spec"]["vehicles"]:
            lat = host["latency_ms"]
            lines.append(
                f"| {HOST_LABEL[name]} | {host['spec']['role']} | {host['sent']} | "
                f"{host['delivered']} | {host['received']} | {host['verified']} | "
                f"{host['rejected']} | {_ms(lat['p50'])} | {_ms(lat['p95'])} | {_ms(lat['p99'])} |"
            )
        else:
            security = ego["security"] or {}
            rejected = security.get("rejected")
            total = sum(rejected.values()) if isinstance(rejected, dict) else rejected
            lat = ego["latency_ms"]
            lines.append(
                f"| {HOST_LABEL[name]} | {host['spec']['role']} | - | - | "
                f"{sum(v['received'] for v in result['vehicles'].values())} | "
                f"{security.get('verified')} | {total} | {_ms(lat['p50'])} | "
                f"{_ms(lat['p95'])} | {_ms(lat['p99'])} |"
            )
    return "\n".join(lines)


def _short(reason: str) -> str:
    """Zenoh's reason without the link it was about."""
    return re.sub(r"^Can not create a new TLS link bound to .*?\)\)\): ", "", reason)


def intruder_table(result: dict[str, Any]) -> list[list[str]]:
    """Per attempt: name, expected, outcome, what it got, why (refused) or what the
    router's access control did with its attacks (opened)."""
    rows = []
    router = result["router"]
    acl = router.get("acl_on_intruder", {})
    run = f"v2x/{result['run']}/"
    for a in (result["intruder"] or {}).get("attempts", []):
        if a["outcome"] == "refused":
            got = "no session"
            mine = "; ".join(_short(r) for r in a.get("why") or []) or a.get("error", "")
            theirs = router.get("link_failures", {}).get(a["name"], {})
            at_router = "; ".join(f"{k} x{n}" for k, n in theirs.items()) or "-"
        else:
            got = f"{a.get('data_samples', '?')} data samples"
            mine = f"{a.get('puts', '?')} puts on rx/0 and tx/7, a token alive/9, subscribed to **"
            verdicts = set(acl.values())
            short = ", ".join(k.replace(run, "").replace("liveliness ", "") for k in acl)
            at_router = (f"ACL denied: {short}" if verdicts == {"denied"}
                         else ", ".join(f"{k.replace(run, '')} {v}" for k, v in acl.items())
                         or "-")  # fmt: skip
        rows.append([a["name"], a["expect"], a["outcome"], got, mine, at_router])
    return rows


def plot(result: dict[str, Any], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig = plt.figure(figsize=(13, 8.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[1.6, 0.55], width_ratios=[1.25, 1])
    bars, cdf = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    text = fig.add_subplot(grid[1, :])

    # Panel 1: per vehicle, grouped by host: sent, delivered, verified at the ego.
    vehicles = result["vehicles"]
    order = sorted(vehicles, key=int)
    x = np.arange(len(order), dtype=float)
    width = 0.27
    for i, key in enumerate(("sent", "delivered", "verified")):
        values = [vehicles[v][key] for v in order]
        label = {
            "sent": "sent by the vehicle",
            "delivered": "delivered by the channel (host D)",
            "verified": "verified at the ego (host D)",
        }[key]
        drawn = bars.bar(
            x + (i - 1) * width, values, width, color=COLOURS[key], label=label, zorder=2
        )
        bars.bar_label(drawn, fontsize=7, padding=1)
    top = max((vehicles[v]["sent"] for v in order), default=1) * 1.25
    for host in ("hostb", "hostc"):
        mine = [i for i, v in enumerate(order) if vehicles[v]["host"] == host]
        if mine:
            lo, hi = min(mine) - 0.5, max(mine) + 0.5
            bars.axvspan(lo, hi, color=COLOURS[host], alpha=0.15, lw=0, zorder=0)
            role = result["hosts"][host]["spec"]["role"]
            bars.text((lo + hi) / 2, top * 0.95, f"{HOST_LABEL[host]}\n({role})", ha="center",
                      va="top", fontsize=9, color="black")  # fmt: skip
    labels = [f"vehicle {v}" + (" (ego's own)" if v == "0" else "") for v in order]
    bars.set_xticks(x, labels, fontsize=8)
    bars.set_ylim(0, top)
    bars.set_ylabel("packets")
    bars.set_title("Packets per vehicle, grouped by the host it ran on")
    bars.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=3, fontsize=8)

    # Panel 2: latency (capture to arrival at the ego), per vehicle host.
    samples = result["latency_samples_ms"]
    for host, values in samples.items():
        if not values:
            continue
        v = np.sort(np.asarray(values))
        lat = result["hosts"][host]["latency_ms"]
        label = (f"{HOST_LABEL[host]} ({len(v)} packets): p50 {lat['p50']:.0f}, "
                 f"p95 {lat['p95']:.0f}, p99 {lat['p99']:.0f} ms")  # fmt: skip
        cdf.plot(v, np.arange(1, len(v) + 1) / len(v), color=COLOURS[host], lw=2, label=label)
    cdf.set_xscale("log")
    ticks = [5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000]
    cdf.set_xticks(ticks, [str(t) for t in ticks])
    values = [x for v in samples.values() for x in v]
    if values:
        cdf.set_xlim(max(1.0, 0.8 * min(values)), 1.25 * max(values))
    cdf.set_xlabel("capture to arrival at the ego, ms (log scale)")
    cdf.set_ylabel("share of packets (CDF)")
    cdf.set_ylim(0, 1.01)
    cdf.grid(alpha=0.3)
    cdf.set_title("Latency by the host the packet came from")
    cdf.legend(loc="lower right", fontsize=8)

    # Panel 3: the intruder.
    text.axis("off")
    rows = intruder_table(result)
    if rows:
        shown = text.table(
            cellText=rows,
            colLabels=["intruder attempt", "expected", "outcome", "it got",
                       "at the intruder: Zenoh's reason / what it did",
                       "at the router, meanwhile (its log)"],
            loc="upper center",
            cellLoc="left",
            colLoc="left",
            colWidths=[0.15, 0.055, 0.055, 0.08, 0.37, 0.29],
        )  # fmt: skip
        shown.auto_set_font_size(False)
        shown.set_fontsize(7.5)
        shown.scale(1, 1.45)
        for cell in shown.get_celld().values():
            cell.PAD = 0.02
        at_run = result["intruder"].get("at_the_run", {})
        reached = "nothing" if not any(at_run.values()) else json.dumps(at_run)
        text.set_title(
            f"The intruder (its own namespace, linked to the router like a host). What reached "
            f"the run: {reached}; the ego saw vehicles {', '.join(result['ego']['joined'])}",
            fontsize=9,
        )
        other = result["router"].get("link_failures", {}).get("none", {})
        if other:
            listed = "; ".join(f"{k} x{n}" for k, n in other.items())
            text.text(0.0, 0.0, f"The router's TLS log outside the attempts: {listed} (at the "
                      "hosts' start: `v2x emulate` probes the endpoint over TCP before it "
                      "connects)", fontsize=7.5, transform=text.transAxes, va="bottom")  # fmt: skip
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="directory for multihost.json and .png")
    parser.add_argument("--quick", action="store_true", help="8 s with 2 + 2 vehicles")
    parser.add_argument("--duration", type=float, help="run seconds (default 20, quick 8)")
    parser.add_argument("--vehicles-b", type=int, help="vehicles on host B (default 3)")
    parser.add_argument("--vehicles-c", type=int, help="vehicles on host C (default 3)")
    parser.add_argument("--lead", type=float, default=25.0, help="epoch this far ahead, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--own-keys-only",
        action="store_true",
        help="each host gets every certificate but only its own processes' private keys",
    )
    args = parser.parse_args(argv)
    reason = unavailable_reason()
    if reason:
        print(f"multihost bench skipped: {reason}")
        return 0
    # SIGTERM ends the bench through the normal exits, so the namespaces are deleted.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    small = 2 if args.quick else 3
    config = RecipeConfig(
        vehicles_b=args.vehicles_b or small,
        vehicles_c=args.vehicles_c or small,
        duration_s=args.duration or (8.0 if args.quick else 20.0),
        seed=args.seed,
        lead_s=args.lead,
        own_keys_only=args.own_keys_only,
    )
    info = machine()
    load_before = os.getloadavg()
    print(f"machine: {info}, load average {load_before}")
    work = out / "multihost-run"
    if work.exists():
        shutil.rmtree(work)
    result = run_recipe(config, work)
    load_after = os.getloadavg()
    found = problems(result)
    summary = {
        "machine": {**info, "load_average_before": load_before, "load_average_after": load_after},
        "command": " ".join(["python -m bench.multihost", *(argv or sys.argv[1:])]),
        "problems": found,
        **result,
    }
    (out / "multihost.json").write_text(json.dumps(summary, indent=2))
    vehicles = config.vehicles
    title = (
        f"Secured run over namespaces as hosts: {vehicles} vehicles on hosts B and C, channel "
        f"and ego on host D, router on its own; {config.duration_s:g} s, mutual TLS + ACL + "
        f"signed packets\n{info['cpu_model']}, {info['cpus']} CPUs, load average (1 min) "
        f"{load_before[0]:.1f} before, {load_after[0]:.1f} after"
    )
    plot(result, out / "multihost.png", title)
    print(table(result))
    for row in intruder_table(result):
        print(f"intruder {row[0]}: {row[2]} (expected {row[1]}); {row[3]}; {row[4]}")
    for during, failures in result["router"].get("link_failures", {}).items():
        for failure, n in failures.items():
            print(f"router's TLS log during attempt {during}: {failure} x{n}")
    for attack, verdict in result["router"].get("acl_on_intruder", {}).items():
        print(f"router's ACL on the intruder's {attack}: {verdict}")
    print(f"load average before {load_before}, after {load_after}; wall {result['wall_s']:.1f} s")
    print(f"wrote {out / 'multihost.json'} and {out / 'multihost.png'}")
    for problem in found:
        print(f"problem: {problem}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
