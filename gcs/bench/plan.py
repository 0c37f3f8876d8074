"""``gcs bench plan``: planning speed per stage, side by side with baselines, plus the quality they trade.

For N UEs x n UAV-BSs it times K-means, the exact density-aware placement and
its approximate/centroid baselines, the capacity-capped fleet coverage
(max-flow), Kuhn-Munkres vs a greedy nearest-pair baseline, and the whole
:func:`gcs.plan.plan_period`. Assignment alone runs up to n = 2000. Times are
the best of ``--repeat`` runs (the machine is shared); quality figures are
UEs served (capacity-capped) and total assignment distance.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from tqdm import tqdm

from gcs.config import parse_fleet
from gcs.geo import LocalFrame
from gcs.plan.assign import solve_assignment
from gcs.plan.cluster import UEClusterer
from gcs.plan.period import UavState, plan_period
from gcs.plan.placement import DensityAwarePlacement, serve_ues

CENTRE = (39.9845, 116.3160)
HALF_SIDE_M = 1500.0
RADIUS_M = 150.0
CAPACITY = 40

EPILOG = """\
examples:
  gcs bench plan --quick
  gcs bench plan --json > bench-plan.json
  gcs bench plan --ues 10000 --uavs 50 --repeat 5

Workload: synthetic crowds in a 3 km square around Tsinghua (20 Gaussian hotspots,
sigma 150 m, 80 % of UEs, plus 20 % uniform), coverage radius 150 m, 40 UEs per UAV-BS.
"""


def crowd(n_ues: int, seed: int) -> np.ndarray:
    """(N, 2) local metres: hotspots of random weight plus a uniform background."""
    rng = np.random.default_rng(seed)
    k = 20
    centres = rng.uniform(-0.8 * HALF_SIDE_M, 0.8 * HALF_SIDE_M, (k, 2))
    n_hot = int(0.8 * n_ues)
    lab = rng.choice(k, n_hot, p=rng.dirichlet(np.ones(k)))
    return np.vstack(
        [centres[lab] + rng.normal(0, 150.0, (n_hot, 2)), rng.uniform(-HALF_SIDE_M, HALF_SIDE_M, (n_ues - n_hot, 2))]
    )


def fleet_for(n_uavs: int):
    """A fleet file (as a mapping) with ``n_uavs`` vehicles spread over the square."""
    frame = LocalFrame(*CENTRE)
    h = HALF_SIDE_M + 500.0
    ring = frame.points_latlon([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]]).tolist()
    rng = np.random.default_rng(7)
    homes = frame.points_latlon(rng.uniform(-HALF_SIDE_M, HALF_SIDE_M, (n_uavs, 2)))
    data = {
        "name": f"bench-{n_uavs}",
        "altitude_m": 30.0,
        "period_s": 300.0,
        "sample_interval_s": 3.0,
        "sample_window_s": 900.0,
        "vehicles": [
            {
                "id": f"u{i}",
                "system_id": i + 1,
                "connection": f"udpin://127.0.0.1:{20000 + i}",
                "home": {"lat": float(la), "lon": float(lo)},
            }
            for i, (la, lo) in enumerate(homes)
        ],
        "geofence": {"inclusion": [tuple(p) for p in ring]},
        "placement": {"coverage_radius_m": RADIUS_M, "bandwidth_hz": 20e6, "min_rate_hz": 20e6 / CAPACITY},
    }
    return parse_fleet(data, "bench")


T = TypeVar("T")


def best_time(fn: Callable[[], T], repeat: int) -> tuple[float, T]:
    """Best wall time of ``repeat`` calls (at least one) and the last result."""
    t = time.perf_counter()
    out = fn()
    best = time.perf_counter() - t
    for _ in range(repeat - 1):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def greedy_assignment(cost: np.ndarray) -> float:
    """Baseline: repeatedly take the cheapest pair whose UAV and target are both free."""
    n, m = cost.shape
    order = np.argsort(cost, axis=None)
    used_r, used_c = np.zeros(n, bool), np.zeros(m, bool)
    total, made, need = 0.0, 0, min(n, m)
    for flat in order:
        i, j = divmod(int(flat), m)
        if not used_r[i] and not used_c[j]:
            used_r[i] = used_c[j] = True
            total += float(cost[i, j])
            made += 1
            if made == need:
                break
    return total


def bench_pipeline(n_ues: int, n_uavs: int, repeat: int, seed: int) -> dict:
    xy = crowd(n_ues, seed)
    t_cl, cl = best_time(lambda: UEClusterer(n_uavs, seed=0).fit(xy), repeat)
    lab = cl.labels_
    t_ex, ex = best_time(lambda: DensityAwarePlacement(RADIUS_M, CAPACITY, "exact").fit(xy, lab), repeat)
    t_ap, ap = best_time(lambda: DensityAwarePlacement(RADIUS_M, CAPACITY, "approx").fit(xy, lab), repeat)
    t_ce, ce = best_time(lambda: DensityAwarePlacement(RADIUS_M, CAPACITY, "centroid").fit(xy, lab), repeat)
    t_un, un = best_time(lambda: DensityAwarePlacement(RADIUS_M, CAPACITY, "exact", cap_search=False).fit(xy, lab), 1)
    t_sv, serving = best_time(lambda: serve_ues(xy, ex.centers_, RADIUS_M, CAPACITY), repeat)
    serving_ce = serve_ues(xy, ce.centers_, RADIUS_M, CAPACITY)
    rng = np.random.default_rng(seed + 1)
    cur = rng.uniform(-HALF_SIDE_M, HALF_SIDE_M, (n_uavs, 2))
    cost = np.hypot(*(cur[:, None, :] - ex.centers_[None, :, :]).transpose(2, 0, 1))
    t_km, km = best_time(lambda: solve_assignment(cost), repeat)
    t_gr, gr = best_time(lambda: greedy_assignment(cost), repeat)
    fleet = fleet_for(n_uavs)
    frame = fleet.geofence.fence().local
    ue_ll = frame.points_latlon(xy)
    uavs = [UavState(v.id, v.home.lat, v.home.lon, v.home.lat, v.home.lon, 100.0) for v in fleet.vehicles]
    t_pp, plan = best_time(lambda: plan_period(ue_ll, uavs, fleet), repeat)
    return {
        "n_ues": n_ues,
        "n_uavs": n_uavs,
        "cluster_s": t_cl,
        "place_exact_s": t_ex,
        "place_approx_s": t_ap,
        "place_centroid_s": t_ce,
        "coverage_s": t_sv,
        "assign_km_s": t_km,
        "assign_greedy_s": t_gr,
        "plan_period_s": t_pp,
        "served_exact": int(ex.served_.sum()),
        "served_approx": int(ap.served_.sum()),
        "served_centroid": int(ce.served_.sum()),
        "exact_clusters_fell_back": ex.methods_.count("approx"),
        "place_exact_uncapped_s": t_un,
        "covered_exact_uncapped": int(un.covered_.sum()),
        "covered_approx": int(ap.covered_.sum()),
        "covered_centroid": int(ce.covered_.sum()),
        "uncapped_fell_back": un.methods_.count("approx"),
        "fleet_coverage_ratio": float(np.mean(serving >= 0)),
        "fleet_coverage_ratio_centroid": float(np.mean(serving_ce >= 0)),
        "plan_coverage_ratio": plan.coverage_ratio,
        "km_distance_m": km.total_cost,
        "greedy_distance_m": gr,
    }


def bench_assignment(n: int, repeat: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    cost = np.hypot(*(rng.uniform(0, 3000, (n, 1, 2)) - rng.uniform(0, 3000, (1, n, 2))).transpose(2, 0, 1))
    t_km, km = best_time(lambda: solve_assignment(cost), repeat)
    t_gr, gr = best_time(lambda: greedy_assignment(cost), 1 if n > 500 else repeat)
    return {"n": n, "km_s": t_km, "greedy_s": t_gr, "km_distance_m": km.total_cost, "greedy_distance_m": gr}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="planning speed per stage vs baselines (placement exact/approx/centroid, KM/greedy)",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--quick", action="store_true", help="small grid (N <= 1e4, n <= 50, assignment n <= 500)")
    p.add_argument("--ues", type=int, nargs="*", help="N values (default 1000 10000 100000)")
    p.add_argument("--uavs", type=int, nargs="*", help="n values (default 3 10 50 200)")
    p.add_argument("--assign-sizes", type=int, nargs="*", help="n values for assignment alone (default 3 .. 2000)")
    p.add_argument("--repeat", type=int, default=3, help="runs per figure, best kept (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    ues = args.ues or ([1000, 10000] if args.quick else [1000, 10000, 100000])
    ns = args.uavs or ([3, 10, 50] if args.quick else [3, 10, 50, 200])
    sizes = args.assign_sizes or ([3, 10, 50, 200, 500] if args.quick else [3, 10, 50, 200, 500, 1000, 2000])
    repeat = max(1, args.repeat)
    grid = [(N, n) for N in ues for n in ns]
    pipeline = [
        bench_pipeline(N, n, repeat, args.seed) for N, n in tqdm(grid, desc="pipeline", file=sys.stderr, leave=False)
    ]
    assign = [
        bench_assignment(n, repeat, args.seed) for n in tqdm(sizes, desc="assignment", file=sys.stderr, leave=False)
    ]
    if args.json:
        print(
            json.dumps(
                {
                    "pipeline": pipeline,
                    "assignment": assign,
                    "repeat": repeat,
                    "radius_m": RADIUS_M,
                    "capacity": CAPACITY,
                },
                indent=2,
            )
        )
        return 0
    print(f"planning stages, seconds (best of {repeat}); served = UEs within 150 m, <= 40 per UAV-BS")
    print(
        f"{'N':>7} {'n':>4} | {'kmeans':>7} | {'exact':>7} {'approx':>7} {'centr':>7} | {'cover':>6} | {'KM':>7} {'greedy':>7} | {'plan':>7} | "
        f"{'srv ex':>6} {'srv ap':>6} {'srv ce':>6} | {'KM m':>8} {'greedy m':>8}"
    )
    for r in pipeline:
        print(
            f"{r['n_ues']:>7} {r['n_uavs']:>4} | {r['cluster_s']:>7.3f} | {r['place_exact_s']:>7.3f} {r['place_approx_s']:>7.3f} {r['place_centroid_s']:>7.3f} | "
            f"{r['coverage_s']:>6.3f} | {r['assign_km_s']:>7.4f} {r['assign_greedy_s']:>7.4f} | {r['plan_period_s']:>7.3f} | "
            f"{r['served_exact']:>6} {r['served_approx']:>6} {r['served_centroid']:>6} | {r['km_distance_m']:>8.0f} {r['greedy_distance_m']:>8.0f}"
        )
    print()
    print("placement quality: UEs inside the disks (no capacity cap) and fleet coverage (capped, max-flow)")
    print(
        f"{'N':>7} {'n':>4} | {'exact':>7} {'approx':>7} {'gap %':>6} {'centr':>7} | {'exact s':>7} {'fallbk':>6} | {'cov ex':>6} {'cov ce':>6}"
    )
    for r in pipeline:
        gap = 100.0 * (r["covered_exact_uncapped"] - r["covered_approx"]) / max(r["covered_exact_uncapped"], 1)
        print(
            f"{r['n_ues']:>7} {r['n_uavs']:>4} | {r['covered_exact_uncapped']:>7} {r['covered_approx']:>7} {gap:>6.2f} {r['covered_centroid']:>7} | "
            f"{r['place_exact_uncapped_s']:>7.3f} {r['uncapped_fell_back']:>6} | {r['fleet_coverage_ratio']:>6.3f} {r['fleet_coverage_ratio_centroid']:>6.3f}"
        )
    print()
    print("assignment alone (random n x n, 3 km square): Kuhn-Munkres vs greedy nearest pair")
    print(f"{'n':>5} | {'KM s':>8} {'greedy s':>8} | {'KM m':>10} {'greedy m':>10} {'greedy/KM':>9}")
    for r in assign:
        print(
            f"{r['n']:>5} | {r['km_s']:>8.4f} {r['greedy_s']:>8.4f} | {r['km_distance_m']:>10.0f} {r['greedy_distance_m']:>10.0f} {r['greedy_distance_m'] / max(r['km_distance_m'], 1e-9):>9.3f}"
        )
    return 0
