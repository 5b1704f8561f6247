"""`v2x`: the single front door of nope-v2x: every subcommand's flags, and main().

What each subcommand does is in v2x.commands (and v2x.emulate_commands for `emulate`,
`keys` and `router`). Imports of Zenoh's sessions, the world and torch stay inside the
commands: `v2x --help` must not pay them.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version

from v2x.cli_args import (
    budget,
    count,
    positive_float,
    positive_int,
    probability,
    run_id,
)
from v2x.commands import (
    BENCHMARKS,
    CommandError,
    cmd_bench,
    cmd_dataset,
    cmd_evaluate,
    cmd_scenarios,
    cmd_show,
    cmd_stats,
    cmd_train,
)
from v2x.emulate_commands import cmd_emulate, cmd_keys, cmd_router
from v2x.emulator.options import EmulateOptions
from v2x.outputs import OutputError
from v2x.shaper import DROP_POLICIES, MODES
from v2x.transport import DEFAULT_ENDPOINT, DEFAULT_SECURE_ENDPOINT

# the codec's quantizer names, listed here so `v2x --help` needs no codec import
QUANTIZER_CHOICES = ["float32", "float16", "int8", "int4", "sign", "pca", "pq"]


def package_version() -> str:
    try:
        return version("nope-v2x")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


WORLD_HELP = (
    "where roads and road users come from: builtin (default), sumo:NAME (a shipped SUMO "
    "scenario: grid, spider, random, highway) or sumo:PATH.sumocfg (your own)"
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="v2x", description="Bandwidth-constrained V2X emulator with NOPE pose estimation."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("dataset", help="generate a dataset of observation pairs, or of tracks")
    p.add_argument("--out", required=True, help="new directory to write")
    p.add_argument("--pairs", type=positive_int, help="number of pairs (train + test)")
    p.add_argument(
        "--sequences",
        action="store_true",
        help="tracks instead of pairs: consecutive steps of (ego, teammate) couples, with "
        "odometry (format version 2)",
    )
    p.add_argument("--tracks", type=positive_int, help="with --sequences: tracks (train + test)")
    p.add_argument(
        "--track-steps",
        type=positive_int,
        help="with --sequences: steps per track (default: SequenceConfig's, 100 = 10 s)",
    )
    p.add_argument("--seed", type=int, default=0, help="dataset seed (towns derive from it)")
    p.add_argument("--config", help="JSON file overriding the default world and sampling")
    p.add_argument("--world", help=WORLD_HELP)
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="processes building towns (default: all cores)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT if it holds a dataset (only once the new one is complete)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=cmd_dataset)

    p = sub.add_parser("stats", help="summarize a dataset")
    p.add_argument("dataset", help="dataset directory")
    p.add_argument("--split", choices=["train", "test"], help="one split only")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=cmd_stats)

    p = sub.add_parser(
        "show",
        help="draw one pair (both views, matches, bird's-eye view), with --track one track, "
        "or with --team one team frame of an emulation",
    )
    p.add_argument(
        "dataset", help="dataset directory; with --team, the --events log of `v2x emulate --team`"
    )
    p.add_argument("--pair", type=int, default=0, help="pair index within the split")
    p.add_argument(
        "--track",
        type=count,
        metavar="K",
        help="a dataset of tracks: draw track K (truth against the tracked estimate, its "
        "covariance ellipses, the single-frame poses, the error over time) instead of a pair",
    )
    p.add_argument(
        "--team",
        action="store_true",
        help="draw a team frame from above: every teammate's true pose and team estimate, "
        "the edges by source, those the cycle check removed (docs/team.md)",
    )
    p.add_argument(
        "--step",
        type=count,
        help="with --team: the frame's step (default: the one with the most teammates posed "
        "through others)",
    )
    p.add_argument("--split", choices=["train", "test"], default="test")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument(
        "--checkpoint",
        help="draw this model's matches and pose estimate (default: the truth; with --track, "
        "the shipped model)",
    )
    p.set_defaults(run=cmd_show)

    p = sub.add_parser("train", help="train NOPE on a dataset's train split (resumable)")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="checkpoint file; resumes if it exists")
    p.add_argument("--epochs", type=positive_int, help="default: TrainConfig's, 12")
    p.add_argument("--batch-size", type=positive_int, help="default: TrainConfig's, 32")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--dim", type=positive_int, help="embedding width d (default: NOPE.default_conf's, 128)"
    )
    p.add_argument(
        "--head",
        choices=["dustbin", "sigmoid"],
        help="assignment head: dual softmax with a dustbin (NOPE.default_conf's), or "
        "independent sigmoids",
    )
    p.add_argument("--max-pairs", type=positive_int, help="train on the first pairs only")
    p.add_argument("--time-limit", type=float, help="minutes; stop after the epoch past it")
    p.add_argument("--threads", type=positive_int, help="torch threads")
    p.add_argument(
        "--export",
        help="also write a small inference checkpoint here, with tau "
        "tuned on held-out training towns (nope/assets/nope-default.pt ships)",
    )
    p.add_argument(
        "--no-codec",
        action="store_true",
        help="train on clean graphs (no quantization noise in the loop)",
    )
    p.set_defaults(run=cmd_train)

    p = sub.add_parser("evaluate", help="score a model on a dataset, packets through the codec")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped model)")
    p.add_argument("--split", choices=["train", "test"], default="test")
    p.add_argument(
        "--quantizer",
        choices=QUANTIZER_CHOICES,
        help="force a quantizer (default: the best that fits the budget)",
    )
    p.add_argument("--budget", type=positive_int, help="bytes per teammate packet")
    p.add_argument("--max-pairs", type=positive_int, help="evaluate the first pairs only")
    p.add_argument(
        "--sequences",
        action="store_true",
        help="a dataset of tracks: single-frame and tracked decisions side by side",
    )
    p.add_argument("--max-tracks", type=positive_int, help="with --sequences: the first tracks")
    p.add_argument(
        "--decisions",
        metavar="JSON",
        help="with --sequences: a JSON object of nope.tracking.TrackedDecisions settings, "
        """e.g. '{"guided_fixes": false}', its "tracker" key TrackerConfig's, e.g. """
        """'{"tracker": {"estimate_drift": false}}' (default: their defaults)""",
    )
    p.add_argument("--json", required=True, help="metrics file to write (with the tau sweep)")
    p.set_defaults(run=cmd_evaluate)

    p = sub.add_parser("emulate", help="run vehicles, the channel and egos as processes over Zenoh")
    defaults = EmulateOptions()
    p.add_argument(
        "--vehicles",
        type=count,
        default=defaults.vehicles,
        help="vehicle processes (0: a host with only egos or the channel)",
    )
    p.add_argument(
        "--first-vehicle",
        type=count,
        default=defaults.first_vehicle,
        help="id of the first vehicle (multi-host runs)",
    )
    p.add_argument(
        "--egos", type=count, default=defaults.egos, help="ego processes; ego k is vehicle k"
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=defaults.duration_s,
        help="seconds of run (default %(default)s)",
    )
    p.add_argument(
        "--rate-mbps",
        type=positive_float,
        default=defaults.rate_bps / 1e6,
        help="radio rate, Mbit/s (default %(default)s)",
    )
    p.add_argument(
        "--budget",
        type=budget,
        default=defaults.budget,
        metavar="BYTES|auto",
        help="bytes per packet (default auto: the channel's share per vehicle)",
    )
    p.add_argument("--mode", choices=MODES, default=defaults.mode)
    p.add_argument("--drop-policy", choices=DROP_POLICIES, default=defaults.drop_policy)
    p.add_argument(
        "--loss", type=probability, default=defaults.loss, help="packet loss probability"
    )
    p.add_argument(
        "--queue-kb",
        type=positive_int,
        default=defaults.queue_limit_bytes // 1024,
        help="channel queue limit, KiB (1024 B; default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=defaults.seed, help="world seed")
    p.add_argument("--config", help="world configuration JSON (as for `v2x dataset --config`)")
    p.add_argument("--world", help=WORLD_HELP)
    p.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    p.add_argument(
        "--alternatives",
        type=positive_int,
        help="alternative poses of the ego's geometric matcher (default: the model's, 5 for "
        "the shipped one); 1 runs about twice as fast",
    )
    p.add_argument(
        "--trust-declared-noise",
        action="store_true",
        help="the egos assume the sensor noise teammates declare, without estimating it "
        "from verified matches (docs/sensors.md)",
    )
    p.add_argument(
        "--team",
        action="store_true",
        help="the ego also matches teammates with one another and keeps one pose graph of "
        "the team (docs/team.md)",
    )
    p.add_argument(
        "--team-pairs",
        type=count,
        metavar="N",
        help="with --team: teammate pairs decided per frame (default: pairs_per_frame of "
        "nope.team.TeamConfig; docs/team.md)",
    )
    p.add_argument(
        "--decisions",
        metavar="JSON",
        help="a JSON object of the egos' nope.tracking.TrackedDecisions settings, "
        """e.g. '{"guided_fixes": false}', its "tracker" key TrackerConfig's, e.g. """
        """'{"tracker": {"estimate_drift": false}}' (default: their defaults; """
        "docs/tracking.md)",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="join this router instead of starting one (repeatable)",
    )
    # dest run_id: `run` is the command's function (set_defaults below)
    p.add_argument(
        "--run", dest="run_id", type=run_id, help="run id (the same on every host of one run)"
    )
    p.add_argument("--epoch", type=float, help="wall-clock time of step 0 (multi-host runs)")
    p.add_argument("--no-channel", action="store_true", help="another host runs the channel")
    p.add_argument(
        "--grace",
        type=positive_float,
        default=defaults.grace_s,
        help="egos listen this long more, s (default %(default)s)",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="no signatures, TLS or access control: anyone on the router can inject, replay "
        "or forge packets (quick local runs; the report says so)",
    )
    p.add_argument(
        "--keys",
        metavar="DIR",
        help="the run's key store from `v2x keys` (multi-host runs; default: one made for "
        "this run)",
    )
    p.add_argument(
        "--channel-verifies",
        action="store_true",
        help="the channel also drops unverifiable packets before they take radio time",
    )
    p.add_argument("--report", help="write the report here (JSON)")
    p.add_argument("--events", help="write the merged event log here (JSON lines)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=cmd_emulate)

    p = sub.add_parser("keys", help="issue a run's certificate authority and certificates")
    p.add_argument("--out", required=True, metavar="DIR", help="the key store to create")
    p.add_argument("--vehicles", type=positive_int, required=True, help="vehicles to certify")
    p.add_argument("--first-vehicle", type=count, default=0, help="id of the first vehicle")
    p.add_argument("--egos", type=count, default=1, help="ego processes to certify (0..K-1)")
    p.add_argument(
        "--host",
        action="append",
        metavar="ADDRESS",
        help="an address clients reach the router at (repeatable; default 127.0.0.1)",
    )
    p.set_defaults(run=cmd_keys)

    p = sub.add_parser("router", help="run a Zenoh router for multi-host runs")
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"default {DEFAULT_ENDPOINT}, or {DEFAULT_SECURE_ENDPOINT} with --keys",
    )
    p.add_argument("--keys", metavar="DIR", help="secured: mutual TLS and the run's access control")
    p.add_argument("--run", dest="run_id", type=run_id, help="the run id (needed with --keys)")
    p.set_defaults(run=cmd_router)

    p = sub.add_parser("scenarios", help="generate the shipped SUMO scenarios (deterministic)")
    p.add_argument("--out", required=True, help="directory to write them into")
    p.set_defaults(run=cmd_scenarios)

    p = sub.add_parser("bench", help="run a benchmark from bench/")
    p.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    p.add_argument("--out", default="out/bench", help="directory for JSON and plots")
    p.add_argument("--quick", action="store_true", help="small size, for smoke tests")
    p.add_argument("extra", nargs=argparse.REMAINDER, help="passed on to the benchmark")
    p.set_defaults(run=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from nope.dataset import DatasetError
    from v2x.world import ConfigError

    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return run(args)
    except (CommandError, ConfigError, DatasetError, OutputError) as error:
        print(f"v2x {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"v2x {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`v2x stats d | head -1`): nothing left to say, and Python
        # must not complain again while flushing stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
