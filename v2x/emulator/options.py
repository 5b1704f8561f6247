"""What one emulation run is asked to do. The channel's defaults are the shaper's own."""

from __future__ import annotations

from dataclasses import dataclass, field

from v2x.shaper import ShaperConfig

# The shaper's defaults, read once: the emulator's flags never restate them.
SHAPER_DEFAULTS = ShaperConfig()


@dataclass
class EmulateOptions:
    """One run; the command-line flags map onto these fields one to one."""

    vehicles: int = 4
    first_vehicle: int = 0  # vehicles first_vehicle .. first_vehicle + vehicles - 1
    egos: int = 1  # ego k is connected vehicle k
    duration_s: float = 10.0
    rate_bps: float = SHAPER_DEFAULTS.rate_bps
    budget: int | None = None  # bytes per packet; None = auto
    mode: str = SHAPER_DEFAULTS.mode
    drop_policy: str = SHAPER_DEFAULTS.drop_policy
    loss: float = SHAPER_DEFAULTS.loss
    queue_limit_bytes: int = SHAPER_DEFAULTS.queue_limit_bytes
    seed: int = 0
    checkpoint: str | None = None
    alternatives: int | None = None  # the ego matcher's alternative poses; None: the model's
    team: bool = False  # the egos run the team layer (v2x.ego_team)
    estimate_noise: bool = True  # the egos estimate teammates' sensor noise (v2x.ego)
    team_pairs: int | None = None  # its teammate pairs per frame; None: TeamConfig's
    # the egos' nope.tracking.TrackedDecisions overrides, e.g. {"guided_fixes": False}
    decisions: dict = field(default_factory=dict)
    connect: list[str] = field(default_factory=list)  # empty: start an embedded router
    run: str | None = None  # run id; random when None
    epoch: float | None = None  # wall-clock time of step 0; None: as soon as all are ready
    channel: bool = True  # False on hosts that only contribute vehicles (multi-host runs)
    world_config: str | None = None  # JSON file as for `v2x dataset --config`
    world: str | None = None  # --world, canonical (v2x.world.sumo_scenario); None: the config's
    report_path: str | None = None
    events_path: str | None = None
    # Security. A secured run (the default) signs every packet, verifies it at the egos,
    # and runs Zenoh with mutual TLS and access control; insecure runs none of it.
    insecure: bool = False
    keys: str | None = None  # a key store from `v2x keys`; None: issue one for this run
    channel_verifies: bool = False  # the channel also drops unverifiable packets
    grace_s: float = 1.0  # egos keep listening this long after the last capture
    startup_timeout_s: float = 120.0
    progress: bool = True

    def team_config(self) -> dict | None:
        """The egos' TeamConfig overrides; None without the team layer."""
        if not self.team:
            return None
        return {} if self.team_pairs is None else {"pairs_per_frame": self.team_pairs}

    def shaper_config(self) -> ShaperConfig:
        """The channel these options describe."""
        return ShaperConfig(
            rate_bps=self.rate_bps,
            mode=self.mode,
            drop_policy=self.drop_policy,
            loss=self.loss,
            queue_limit_bytes=self.queue_limit_bytes,
            seed=self.seed,
        )
