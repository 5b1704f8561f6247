"""The `v2x` subcommands that run the emulation's processes and secure them: `emulate`,
`keys` and `router`. Their flags are in v2x.cli; the shared pieces (CommandError, the
world and decision flags' parsers) in v2x.commands.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading

from v2x.commands import CommandError, tracked_decisions, warn, world_backend
from v2x.emulator.options import EmulateOptions
from v2x.outputs import check_directory, check_file


def cmd_emulate(args: argparse.Namespace) -> int:
    import codec
    from v2x.emulator.orchestrator import emulate
    from v2x.transport import accepts_connections
    from v2x.world import DatasetConfig, WorldConfig

    world = DatasetConfig.load(args.config).world if args.config else WorldConfig()
    if args.world:
        world.backend = world_backend(args.world)
    if not (args.vehicles or args.egos or not args.no_channel):
        raise CommandError("nothing to run on this host: no vehicles, no egos and --no-channel")
    if args.team_pairs is not None and not args.team:
        raise CommandError("--team-pairs sets the team layer's budget: it needs --team")
    tracked_decisions(args.decisions)  # refused here, before anything starts
    last = args.first_vehicle + args.vehicles
    if last > world.connected_vehicles or args.egos > world.connected_vehicles:
        raise CommandError(
            f"the world has {world.connected_vehicles} connected vehicles "
            f"(0..{world.connected_vehicles - 1}); asked for vehicles up to {last - 1} and "
            f"{args.egos} egos. For more, pass --config with a world of more "
            '"connected_vehicles" (examples/world.json shows the keys)'
        )
    smallest = codec.smallest_packet_size(world.feature_dim, odometry=True)  # vehicles send it
    if args.budget is not None and args.budget < smallest:
        raise CommandError(
            f"--budget {args.budget} is below the smallest packet ({smallest} bytes): no "
            "vehicle could send anything"
        )
    for endpoint in args.connect or []:
        if not accepts_connections(endpoint, 2.0):
            raise CommandError(
                f"--connect {endpoint}: nothing accepts connections there; start "
                f"`v2x router --listen {endpoint}` first"
            )
    if args.insecure and (args.keys or args.channel_verifies):
        flag = "--keys" if args.keys else "--channel-verifies"
        raise CommandError(f"--insecure and {flag} contradict each other: pick one")
    if args.keys:
        _check_key_store(args.keys, range(args.first_vehicle, last), range(args.egos))
    elif args.connect and not args.insecure:
        raise CommandError(
            "a secured run over --connect needs the run's key store: issue one with "
            "`v2x keys --out DIR ...`, give every host --keys DIR, or pass --insecure"
        )
    if args.egos and args.vehicles + args.first_vehicle <= 1 and not args.connect:
        warn("emulate", "a lone ego: with no teammate vehicle there are no pairs to score")
    if args.report:
        check_file(args.report, f"--report {args.report}")
    if args.events:
        check_file(args.events, f"--events {args.events}")
        check_directory(f"{args.events}.parts", f"--events {args.events}")
    options = EmulateOptions(
        vehicles=args.vehicles,
        first_vehicle=args.first_vehicle,
        egos=args.egos,
        duration_s=args.duration,
        rate_bps=args.rate_mbps * 1e6,
        budget=args.budget,
        mode=args.mode,
        drop_policy=args.drop_policy,
        loss=args.loss,
        queue_limit_bytes=args.queue_kb * 1024,
        seed=args.seed,
        checkpoint=args.checkpoint,
        alternatives=args.alternatives,
        team=args.team,
        estimate_noise=not args.trust_declared_noise,
        team_pairs=args.team_pairs,
        decisions=json.loads(args.decisions) if args.decisions else {},
        connect=args.connect or [],
        run=args.run_id,
        epoch=args.epoch,
        channel=not args.no_channel,
        world_config=args.config,
        world=world.backend,
        report_path=args.report,
        events_path=args.events,
        grace_s=args.grace,
        progress=not args.quiet,
        insecure=args.insecure,
        keys=args.keys,
        channel_verifies=args.channel_verifies,
    )
    _, status = emulate(options, printer=lambda line: print(line, flush=True))
    return status


def _check_key_store(keys: str, vehicles: range, egos: range) -> None:
    """The key store opens and certifies every vehicle and ego this host starts."""
    from v2x.identity import KeyStore

    try:
        store = KeyStore(keys)
        missing_vehicles = sorted(set(vehicles) - set(store.vehicles()))
        missing_egos = sorted(set(egos) - set(store.egos()))
    except ValueError as error:
        raise CommandError(f"--keys {keys}: {error}") from None
    if missing_vehicles or missing_egos:
        raise CommandError(
            f"--keys {keys} has no certificate for vehicles {missing_vehicles} and egos "
            f"{missing_egos}; issue the store for the whole team (`v2x keys --vehicles N`)"
        )


def cmd_keys(args: argparse.Namespace) -> int:
    from v2x.identity import issue

    check_directory(args.out, f"--out {args.out}")
    vehicles = range(args.first_vehicle, args.first_vehicle + args.vehicles)
    hosts = args.host or ["127.0.0.1"]
    try:
        store = issue(args.out, vehicles, range(args.egos), hosts=hosts)
    except ValueError as error:
        raise CommandError(f"--out {args.out}: {error}") from None
    print(
        f"v2x keys: a CA and certificates for the router ({', '.join(hosts)}), the channel, "
        f"vehicles {vehicles.start}..{vehicles.stop - 1} and egos 0..{args.egos - 1} in "
        f"{store.directory}"
    )
    print("  give every host the whole directory but ca-key.pem, which only issues more")
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    import zenoh

    from v2x.transport import (
        DEFAULT_ENDPOINT,
        DEFAULT_SECURE_ENDPOINT,
        access_control,
        run_router,
        zenoh_error_text,
    )

    credentials = acl = None
    if args.keys:
        from codec.principals import ROUTER
        from v2x.identity import KeyStore

        if not args.run_id:
            raise CommandError("--keys needs --run ID: the access control names the run's keys")
        try:
            store = KeyStore(args.keys)
            credentials = store.credentials(ROUTER)
            acl = access_control(args.run_id, store.vehicles(), store.egos())
        except ValueError as error:
            raise CommandError(f"--keys {args.keys}: {error}") from None
    listen = args.listen or [DEFAULT_SECURE_ENDPOINT if args.keys else DEFAULT_ENDPOINT]
    stop = threading.Event()
    # Ctrl-C, or SIGTERM from a service manager: both close the session cleanly.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    def listening() -> None:
        print(f"v2x router: listening on {', '.join(listen)}; Ctrl-C to stop", flush=True)

    try:
        run_router(
            listen, stop, on_listening=listening, credentials=credentials, access_control=acl
        )
    except zenoh.ZError as error:  # a malformed endpoint, an address in use or not ours
        message = f"cannot listen on {', '.join(listen)}: {zenoh_error_text(error)}"
        raise CommandError(message) from None
    print("v2x router: stopped", flush=True)
    return 0
