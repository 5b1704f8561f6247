"""The report's "security" section: what the egos (and the channel, when it verifies)
accepted and refused in a secured run, or the warning that nothing was checked.

From the events (docs/emulator.md, "The event log"):

- `rejected`, one per refused packet: proc ("ego-<k>" or "channel"), sender (the vehicle
  id of the key), reason, bytes;
- `ego_stop`: the ego's totals, verified (packets whose signature, certificate, freshness
  and replay checks passed), rejected {reason: n}, unknown_signers {sender: n};
- the channel's `stats`: rejected {reason: n}.

A process's totals at its stop are its own word on everything it checked; one killed
before its stop has only its events, so those are counted instead.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

INSECURE_WARNING = (
    "insecure run: packets were not signed or verified; anyone on the router could "
    "inject, replay or forge them"
)


class Tally:
    """One receiver's checks: counted from its events, and its own totals once it stops."""

    def __init__(self) -> None:
        self.rejected_events: Counter[str] = Counter()  # reason -> n
        self.unknown_signer_events: Counter[str] = Counter()  # sender -> n
        self.accepted_events = 0  # "arrival" events: in a secured run, all were verified
        self.totals: dict[str, Any] | None = None  # from its stop event

    def rejected(self) -> Counter[str]:
        if self.totals is not None and "rejected" in self.totals:
            return Counter(self.totals["rejected"])
        return self.rejected_events

    def unknown_signers(self) -> Counter[str]:
        if self.totals is not None and "unknown_signers" in self.totals:
            return Counter(self.totals["unknown_signers"])
        return self.unknown_signer_events

    def verified(self) -> int:
        if self.totals is not None and "verified" in self.totals:
            return int(self.totals["verified"])
        return self.accepted_events


class SecurityFold:
    """Folds the events into the security section."""

    def __init__(self, insecure: bool):
        self.insecure = insecure
        self.egos: dict[str, Tally] = {}
        self.channel = Tally()

    def _ego(self, ego: Any) -> Tally:
        return self.egos.setdefault(str(ego), Tally())

    def add(self, e: dict[str, Any]) -> None:
        kind, proc = e.get("event"), e.get("proc", "")
        if kind == "rejected":
            tally = self.channel if proc == "channel" else self._ego(e.get("ego"))
            tally.rejected_events[e["reason"]] += 1
            if e["reason"] == "unknown_signer":
                tally.unknown_signer_events[str(e["sender"])] += 1
        elif kind == "arrival":
            self._ego(e["ego"]).accepted_events += 1
        elif kind == "ego_stop":
            self._ego(e["ego"]).totals = e
        elif kind == "stats" and proc == "channel":
            self.channel.totals = e

    def rejected_so_far(self) -> int:
        """The egos' rejected events up to now, for the live progress line."""
        return sum(sum(t.rejected_events.values()) for t in self.egos.values())

    def build(self) -> dict[str, Any]:
        rejected: Counter[str] = Counter()
        unknown_signers: Counter[str] = Counter()
        for tally in self.egos.values():
            rejected.update(tally.rejected())
            unknown_signers.update(tally.unknown_signers())
        section: dict[str, Any] = {
            "mode": "insecure" if self.insecure else "secure",
            # An insecure ego checks nothing, so none of its arrivals were verified.
            "verified": 0 if self.insecure else sum(t.verified() for t in self.egos.values()),
            "rejected": dict(sorted(rejected.items())),
            "rejected_total": sum(rejected.values()),
            "channel_rejected": dict(sorted(self.channel.rejected().items())),
            "unknown_signers": dict(sorted(unknown_signers.items())),
        }
        if self.insecure:
            section["warning"] = INSECURE_WARNING
        return section


def security_line(s: dict[str, Any]) -> str:
    """The summary's security line."""
    if s["mode"] == "insecure":
        return "  security  INSECURE: packets were not signed or verified"
    line = f"  security  secure: {s['verified']} packets verified, {s['rejected_total']} rejected"
    if s["rejected"]:
        line += " (" + ", ".join(f"{r} {n}" for r, n in s["rejected"].items()) + ")"
    if s["channel_rejected"]:
        line += f"; channel rejected {sum(s['channel_rejected'].values())}"
    return line
