"""The tables and the PNG of `bench.security`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bench.attack_plan import ATTACKS, INSIDER, kill_time, schedule
from bench.plots import fmt, pyplot

COLOURS = {  # one colour per attacker model, in every panel
    "insecure": "#d62728",
    "outsider": "#7f7f7f",
    "foreign-ca": "#9467bd",
    "insider": "#ff7f0e",
    "relay": "#8c564b",
}


MODEL_LABELS = {
    "insecure": "insecure run: anyone on the router",
    "outsider": "secured: outsider, no credentials",
    "foreign-ca": "secured: outsider, another CA's certificate",
    "insider": "secured: insider, vehicle-5 + ego-0 credentials",
    "relay": "secured: compromised relay (channel credential)",
}


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def reasons_text(reasons: dict[str, int]) -> str:
    return ", ".join(f"{r} {n}" for r, n in sorted(reasons.items(), key=lambda x: -x[1])) or "-"


def table(results: dict[str, Any]) -> str:
    """The compact table: per attack and model, what it sent and what got through."""
    lines = [
        f"{'attack / attacker model':52s} {'sent':>6s} {'through':>7s} {'scored':>6s}  "
        "rejected at the ego (reason n) / effect"
    ]
    runs = results["runs"]
    for attack in range(1, 7):
        lines.append(f"{attack} {ATTACKS[attack]}")
        for run in ("insecure", "secured", "relay"):
            if run not in runs:
                continue
            phases = {p["attack"]: p for p in runs[run]["phases"]}
            for model, row in runs[run]["per_attack"].get(str(attack), {}).items():
                phase, baseline = phases[attack], phases[0]
                if not row["connected"]:
                    effect = "could not connect: nothing sent"
                else:
                    effect = reasons_text(row.get("rejected", {}))
                    if row.get("decode_errors"):
                        effect += f"; decode errors {row['decode_errors']}"
                    acl = row["refused_by_acl_expected"]
                    if acl:
                        effect += f"; {acl} refused by the ACL"
                    if row.get("credential_accepted"):
                        effect += (
                            f"; its own packets (as vehicle {INSIDER}, signed) accepted "
                            f"{row['credential_accepted']}, scored {row['credential_scored']}"
                        )
                    if attack == 2:
                        effect += (
                            f"; real latency p50 {fmt(baseline['latency_p50_ms'], '.0f')} -> "
                            f"{fmt(phase['latency_p50_ms'], '.0f')} ms"
                        )
                    if attack == 4:
                        effect += (
                            f"; joined at the ego {len(phase['fake_joined'])}, vehicles count "
                            f"{baseline['alive_max']} -> {phase['alive_max']}, budget "
                            f"{baseline['budget_min']} -> {phase['budget_min']} B"
                        )
                through = row.get("got_through", 0)
                lines.append(
                    f"  {MODEL_LABELS[model]:50s} {row['sent']:6d} {through:7d} "
                    f"{row.get('scored', 0):6d}  {effect}"
                )
    lines.append(
        "sent: messages (attack 4: tokens) the attacker sent; through: those the ego accepted "
        "as a vehicle's (forged, replayed or tampered; attack 4: fake names the ego or the "
        "vehicles took); scored: pairs the ego scored from them"
    )
    return "\n".join(lines)


def bars_text(results: dict[str, Any]) -> str:
    lines = []
    labels = {
        "no_forged_or_replayed_scored": "0 forged or replayed pairs scored",
        "no_fake_vehicle_joined": "0 fake vehicles joined",
        "throughput_within_cap": "busiest 1 s at the ego within the cap",
        "killed_channel_named": "killed channel: exit != 0, a run error names it",
    }
    for run in ("secured", "insecure", "relay"):
        if run not in results["runs"]:
            continue
        role = {
            "secured": "the bars",
            "insecure": "what they protect against",
            "relay": "not a bar model",
        }[run]
        lines.append(f"{run} run ({role}):")
        for key, bar in results["runs"][run]["bars"].items():
            value = bar["value"]
            if key == "throughput_within_cap":
                shown = (
                    f"{value / 1e6:.2f} of {bar['cap'] / 1e6:.2f} Mbit/s (the radio's bound "
                    f"{bar['radio'] / 1e6:.2f}, + the lag spread {fmt(bar['spread'], '.3f')} s)"
                )
            elif key == "killed_channel_named":
                named = "; ".join(f"{e['proc']} ({e['kind']})" for e in bar["errors"]) or "none"
                shown = f"exit {value}, {named}"
            else:
                shown = str(value)
            lines.append(f"  {verdict(bar['pass'])}  {labels[key]:50s} {shown}")
    share = results["share"]
    if share["pass"] is None:
        return "\n".join(lines)
    lines.append("the cost, unattacked runs of 4 vehicles:")
    lines.append(
        f"  {verdict(share['pass'])}  {'scored share, secured / insecure >= 99 %':50s} "
        f"{share['share-secured']['share']:.4f} / {share['share-insecure']['share']:.4f} = "
        f"{fmt(share['ratio'], '.4f')}"
    )
    return "\n".join(lines)


def cost_text(c: dict[str, Any]) -> str:
    e = c["envelope_bytes"]
    lines = [
        f"cost over {c['packets']} packets ({c['vehicles']} vehicles at {c['budget_bytes']} B, "
        f"mean {c['sealed_bytes_mean']:.0f} B sealed):"
    ]
    for name, group in (("seal", c["seal"]), ("open", c["open"])):
        for kind, s in group.items():
            lines.append(
                f"  {name} {kind:18s} median {s['median_us']:7.1f} us, p95 {s['p95_us']:7.1f} us "
                f"({s['count']})"
            )
    lines.append(
        f"  envelope: digest {e['digest']} B, certificate {e['certificate']} B (84 + "
        f"{e['certificate_der']} B DER); mean {e['mean_at_one_certificate_per_second']:.1f} B "
        f"at one certificate per second (measured {e['mean_measured']:.1f} B), "
        f"{e['per_second_per_vehicle']:.0f} B/s per vehicle, {100 * e['share_of_budget']:.2f} % "
        f"of the budget"
    )
    return "\n".join(lines)


def plot(results: dict[str, Any], timelines: dict[str, Any], path: Path) -> Path:
    from matplotlib.gridspec import GridSpec
    from matplotlib.lines import Line2D

    plt = pyplot()
    fig = plt.figure(figsize=(14, 12.5))
    first = next(iter(results["runs"].values()))["scenario"]
    vehicles, duration = first["vehicles"], first["duration_s"]
    grid = GridSpec(3, 2, figure=fig, height_ratios=[1.15, 1.0, 1.0], hspace=0.45, wspace=0.32)
    runs = results["runs"]

    # (a) what got through, per attack and attacker model
    ax = fig.add_subplot(grid[0, :])
    groups = []
    for run in ("insecure", "secured", "relay"):
        if run in runs:
            groups += [(run, m) for m in runs[run]["per_attack"]["1"]]
    width = 0.8 / len(groups)
    units = {
        1: "packets accepted",
        2: "packets accepted",
        3: "copies accepted",
        4: "fake names counted",
        5: "strings accepted",
        6: "copies accepted",
    }
    top = 1
    for k, (run, model) in enumerate(groups):
        xs, through, scored = [], [], []
        for attack in range(1, 7):
            row = runs[run]["per_attack"][str(attack)][model]
            xs.append(attack + (k - (len(groups) - 1) / 2) * width)
            through.append(row.get("got_through", 0))
            scored.append(row.get("scored", 0))
        top = max(top, *through)
        ax.bar(
            xs,
            [max(v, 0) for v in through],
            width * 0.95,
            color=COLOURS[model],
            label=MODEL_LABELS[model],
        )
        for x, v, s in zip(xs, through, scored):
            ax.text(x, max(v, 0.6) * 1.15, str(v), ha="center", va="bottom", fontsize=7)
            if s:
                ax.plot([x], [s], marker="D", color="black", markersize=4, linestyle="none")
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylim(0, top * 6)
    ax.set_xticks(range(1, 7))
    ax.set_xticklabels([f"{a} {ATTACKS[a]}\n({units[a]})" for a in range(1, 7)], fontsize=9)
    ax.set_ylabel("attacker messages that got through\n(symlog scale)")
    ax.grid(axis="x", visible=False)
    secured = runs.get("secured", {}).get("bars", {})
    passed = all(b["pass"] for b in secured.values()) and results["share"]["pass"] is not False
    ax.set_title(
        "(a) What got through to the ego, per attack: the insecure run against the secured "
        f"ones (secured bars: {'all PASS' if passed else 'some FAIL'})",
        loc="left",
    )
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], marker="D", color="black", linestyle="none", markersize=4))
    labels.append("pairs the ego scored from them")
    ax.legend(handles, labels, loc="upper right", ncol=2, fontsize=8)

    # (b) the real vehicles' latency and (c) their budget, over the run, phases shaded
    ax_latency = fig.add_subplot(grid[1, 0])
    ax_budget = fig.add_subplot(grid[1, 1])
    run_colour = {
        "insecure": COLOURS["insecure"],
        "secured": COLOURS["insider"],
        "relay": COLOURS["relay"],
    }
    run_label = {
        "insecure": "insecure run",
        "secured": "secured run (insider, outsiders)",
        "relay": "secured run, compromised relay",
    }
    for run, line in timelines.items():
        t, p50 = line["latency"]
        ax_latency.plot(t, p50, color=run_colour[run], label=run_label[run], linewidth=1.3)
        t, budget = line["budget"]
        ax_budget.step(t, budget, where="post", color=run_colour[run], label=run_label[run])
    phases = schedule(timelines["insecure"]["duration_s"]) if "insecure" in timelines else []
    for ax in (ax_latency, ax_budget):
        for phase in phases:
            if phase.attack:  # alternate greys, so that neighbouring phases stay apart
                grey = "#e8e8e8" if phase.attack % 2 else "#f5f5f5"
                ax.axvspan(phase.start_s, phase.end_s, color=grey, zorder=0, linewidth=0)
            if phase.attack:
                ax.text(
                    (phase.start_s + phase.end_s) / 2,
                    1.01,
                    str(phase.attack),
                    ha="center",
                    va="bottom",
                    fontsize=8,
                    transform=ax.get_xaxis_transform(),
                )
        if phases:
            ax.axvline(
                kill_time(timelines["insecure"]["duration_s"]),
                color="black",
                linestyle=":",
                linewidth=1,
            )
        ax.set_xlabel("run time (s); shaded and numbered: the attack phases; dotted: 7, kill")
    ax_latency.legend(fontsize=8, loc="upper left")
    ax_budget.legend(fontsize=8, loc="lower left")
    ax_latency.set_yscale("log")
    ax_latency.set_ylabel("real vehicles' latency, p50 per 0.5 s (ms)")
    ax_latency.set_title("(b) Latency of the real vehicles' packets", loc="left", pad=14)
    ax_budget.set_ylabel("smallest budget among the real vehicles (B)")
    ax_budget.set_title("(c) The real vehicles' auto budgets", loc="left", pad=14)

    # (d) rejections by reason in the secured runs
    ax = fig.add_subplot(grid[2, 0])
    reasons = sorted(
        {
            r
            for run in ("secured", "relay")
            if run in runs
            for r in (runs[run]["security"] or {}).get("rejected", {})
        }
    )
    # Side by side, not stacked: on a log scale a stacked segment's length means nothing.
    shown = [(run, m) for run, m in (("secured", "insider"), ("relay", "relay")) if run in runs]
    ys = np.arange(len(reasons))
    height = 0.8 / max(1, len(shown))
    most = 10.0
    for k, (run, model) in enumerate(shown):
        counts = [(runs[run]["security"] or {}).get("rejected", {}).get(r, 0) for r in reasons]
        offset = (k - (len(shown) - 1) / 2) * height
        label = {"insider": "insider: vehicle-5 + ego-0", "relay": "relay: channel credential"}
        ax.barh(ys + offset, counts, height * 0.95, color=COLOURS[model], label=label[model])
        for y, count in zip(ys + offset, counts):
            ax.text(max(count, 0), y, f" {count}", va="center", fontsize=7)
        most = max(most, *counts)
    ax.set_yticks(ys)
    ax.set_yticklabels(reasons)
    ax.invert_yaxis()
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlim(0, most * 30)  # room for the labels and the legend
    ax.set_xlabel("packets the ego rejected (symlog scale)")
    ax.set_title("(d) Rejections by reason at the ego, secured runs", loc="left")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(axis="y", visible=False)

    # (e) the cost
    ax = fig.add_subplot(grid[2, 1])
    c = results["cost"]
    names = [
        ("seal", "digest"),
        ("seal", "certificate"),
        ("open", "digest"),
        ("open", "certificate"),
        ("open", "first certificate"),
    ]
    names = [n for n in names if n[1] in c[n[0]]]
    medians = [c[a][b]["median_us"] for a, b in names]
    p95 = [c[a][b]["p95_us"] for a, b in names]
    ys = np.arange(len(names))
    ax.barh(ys - 0.2, medians, 0.4, color="#1f77b4", label="median")
    ax.barh(ys + 0.2, p95, 0.4, color="#aec7e8", label="p95")
    for y, m, p in zip(ys, medians, p95):
        ax.text(p, y + 0.2, f" {p:.0f}", va="center", fontsize=7)
        ax.text(m, y - 0.2, f" {m:.0f}", va="center", fontsize=7)
    ax.set_yticks(ys)
    ax.set_yticklabels([f"{a} ({b})" for a, b in names])
    ax.invert_yaxis()
    ax.set_xlabel("microseconds per packet: Signer.seal and Verifier.open, by envelope")
    e = c["envelope_bytes"]
    share = results["share"]
    shares = "scored share: not measured (--runs)"
    if share["pass"] is not None:
        shares = (
            f"scored share: secured {share['share-secured']['share']:.3f}, insecure "
            f"{share['share-insecure']['share']:.3f} ({verdict(share['pass'])})"
        )
    ax.set_title("(e) The cost: CPU per packet, bytes, scored pairs", loc="left")
    ax.text(
        0.98,
        0.97,
        f"envelope: {e['digest']} B with a digest, {e['certificate']} B with the certificate;\n"
        f"{e['mean_at_one_certificate_per_second']:.0f} B per packet at one certificate per s "
        f"({100 * e['share_of_budget']:.1f} % of the budget)\n" + shares,
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize=8,
        bbox={"facecolor": "white", "edgecolor": "#c0c0c0"},
    )
    ax.set_xlim(0, max(p95) * 2.6)  # the right part for the box and the legend
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(axis="y", visible=False)
    fig.suptitle(
        f"v2x emulate under attack: {vehicles} vehicles for {duration:g} s, one attack per "
        "phase, measured at the ego",
        fontsize=13,
        fontweight="bold",
        x=0.01,
        ha="left",
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
