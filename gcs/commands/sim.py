"""``gcs sim``: run the built-in simulated fleet (one asyncio process) until Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys

from gcs.errors import InputError

EPILOG = """\
examples:
  gcs sim --count 3                                 # vehicles 1..3 -> UDP 14540..14542
  gcs sim --count 10 --home 39.9845,116.3155,50 --spread 20
  gcs sim --fleet fleet_configs/sim-3.yaml          # homes, system ids, ports from the fleet file
  gcs sim --count 2 --bat-drain 20 --time-scale 5   # fast drain, physics 5x wall time
  gcs sim --count 12 --shared-port 14549            # all 12 send to one ground port (radio mesh, PX4 SITL >= 10)

Vehicle i has MAVLink system id i+1 and sends to 127.0.0.1:(base-port+i), like PX4 SITL
instance i; connect MAVSDK with udpin://127.0.0.1:14540+i (one connection per port:
vehicles that share a port share one link and are told apart by system id). Faults can also be set at run
time through the SIM_* parameters (see sitl/README.md).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="run the built-in simulated PX4-like fleet (MAVLink over UDP)",
        description="Run simulated PX4-like multicopters that MAVSDK can fly, until Ctrl-C.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--count", type=int, default=None, help="number of vehicles (default 1)")
    src.add_argument("--fleet", metavar="FLEET.yaml", help="take vehicles from a fleet file")
    p.add_argument("--base-port", type=int, default=14540, help="ground port of vehicle 0 (default 14540)")
    p.add_argument(
        "--shared-port",
        type=int,
        default=None,
        metavar="P",
        help="every vehicle sends to this one ground port (each from its own socket, as PX4 SITL instances >= 10); "
        "the ground side tells them apart by system id",
    )
    p.add_argument(
        "--home",
        default="47.397742,8.545594,488.0",
        metavar="LAT,LON,ALT_AMSL",
        help="home of vehicle 0 (default PX4 SITL's Zurich home)",
    )
    p.add_argument("--spread", type=float, default=5.0, metavar="M", help="metres between homes, eastward (default 5)")
    p.add_argument("--time-scale", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter on every vehicle"
    )
    p.add_argument(
        "--rates",
        choices=("normal", "onboard"),
        default="normal",
        help="PX4 mavlink-mode default stream rates: normal (GCS link, ~31 msg/s) or onboard "
        "(PX4 SITL's 14540 API link, ~222 msg/s; ticks at 100 Hz)",
    )
    p.add_argument(
        "--tick-hz", type=float, default=None, help="physics/stream tick rate (default 50, 100 with --rates onboard)"
    )
    p.add_argument("--log-commands", action="store_true", help="print every command received and its result")
    from sitl.faults import add_fault_arguments

    add_fault_arguments(p)
    p.set_defaults(func=run)


def _parse_home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(x) for x in parts)
    except ValueError:
        raise InputError(f"--home: expected LAT,LON,ALT_AMSL, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"--home: ({lat}, {lon}) is not a valid latitude/longitude")
    return lat, lon, alt


def _parse_params(items: list[str]) -> dict[str, float]:
    from sitl.params import DEFAULTS

    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise InputError(f"--param: expected NAME=VALUE, got {item!r}")
        if name not in DEFAULTS:
            raise InputError(f"--param: unknown parameter {name!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"--param {name}: not a number: {value!r}") from None
    return out


def build_configs(args: argparse.Namespace) -> list:
    from gcs.config import load_fleet
    from sitl.faults import faults_from_args
    from sitl.runner import specs_from_fleet, specs_from_homes, spread_homes

    faults = faults_from_args(args)
    params = _parse_params(args.param)
    if args.fleet:
        if args.shared_port is not None:
            raise InputError(
                "--shared-port: not with --fleet (give the vehicles the same connection in the fleet file)"
            )
        fleet = load_fleet(args.fleet)
        try:
            cfgs = specs_from_fleet(fleet, faults, params)
        except ValueError as err:
            raise InputError(f"{args.fleet}: {err}") from None
    else:
        count = 1 if args.count is None else args.count
        if not 1 <= count <= 254:
            raise InputError(f"--count: must be 1..254, got {count}")
        if args.shared_port is not None and not 1024 <= args.shared_port <= 65535:
            raise InputError(f"--shared-port: must be 1024..65535, got {args.shared_port}")
        if args.shared_port is None and not 1024 <= args.base_port <= 65535 - count:
            raise InputError(f"--base-port: {args.base_port} leaves no room for {count} ports")
        lat, lon, alt = _parse_home(args.home)
        cfgs = specs_from_homes(
            spread_homes(lat, lon, alt, count, args.spread),
            args.base_port,
            ports=None if args.shared_port is None else [args.shared_port] * count,
            faults=faults,
            params=params,
            log_commands=args.log_commands,
        )
    for c in cfgs:
        c.log_commands = args.log_commands
        c.rates = args.rates
    if args.time_scale <= 0:
        raise InputError(f"--time-scale: must be positive, got {args.time_scale}")
    return cfgs


def run(args: argparse.Namespace) -> int:
    from sitl.runner import run_fleet

    cfgs = build_configs(args)
    tick_hz = args.tick_hz or (100.0 if args.rates == "onboard" else 50.0)
    if not 1.0 <= tick_hz <= 1000.0:
        raise InputError(f"--tick-hz: must be 1..1000, got {tick_hz}")

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        for c in cfgs:
            print(
                f"vehicle sysid {c.system_id}: home {c.home_lat_deg:.6f},{c.home_lon_deg:.6f},{c.home_alt_amsl_m:.1f} "
                f"-> udp 127.0.0.1:{c.port}  (MAVSDK: udpin://127.0.0.1:{c.port})",
                file=sys.stderr,
                flush=True,
            )
        print(f"simulating {len(cfgs)} vehicle(s); Ctrl-C to stop", file=sys.stderr, flush=True)
        await run_fleet(cfgs, time_scale=args.time_scale, tick_hz=tick_hz, stop=stop)
        print("stopped", file=sys.stderr, flush=True)

    asyncio.run(main())
    return 0
