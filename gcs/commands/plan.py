"""``gcs plan``: one dry-run planning period from a UE snapshot, through the same ``plan_period`` as flight."""

from __future__ import annotations

import argparse
import json

import numpy as np

from gcs.config import Fleet, load_fleet
from gcs.errors import InputError
from gcs.plan.cluster import UEClusterer
from gcs.plan.period import COSTS, UavState, fence_of, plan_period
from gcs.plan.placement import DensityAwarePlacement, serve_ues
from gcs.plan.radio import coverage_radius_m
from gcs.textio import PLOT_SUFFIXES, output_path, save_figure
from gcs.ue_csv import read_points_csv

EPILOG = """\
example:
  gcs plan --fleet fleet_configs/sim-3.yaml --ues examples/ues-beijing.csv
  gcs plan --fleet fleet_configs/sim-3.yaml --ues examples/ues-beijing.csv --cost energy --json
  gcs plan --fleet fleet_configs/sim-3.yaml --ues examples/ues-beijing.csv --compare
  gcs plan --fleet fleet_configs/sim-3.yaml --ues examples/ues-beijing.csv --plot plan.png

UAVs start at their configured home positions with --battery-pct charge (default 100).
The UE file has a header row id,lat,lon. The JSON has "targets" (lat, lon,
coverage_radius_m, ues_covered, cluster_size), "pairs" (uav, target, distance_m,
energy_j), "coverage_ratio", totals, "unassigned" and "notes" (what safety changed).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="one dry-run planning period: cluster, place, assign",
        description="Cluster a UE snapshot into one cluster per UAV-BS, place each UAV-BS density-aware, "
        "keep targets inside the geofence, exclude battery-infeasible pairs and assign by Kuhn-Munkres.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", required=True, metavar="FLEET.yaml", help="fleet file")
    p.add_argument("--ues", required=True, metavar="UES.csv", help="UE snapshot: id,lat,lon")
    p.add_argument("--cost", choices=COSTS, default="distance", help="assignment cost (default: distance)")
    p.add_argument("--battery-pct", type=float, default=100.0, help="charge of every UAV at the start (default: 100)")
    p.add_argument(
        "--compare",
        action="store_true",
        help="also compare exact, approximate and K-means-centroid placement on the same clusters",
    )
    p.add_argument(
        "--plot", metavar="FILE.png", help="draw UEs, coverage disks, moves and the fence (needs the 'plot' extra)"
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def plot_plan(path: str, fleet: Fleet, ue_latlon: np.ndarray, uavs: list[UavState], plan) -> None:
    """UEs (served ones dark), each target's coverage disk, each UAV's move, the fence; local metres."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'uavbs-gcs[plot]'") from None
    fence = fence_of(fleet.geofence)
    frame = fence.local
    ue = frame.points_xy(ue_latlon[:, 0], ue_latlon[:, 1])
    tg = (
        frame.points_xy([t.lat for t in plan.targets], [t.lon for t in plan.targets])
        if plan.targets
        else np.zeros((0, 2))
    )
    served = (
        serve_ues(ue, tg, plan.targets[0].coverage_radius_m, fleet.placement.capacity_users) >= 0
        if plan.targets
        else np.zeros(len(ue), bool)
    )
    fig, ax = plt.subplots(figsize=(7, 7))
    ring = frame.points_xy([v[0] for v in fleet.geofence.inclusion], [v[1] for v in fleet.geofence.inclusion])
    ax.plot(ring[:, 0], ring[:, 1], "k-", lw=1, label="geofence")
    for zone in fleet.geofence.exclusions:
        z = frame.points_xy([v[0] for v in zone], [v[1] for v in zone])
        ax.fill(z[:, 0], z[:, 1], color="red", alpha=0.2)
    ax.scatter(ue[~served, 0], ue[~served, 1], s=6, c="0.7", label="UE, not served")
    ax.scatter(ue[served, 0], ue[served, 1], s=6, c="tab:blue", label="UE, served")
    for j, t in enumerate(plan.targets):
        ax.add_patch(plt.Circle(tuple(tg[j]), t.coverage_radius_m, fill=False, color="tab:green"))
        ax.annotate(f"{j}: {t.ues_covered}", tuple(tg[j]), ha="center", va="center", fontsize=8)
    start = {u.id: frame.points_xy(u.lat, u.lon)[0] for u in uavs}
    for p in plan.pairs:
        a, b = start[p.uav], tg[p.target]
        ax.annotate("", b, a, arrowprops={"arrowstyle": "->", "color": "tab:orange"})
        ax.annotate(p.uav, tuple(a), fontsize=8, color="tab:orange")
    ax.set_aspect("equal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_title(f"{fleet.name}: coverage {100 * plan.coverage_ratio:.1f}%, moves {plan.total_distance_m:.0f} m")
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, path, bbox_inches="tight")
    plt.close(fig)


