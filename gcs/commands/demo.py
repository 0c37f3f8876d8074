"""``gcs demo``: the whole service in under a minute, on the built-in simulator, with nothing to set up."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from typing import TYPE_CHECKING, Any

from gcs.ui.server import add_arguments as add_ui_arguments

if TYPE_CHECKING:
    from gcs.config import Fleet
    from gcs.fly.demo import FlightResult
    from gcs.fly.report import Report

EPILOG = """examples:
  gcs demo
  gcs demo --periods 4 --log demo.jsonl --plot demo.png
  gcs demo --json
  gcs demo --crowd walkers          # coherent groups: where planning ahead pays
  gcs demo --ui                     # and open http://127.0.0.1:8787/ to watch it

Starts 3 simulated UAV-BSs (built-in SITL, real MAVSDK over loopback UDP on free
ports), a synthetic crowd of 60 UEs, and flies short periods (T = 30 s of
simulated time, run 6x faster than real time), printing each period's
assignment and, at the end, the report (coverage vs the reactive baseline).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="fly the built-in SITL fleet over a synthetic crowd for a few short periods",
        description="End-to-end demo: built-in SITL fleet of 3, synthetic UEs, prediction, placement, "
        "Kuhn-Munkres repositioning, flight log and report.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--periods", type=int, default=4, help="periods after the initial placement (default 4)")
    p.add_argument("--vehicles", type=int, default=3, help="number of simulated UAV-BSs (default 3)")
    p.add_argument("--ues", type=int, default=60, help="synthetic UEs (default 60)")
    p.add_argument("--time-scale", type=float, default=6.0, help="simulated seconds per wall second (default 6)")
    p.add_argument("--predictor", default="cv", help="cv, last, kalman or esn:PATH.npz (default cv)")
    p.add_argument(
        "--crowd",
        default="synthetic",
        help="synthetic (default), walkers, vehicles, mix or egress: the kinds gcs bench value measures",
    )
    p.add_argument("--log", default="demo-flight.jsonl", help="flight log path (default demo-flight.jsonl)")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="also plot coverage over time (needs matplotlib)")
    p.add_argument("--json", action="store_true", help="JSON lines per period, then the report as JSON")
    add_ui_arguments(p, live=True)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from gcs.commands.fly import printer
    from gcs.errors import InputError
    from gcs.fly.demo import demo_feed, demo_fleet, fly_against_sitl, free_udp_ports
    from gcs.fly.log import FlightLog, read_log
    from gcs.fly.report import build_report, plot_report
    from gcs.fly.vehicle import quiet_mavsdk
    from gcs.textio import PLOT_SUFFIXES, output_path
    from gcs.ui.live import live_view
    from gcs.ui.server import options_of

    _check_sizes(args)
    ui = options_of(args) if args.ui is not None else None
    output_path(args.log, "flight log")
    if args.plot:
        output_path(args.plot, "plot", PLOT_SUFFIXES)
    quiet_mavsdk()
    fleet = demo_fleet(free_udp_ports(args.vehicles), ues=args.ues)
    from gcs.data.synthetic import CROWDS

    if args.crowd not in CROWDS:
        raise InputError(f"--crowd: unknown crowd {args.crowd!r}; expected one of {', '.join(CROWDS)}")
    feed = demo_feed(fleet, args.periods, args.time_scale, mix=CROWDS[args.crowd][1])
    log = FlightLog(args.log)
    t0 = time.monotonic()
    if not args.json:
        _announce(args, fleet)
    flight = fly_against_sitl(
        fleet,
        feed,
        log,
        periods=args.periods,
        time_scale=args.time_scale,
        on_period=printer(args.json),
        predictor=args.predictor,
        handle_signals=True,
    )

    async def with_view() -> Any:
        assert ui is not None
        async with live_view(log, ui, title=f"demo: {args.log}"):
            return await flight

    result = asyncio.run(flight if ui is None else with_view())
    rep = build_report(read_log(args.log))
    if args.plot:
        plot_report(rep, args.plot)
    _print_result(args, fleet, rep, result, t0)
    return 0 if result.summary.reason.endswith("done") else 1


def _check_sizes(args: argparse.Namespace) -> None:
    """Reject fleet/run sizes the demo cannot simulate, before anything is started."""
    from gcs.errors import InputError

    if not 1 <= args.vehicles <= 50:
        raise InputError(f"--vehicles: 1..50, got {args.vehicles}")
    if args.periods < 1 or args.ues < 1 or not args.time_scale > 0:
        raise InputError("--periods and --ues must be >= 1 and --time-scale > 0")


def _announce(args: argparse.Namespace, fleet: Fleet) -> None:
    """Say on stderr what is about to fly: connecting and takeoff take a while."""
    print(
        f"demo: {args.vehicles} simulated UAV-BSs, {args.ues} UEs, T = {fleet.period_s:g} s, lambda = {fleet.sample_interval_s:g} s, "
        f"tau = {fleet.sample_window_s:g} s, {args.time_scale:g}x real time; connecting, preflight, takeoff ...",
        file=sys.stderr,
        flush=True,
    )


def _print_result(args: argparse.Namespace, fleet: Fleet, rep: Report, result: FlightResult, t0: float) -> None:
    """The report (as JSON or a table), then where the log and plot went and what the vehicles did on exit."""
    from gcs.fly.report import format_report

    if args.json:
        print(json.dumps({"report": rep.to_dict()}, separators=(",", ":")))
    else:
        print()
        print(format_report(rep))
        print(
            f"\ndemo done in {time.monotonic() - t0:.1f} s; exit action {fleet.exit_action}: "
            + ", ".join(
                f"{k} {v.get('result') if isinstance(v, dict) else v}" for k, v in result.summary.exit_results.items()
            )
            + f"; log {args.log}"
            + (f"; plot {args.plot}" if args.plot else "")
        )
        print(
            f"one {args.crowd} crowd, one run: the gap between predictive and reactive changes from crowd to crowd."
            " What prediction buys, measured over many crowds and periods (and where it loses): gcs bench value,"
            " docs/value.md"
        )
