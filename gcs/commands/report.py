"""``gcs report LOG``: distance, energy and coverage of a flight, against the reactive (no-prediction) baseline."""

from __future__ import annotations

import argparse
import json

EPILOG = """examples:
  gcs report flight-sim-3.jsonl
  gcs report flight-sim-3.jsonl --json
  gcs report flight-sim-3.jsonl --plot coverage.png

Coverage is measured on the ACTUAL UE positions the log recorded; the reactive
baseline re-plans on the UEs' current positions at each decision (no prediction).
A log cut short by a crash is reported as far as it goes (marked INCOMPLETE).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="summarise a flight log: distance, energy, coverage vs the reactive baseline",
        description="Summarise a gcs flight log (JSON lines).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", help="flight log written by gcs fly / gcs demo")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument(
        "--plot", metavar="OUT.png", default=None, help="also write coverage over time as a PNG (needs matplotlib)"
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from gcs.fly.log import read_log
    from gcs.fly.report import build_report, format_report, plot_report
    from gcs.textio import PLOT_SUFFIXES, output_path

    if args.plot:
        output_path(args.plot, "plot", PLOT_SUFFIXES)  # before the work: a bad --plot is refused at once
    rep = build_report(read_log(args.log))
    if args.plot:
        plot_report(rep, args.plot)
    if args.json:
        print(json.dumps(rep.to_dict(), separators=(",", ":")))
    else:
        print(format_report(rep))
        if args.plot:
            print(f"  plot: {args.plot}")
    return 0
