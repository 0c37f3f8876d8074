"""``gcs assign``: Kuhn-Munkres from current UAV positions to target positions (two CSV files)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gcs.config import Airframe
from gcs.errors import InputError
from gcs.plan.period import COSTS, assign_positions
from gcs.ue_csv import read_points_csv

EPILOG = """\
example (the paper's Section IV-B, Table I):
  gcs assign examples/paper_current.csv examples/paper_predicted.csv
  gcs assign examples/paper_current.csv examples/paper_predicted.csv --cost energy --json

Both files have a header row id,lat,lon. Rectangular problems are fine: with more
current positions than targets some UAVs get none, and the other way round.
Energy uses the default rotary-wing airframe (Zeng et al. 2019) at its cruise speed.
At most 4000 x 4000 pairs (a dense cost matrix of 128 MB; Kuhn-Munkres is cubic).
"""

MAX_PAIRS = 4000 * 4000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "assign",
        help="minimum-cost matching of current UAV positions to target positions",
        description="Kuhn-Munkres assignment of UAVs (CURRENT.csv) to targets (TARGETS.csv), by geodesic distance or reposition energy.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("current", metavar="CURRENT.csv", help="current UAV positions: id,lat,lon")
    p.add_argument("targets", metavar="TARGETS.csv", help="target positions: id,lat,lon")
    p.add_argument("--cost", choices=COSTS, default="distance", help="what to minimise (default: distance)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cur = read_points_csv(args.current)
    tgt = read_points_csv(args.targets)
    n_pairs = len(cur.ids) * len(tgt.ids)
    if n_pairs > MAX_PAIRS:
        big = args.current if len(cur.ids) >= len(tgt.ids) else args.targets
        raise InputError(
            f"{big}: {len(cur.ids)} current x {len(tgt.ids)} target positions is {n_pairs:,} pairs; "
            f"the limit is {MAX_PAIRS:,} (e.g. 4000 x 4000)"
        )
    pairs, total_d, total_e = assign_positions(
        cur.latlon, tgt.latlon, args.cost, Airframe(), row_names=cur.ids, col_names=tgt.ids
    )
    rows: list[dict[str, Any]] = [
        {"uav": cur.ids[i], "target": tgt.ids[j], "distance_m": d, "energy_j": e} for i, j, d, e in pairs
    ]
    out = {
        "pairs": rows,
        "total_distance_m": total_d,
        "total_energy_j": total_e,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    w = max([5] + [len(p["uav"]) for p in rows])
    wt = max([6] + [len(p["target"]) for p in rows])
    print(f"{'uav':<{w}}  {'target':<{wt}}  {'distance_m':>10}  {'energy_kJ':>9}")
    for p in rows:
        print(f"{p['uav']:<{w}}  {p['target']:<{wt}}  {p['distance_m']:>10.1f}  {p['energy_j'] / 1e3:>9.2f}")
    print(f"{'total':<{w}}  {'':<{wt}}  {total_d:>10.1f}  {total_e / 1e3:>9.2f}")
    matched = {p["uav"] for p in rows}
    left = [i for i in cur.ids if i not in matched]
    if left:
        print(f"no target: {', '.join(left)}")
    return 0
