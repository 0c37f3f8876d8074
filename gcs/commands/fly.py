"""``gcs fly``: run the service -- keep the fleet over the UEs, period after period (or plan it dry)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from gcs.config import load_fleet
from gcs.errors import InputError
from gcs.ui.server import add_arguments as add_ui_arguments

EPILOG = """examples:
  gcs fly --fleet fleet_configs/sim-3.yaml --dry-run --periods 3
  gcs fly --fleet fleet_configs/sim-3.yaml --dry-run --json --feed csv:ues.csv
  gcs sim --fleet fleet_configs/sim-3.yaml &  gcs fly --fleet fleet_configs/sim-3.yaml --log flight.jsonl
  gcs report flight.jsonl
  gcs fly --fleet fleet_configs/sim-3.yaml --log flight.jsonl --ui      # operator view on http://127.0.0.1:8787/

--feed KIND[:ARG] overrides the fleet file's feed; the kinds:
{kinds}
Ctrl-C / SIGTERM sends every airborne vehicle the fleet's exit_action and closes the log.
"""


def register(sub: argparse._SubParsersAction) -> None:
    from gcs.feed import KINDS, usage

    kinds = "\n".join(f"  {k.usage:<18} {k.help}" for k in KINDS.values())
    p = sub.add_parser(
        "fly",
        help="run the controller: predict, place, reposition every period",
        description="Keep a fleet of UAV-BSs over moving UEs (the paper's Algorithm 1), live or --dry-run.",
        epilog=EPILOG.format(kinds=kinds),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", required=True, help="fleet YAML file")
    p.add_argument(
        "--dry-run", action="store_true", help="no vehicle connection: same planning, UAVs assumed to arrive"
    )
    p.add_argument("--json", action="store_true", help="one JSON line per period on stdout instead of tables")
    p.add_argument(
        "--periods",
        type=int,
        default=None,
        help="stop after N periods after the initial placement (default: until the feed ends or Ctrl-C)",
    )
    p.add_argument(
        "--feed",
        default=None,
        help=f"override the fleet file's feed: {usage()}",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="feed time compression (replay/synthetic); dry-run default: as fast as possible",
    )
    p.add_argument("--predictor", default=None, help="override prediction.model: cv, cv:W, last, kalman, esn:PATH.npz")
    p.add_argument(
        "--cost",
        choices=("distance", "energy"),
        default="distance",
        help="Kuhn-Munkres cost (default distance, as the paper)",
    )
    p.add_argument(
        "--log", default=None, help="flight log (JSON lines); default flight-<fleet name>.jsonl, none in --dry-run"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="synthetic feed length in feed seconds (default: enough for --periods, else 2 h)",
    )
    add_ui_arguments(p, live=True)
    p.set_defaults(func=main)


def feed_duration_s(fleet: Any, periods: int | None, explicit: float | None) -> float:
    if explicit is not None:
        if not explicit > 0:
            raise InputError(f"--duration: must be positive, got {explicit}")
        return explicit
    if periods is not None:
        return (periods + 2) * fleet.period_s + fleet.sample_interval_s
    return 7200.0


def fmt_ll(p: list[float]) -> str:
    return f"{p[0]:.6f},{p[1]:.6f}"


#: Above this many vehicles the period table shows a summary line and only the exceptions.
MAX_TABLE_ROWS = 20


def table(rec: dict[str, Any]) -> str:
    """One period as a readable table (UAV, from, to, distance, energy, UEs covered)."""
    head = f"period {rec['period']}  feed t={rec['feed_t']:.0f} s  UEs {rec.get('n_ues', 0)}  coverage {100 * rec.get('coverage_ratio', 0):.1f}%"
    if rec.get("prediction"):
        head += f"  (predicted {rec['prediction']['lead_s']:.0f} s ahead, mean shift {rec['prediction']['mean_shift_m']:.0f} m)"
    lines = [head, f"  {'UAV':<8} {'from':<22} {'to':<22} {'dist m':>8} {'energy kJ':>10} {'UEs':>5}  result"]
    rows = rec["rows"]
    if len(rows) > MAX_TABLE_ROWS:  # a big fleet: the summary, then only the vehicles that need a look
        ok = [r for r in rows if r["result"] in ("ACCEPTED", "ASSUMED")]
        lines.insert(1, f"  {len(rows)} repositions, {len(ok)} acknowledged; rows below: the others (all in --json)")
        rows = [r for r in rows if r not in ok]
    for r in rows:
        lines.append(
            f"  {r['uav']:<8} {fmt_ll(r['from']):<22} {fmt_ll(r['to']):<22} {r['distance_m']:>8.1f} {r['energy_j'] / 1e3:>10.2f} {r['ues_covered']:>5d}  {r['result']}"
        )
    tot_d = sum(r["distance_m"] for r in rec["rows"])
    tot_e = sum(r["energy_j"] for r in rec["rows"])
    lines.append(f"  {'total':<8} {'':<22} {'':<22} {tot_d:>8.1f} {tot_e / 1e3:>10.2f}")
    for n in rec.get("notes", []) or []:
        lines.append(f"  note: {n}")
    if rec.get("note"):
        lines.append(f"  note: {rec['note']}")
    return "\n".join(lines)


def printer(as_json: bool):
    def out(rec: dict[str, Any]) -> None:
        if as_json:
            print(json.dumps(rec, separators=(",", ":")), flush=True)
        else:
            print(table(rec), flush=True)

    return out


def main(args: argparse.Namespace) -> int:
    from gcs.feed import open_feed, parse_feed_arg
    from gcs.fly.controller import Controller, DryFleet, LiveFleet, RunOptions, run
    from gcs.fly.log import FlightLog
    from gcs.fly.vehicle import quiet_mavsdk
    from gcs.ui.live import run_with_view
    from gcs.ui.server import options_of

    fleet = load_fleet(args.fleet)
    ui = options_of(args) if args.ui is not None else None
    if args.periods is not None and args.periods < 0:
        raise InputError(f"--periods: must be >= 0, got {args.periods}")
    kind, arg = parse_feed_arg(args.feed) if args.feed else (None, None)
    speed = args.speedup if args.speedup is not None else (math.inf if args.dry_run else None)
    feed = open_feed(
        fleet,
        feed_duration_s(fleet, args.periods, args.duration),
        kind=kind,
        arg=arg,
        speedup=speed,
        source=str(args.fleet),
    )
    log_path = args.log if args.log is not None else (None if args.dry_run else f"flight-{fleet.name}.jsonl")
    log = FlightLog(log_path, keep_records=False)  # the service may run for days: records go to the file only
    ex = DryFleet(fleet, log) if args.dry_run else LiveFleet(fleet, log)
    if not args.dry_run:
        quiet_mavsdk()
    try:
        ctl = Controller(
            fleet,
            feed,
            ex,
            log,
            RunOptions(periods=args.periods, cost=args.cost, predictor=args.predictor, on_period=printer(args.json)),
        )
    except InputError as err:  # a fleet-file field the config could not check (a predictor spec): name the file
        raise InputError(f"{args.fleet}: {err}" if str(err).startswith("prediction.") else str(err)) from None
    summary = run(ctl) if ui is None else run_with_view(ctl, ui, title=f"{fleet.name}: {log_path or 'no log file'}")
    done = f"{summary.periods} period(s) done"
    reason = summary.reason if summary.reason != done else "as asked"
    print(f"stopped ({reason}): {done}" + (f"; log {log_path}" if log_path else ""), file=sys.stderr)
    return 0