def compare_placements(fleet: Fleet, ue_latlon: np.ndarray, n_uavs: int) -> dict:
    """Coverage of each placement method on plan_period's clusters (before fence moves).

    ``covered``: UEs of its own cluster inside each disk, no cap; ``served``: fleet-wide,
    capacity-capped (max-flow), as a fraction of all UEs.
    """
    frame = fence_of(fleet.geofence).local
    xy = frame.points_xy(ue_latlon[:, 0], ue_latlon[:, 1])
    radius = coverage_radius_m(fleet.altitude_m, fleet.placement)
    cap = fleet.placement.capacity_users
    labels = UEClusterer(n_uavs, seed=fleet.placement.seed).fit(xy).labels_
    out = {}
    for method in ("exact", "approx", "centroid"):
        p = DensityAwarePlacement(radius, cap, method, seed=fleet.placement.seed, cap_search=False).fit(xy, labels)
        serving = serve_ues(xy, p.centers_, radius, cap)
        out[method] = {"covered": p.covered_.tolist(), "coverage_ratio": float(np.mean(serving >= 0))}
    return out


def run(args: argparse.Namespace) -> int:
    if not 0.0 <= args.battery_pct <= 100.0:
        raise InputError(f"--battery-pct: {args.battery_pct} is outside 0-100")
    if args.plot:
        output_path(args.plot, "plot", PLOT_SUFFIXES)
    fleet = load_fleet(args.fleet)
    try:
        coverage_radius_m(fleet.altitude_m, fleet.placement)  # a radio budget that cannot work is a fleet-file error
    except InputError as err:
        raise InputError(f"{args.fleet}: {err}") from None
    ues = read_points_csv(args.ues)
    uavs = [UavState(v.id, v.home.lat, v.home.lon, v.home.lat, v.home.lon, args.battery_pct) for v in fleet.vehicles]
    plan = plan_period(ues.latlon, uavs, fleet, cost=args.cost)
    comparison = compare_placements(fleet, ues.latlon, len(uavs)) if args.compare else None
    if args.plot:
        plot_plan(args.plot, fleet, ues.latlon, uavs, plan)
    if args.json:
        d = plan.to_dict()
        if comparison is not None:
            d["placement_comparison"] = comparison
        print(json.dumps(d, indent=2))
        return 0
    print(
        f"fleet {fleet.name}: {len(uavs)} UAV-BSs, {len(ues.ids)} UEs, altitude {fleet.altitude_m:g} m, "
        f"capacity {fleet.placement.capacity_users} UEs per UAV-BS"
    )
    print(f"{'target':>6}  {'lat':>10}  {'lon':>11}  {'radius_m':>8}  {'covered':>7}  {'cluster':>7}")
    for j, t in enumerate(plan.targets):
        print(
            f"{j:>6}  {t.lat:>10.6f}  {t.lon:>11.6f}  {t.coverage_radius_m:>8.1f}  {t.ues_covered:>7}  {t.cluster_size:>7}"
        )
    print(f"{'uav':<8}  {'target':>6}  {'distance_m':>10}  {'energy_kJ':>9}")
    for p in plan.pairs:
        print(f"{p.uav:<8}  {p.target:>6}  {p.distance_m:>10.1f}  {p.energy_j / 1e3:>9.2f}")
    print(
        f"total distance {plan.total_distance_m:.1f} m, energy {plan.total_energy_j / 1e3:.2f} kJ, "
        f"coverage {100 * plan.coverage_ratio:.1f}% of UEs"
    )
    if plan.unassigned:
        print(f"unassigned: {', '.join(plan.unassigned)}")
    for note in plan.notes:
        print(f"note: {note}")
    if comparison is not None:
        print(
            "placement on the same clusters (covered: own-cluster UEs in each disk, no cap; coverage: fleet-wide, capped):"
        )
        for method, c in comparison.items():
            print(
                f"  {method:<8}  covered {c['covered']} = {sum(c['covered'])}  coverage {100 * c['coverage_ratio']:.1f}%"
            )
    return 0
