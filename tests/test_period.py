"""plan_period: the one pure planning step, checked against independent computations."""

import copy
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from gcs.config import parse_fleet
from gcs.errors import InfeasibleError, InputError
from gcs.geo import LocalFrame
from gcs.plan import UavState, plan_period

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "fleet_configs" / "sim-3.yaml").read_text())
GEOD = Geod(ellps="WGS84")
FRAME = LocalFrame(39.9845, 116.3160)


def fleet(**placement):
    d = copy.deepcopy(BASE)
    d["placement"].update(placement)
    return parse_fleet(d, "test")


def uavs(f, battery=(100.0, 100.0, 100.0)):
    return [UavState(v.id, v.home.lat, v.home.lon, v.home.lat, v.home.lon, b) for v, b in zip(f.vehicles, battery)]


def hotspots(centres_xy, n, sigma, seed=0):
    rng = np.random.default_rng(seed)
    xy = np.vstack([rng.normal(c, sigma, (k, 2)) for c, k in zip(centres_xy, n)])
    return FRAME.points_latlon(xy)


def geodesic(a, b):
    return GEOD.inv(a[1], a[0], b[1], b[0])[2]


def test_three_hotspots_three_uavs():
    f = fleet(coverage_radius_m=150.0)
    centres = [(-500.0, 300.0), (400.0, 400.0), (0.0, -500.0)]
    ue = hotspots(centres, [30, 20, 10], 40.0)
    plan = plan_period(ue, uavs(f), f)
    assert len(plan.targets) == 3 and not plan.unassigned and not plan.notes
    # each target sits on a hotspot (re-centred on the UEs it covers) and, with sigma 40 m and r 150 m, covers all of it
    tx = FRAME.points_xy([t.lat for t in plan.targets], [t.lon for t in plan.targets])
    for c in centres:
        assert np.min(np.hypot(*(tx - c).T)) < 40.0
    assert sorted(t.ues_covered for t in plan.targets) == [10, 20, 30]
    assert plan.coverage_ratio == 1.0
    # the assignment is the brute-force minimum over geodesic distances (pyproj directly, not gcs.geo)
    cur = [(u.lat, u.lon) for u in uavs(f)]
    tg = [(t.lat, t.lon) for t in plan.targets]
    best = min(sum(geodesic(cur[i], tg[p[i]]) for i in range(3)) for p in itertools.permutations(range(3)))
    assert plan.total_distance_m == pytest.approx(best, abs=1e-6)
    for p in plan.pairs:
        assert p.distance_m == pytest.approx(geodesic(cur[int(p.uav[-1]) - 1], tg[p.target]), abs=1e-6)


def test_capacity_caps_coverage():
    f = fleet(coverage_radius_m=150.0, min_rate_hz=2e6)  # 20 MHz / 2 MHz = 10 UEs per UAV-BS
    ue = hotspots([(-500.0, 300.0), (400.0, 400.0), (0.0, -500.0)], [30, 20, 10], 40.0)
    plan = plan_period(ue, uavs(f), f)
    assert [t.ues_covered for t in plan.targets] == [10, 10, 10]
    assert plan.coverage_ratio == pytest.approx(30 / 60)


def test_coverage_ratio_is_consistent_with_targets():
    f = fleet()
    ue = hotspots([(-300.0, 0.0), (300.0, 100.0), (0.0, 400.0)], [80, 60, 40], 120.0, seed=4)
    plan = plan_period(ue, uavs(f), f)
    cap = f.placement.capacity_users
    assert all(t.ues_covered <= cap for t in plan.targets)
    assert plan.coverage_ratio == pytest.approx(sum(t.ues_covered for t in plan.targets) / len(ue))
    assert sum(t.cluster_size for t in plan.targets) == len(ue)


F120 = fleet(coverage_radius_m=120.0)
FENCE = F120.geofence.fence()  # built independently of the planner's cached one


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(-3000.0, 3000.0), st.floats(-3000.0, 3000.0))
def test_no_target_outside_the_fence(seed, cx, cy):
    f = F120
    ue = hotspots([(cx, cy), (cx + 500.0, cy), (-cx, -cy)], [15, 10, 5], 200.0, seed=seed)
    plan = plan_period(ue, uavs(f), f)
    fence = FENCE
    lat = np.array([t.lat for t in plan.targets])
    lon = np.array([t.lon for t in plan.targets])
    assert np.all(fence.contains(lat, lon))


def test_fence_move_is_noted():
    f = fleet(coverage_radius_m=100.0)
    ue = hotspots(
        [(0.0, 2500.0), (0.0, 0.0), (300.0, 0.0)], [20, 20, 20], 10.0
    )  # first hotspot is ~1.5 km north of the fence
    plan = plan_period(ue, uavs(f), f)
    assert any("outside the geofence: moved" in n for n in plan.notes)
    assert all(f.geofence.fence().contains(t.lat, t.lon) for t in plan.targets)


def test_battery_too_low_for_any_target():
    f = fleet(coverage_radius_m=150.0)
    ue = hotspots([(-500.0, 300.0), (400.0, 400.0), (0.0, -500.0)], [30, 20, 10], 40.0)
    # by hand: reserve 25 % + hover 300 s * 168.49 W = 50.5 kJ = 9.4 % of 150 Wh: 30 % cannot even hover a period
    plan = plan_period(ue, uavs(f, (100.0, 30.0, 100.0)), f)
    assert plan.unassigned == ("uav2",)
    assert any(n.startswith("uav2: battery 30% cannot afford any target") for n in plan.notes)
    assert {p.uav for p in plan.pairs} == {"uav1", "uav3"}
    # the target nobody flies to serves no one, and coverage counts only the flown ones
    (empty,) = set(range(3)) - {p.target for p in plan.pairs}
    assert plan.targets[empty].ues_covered == 0
    assert plan.coverage_ratio == pytest.approx((60 - plan.targets[empty].cluster_size) / 60)


def test_battery_excludes_only_the_far_target():
    f = fleet(coverage_radius_m=100.0)
    home = FRAME.points_xy(f.vehicles[0].home.lat, f.vehicles[0].home.lon)[0]
    ue = hotspots([home, home + (0.0, 900.0), home + (0.0, -900.0)], [10, 10, 10], 5.0)
    # by hand, 36 %: near target (<100 m) needs 25 + 9.36 + ~0.5 %; a 900 m target needs 25 + 9.36 + 2 * 900 m * 12.6 J/m = 29.6 % more... over 36 %
    plan = plan_period(ue, uavs(f, (36.0, 100.0, 100.0)), f)
    near = min(
        range(3),
        key=lambda j: geodesic(
            (f.vehicles[0].home.lat, f.vehicles[0].home.lon), (plan.targets[j].lat, plan.targets[j].lon)
        ),
    )
    pair = {p.uav: p.target for p in plan.pairs}
    assert pair["uav1"] == near
    assert any(n.startswith("uav1: battery excludes target(s)") for n in plan.notes)


def test_energy_cost_same_pairs_for_identical_airframes():
    f = fleet()
    ue = hotspots([(-300.0, 0.0), (300.0, 100.0), (0.0, 400.0)], [80, 60, 40], 120.0, seed=4)
    a = plan_period(ue, uavs(f), f, cost="distance")
    b = plan_period(ue, uavs(f), f, cost="energy")
    assert a.pairs == b.pairs and a.total_energy_j == pytest.approx(b.total_energy_j)


def test_fewer_distinct_ues_than_uavs():
    f = fleet()
    ue = np.array([[39.9850, 116.3150]] * 4 + [[39.9800, 116.3200]])
    plan = plan_period(ue, uavs(f), f)
    assert len(plan.targets) == 2 and len(plan.pairs) == 2 and len(plan.unassigned) == 1
    assert any("only 2 distinct UE position(s)" in n for n in plan.notes)


def test_zero_ues_and_bad_rows():
    f = fleet()
    plan = plan_period(np.zeros((0, 2)), uavs(f), f)
    assert plan.targets == () and plan.pairs == () and plan.unassigned == ("uav1", "uav2", "uav3")
    plan = plan_period(np.array([[np.nan, 116.3], [39.985, 116.316], [99.0, 116.3]]), uavs(f), f)
    assert any("skipped 2 UE position(s)" in n for n in plan.notes) and len(plan.targets) == 1


def test_input_errors():
    f = fleet()
    with pytest.raises(InfeasibleError, match="no available UAV-BS"):
        plan_period(np.zeros((1, 2)) + (39.98, 116.31), [], f)
    with pytest.raises(InputError, match="not a vehicle"):
        plan_period(np.zeros((1, 2)) + (39.98, 116.31), [UavState("ghost", 39.98, 116.31, 39.98, 116.31, 90.0)], f)
    with pytest.raises(InputError, match="unknown cost"):
        plan_period(np.zeros((1, 2)) + (39.98, 116.31), uavs(f), f, cost="time")


def test_deterministic_and_json_ready():
    f = fleet()
    ue = hotspots([(-300.0, 0.0), (300.0, 100.0), (0.0, 400.0)], [80, 60, 40], 120.0, seed=4)
    a, b = plan_period(ue, uavs(f), f), plan_period(ue, uavs(f), f)
    assert a == b
    d = json.loads(json.dumps(a.to_dict()))
    assert set(d) == {"targets", "pairs", "coverage_ratio", "total_distance_m", "total_energy_j", "unassigned", "notes"}
    assert set(d["targets"][0]) == {"id", "lat", "lon", "coverage_radius_m", "ues_covered", "cluster_size"}
    assert set(d["pairs"][0]) == {"uav", "target", "distance_m", "energy_j"}


def test_leg_across_an_exclusion_zone_is_excluded():
    d = copy.deepcopy(BASE)
    d["placement"]["coverage_radius_m"] = 100.0
    wall = [[39.9860, 116.3140], [39.9860, 116.3157], [39.9870, 116.3157], [39.9870, 116.3140], [39.9860, 116.3140]]
    d["geofence"]["exclusions"] = [wall]
    f = parse_fleet(d, "test")
    north = FRAME.points_xy(39.9900, 116.3155)[0]
    ue = hotspots([north, (-400.0, -600.0), (400.0, -600.0)], [20, 15, 10], 10.0)
    plan = plan_period(ue, uavs(f), f)
    j_north = min(range(3), key=lambda j: abs(plan.targets[j].lat - 39.9900))
    # independent check in degree space (shapely, no projection): uav1's straight leg north hits the wall, uav2's does not
    from shapely.geometry import LineString, Polygon

    zone = Polygon([(lo, la) for la, lo in wall])
    t = plan.targets[j_north]
    homes = {v.id: (v.home.lon, v.home.lat) for v in f.vehicles}
    assert LineString([homes["uav1"], (t.lon, t.lat)]).intersects(zone)
    assert not LineString([homes["uav2"], (t.lon, t.lat)]).intersects(zone)
    pair = {p.uav: p.target for p in plan.pairs}
    assert pair["uav1"] != j_north and j_north in pair.values()
    assert any(n.startswith(f"uav1: straight leg to target(s) {j_north}") for n in plan.notes)


def test_battery_check_by_hand():
    from gcs.config import Airframe
    from gcs.plan.feasibility import battery_check

    a = Airframe()  # 150 Wh = 540 kJ; P(0) = 79.856 + 88.628 = 168.484 W; P(10 m/s) = 125.99 W -> 12.599 J/m
    chk = battery_check(
        [50.0, 40.0], [[1000.0, 3000.0], [1000.0, 3000.0]], [[1000.0, 3000.0], [1000.0, 3000.0]], [a, a], 300.0, 25.0
    )
    per_m = (
        79.8563 * (1 + 3 * 100 / 14400)
        + 88.6279 * ((1 + 10**4 / (4 * 4.03**4)) ** 0.5 - 100 / (2 * 4.03**2)) ** 0.5
        + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * 1000
    ) / 10.0
    need = [2 * 1000 * per_m + 168.484 * 300 + 0.25 * 540e3, 2 * 3000 * per_m + 168.484 * 300 + 0.25 * 540e3]
    assert chk.need_j[0] == pytest.approx(need, rel=1e-4)
    assert chk.have_j.tolist() == pytest.approx([270e3, 216e3])
    # 50 %: 270 kJ >= 210.7 kJ (1 km) and >= 261.1 kJ (3 km); 40 %: 216 kJ >= 210.7 kJ but < 261.1 kJ
    assert chk.allowed.tolist() == [[True, True], [True, False]]
    assert "Wh" in chk.reason(1, 1)


def test_energy_cost_uses_each_airframe():
    # uav1 is a heavy airframe (80 N instead of 20 N, ~3x the energy per metre at cruise). Geometry:
    # targets a and b are 300 m apart; uav1 is 300 m from a and 424 m from b, uav2 300 m from a and 600 m from b.
    # Distance picks uav1->b, uav2->a (724 m < 900 m); energy puts the heavy uav1 on its short leg, a.
    d = copy.deepcopy(BASE)
    d["placement"]["coverage_radius_m"] = 50.0
    d["airframes"]["heavy"] = {"weight_n": 80.0}
    p1 = np.array([200.0, 0.0])
    h1, h2 = FRAME.points_latlon([p1, p1 + (-300.0, -300.0)])
    d["vehicles"] = d["vehicles"][:2]
    d["vehicles"][0].update(airframe="heavy", home={"lat": float(h1[0]), "lon": float(h1[1])})
    d["vehicles"][1].update(home={"lat": float(h2[0]), "lon": float(h2[1])})
    f = parse_fleet(d, "test")
    ue = hotspots([p1 + (-300.0, 0.0), p1 + (-300.0, 300.0)], [10, 10], 3.0)
    us = uavs(f, (100.0, 100.0))
    from gcs.energy import flight_energy_j

    plan_d = plan_period(ue, us, f, cost="distance")
    plan_e = plan_period(ue, us, f, cost="energy")
    tg = [(t.lat, t.lon) for t in plan_e.targets]
    a_idx = min(range(2), key=lambda j: plan_e.targets[j].lat)  # a is the southern target
    cur = [(u.lat, u.lon) for u in us]
    air = [f.airframes["heavy"], f.airframes["default"]]
    E = lambda i, j: float(flight_energy_j(geodesic(cur[i], tg[j]), air[i]))  # noqa: E731
    D = lambda i, j: geodesic(cur[i], tg[j])  # noqa: E731
    best_e = min(itertools.permutations(range(2)), key=lambda p: E(0, p[0]) + E(1, p[1]))
    best_d = min(itertools.permutations(range(2)), key=lambda p: D(0, p[0]) + D(1, p[1]))
    assert best_e[0] == a_idx and best_d[0] != a_idx  # the geometry does what the comment says
    assert {p.uav: p.target for p in plan_e.pairs} == {"uav1": best_e[0], "uav2": best_e[1]}
    assert {p.uav: p.target for p in plan_d.pairs} == {"uav1": best_d[0], "uav2": best_d[1]}
    assert plan_e.total_energy_j == pytest.approx(E(0, best_e[0]) + E(1, best_e[1]), rel=1e-9)
    assert plan_e.total_energy_j < plan_d.total_energy_j and plan_d.total_distance_m < plan_e.total_distance_m


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 80), st.lists(st.floats(20.0, 100.0), min_size=3, max_size=3))
def test_plan_invariants(seed, n_ues, battery):
    f = F120
    rng = np.random.default_rng(seed)
    ue = FRAME.points_latlon(rng.normal(0, 600, (n_ues, 2)))
    plan = plan_period(ue, uavs(f, tuple(battery)), f)
    uav_ids = [p.uav for p in plan.pairs]
    tgts = [p.target for p in plan.pairs]
    assert len(set(uav_ids)) == len(uav_ids) and len(set(tgts)) == len(tgts)
    assert set(uav_ids) | set(plan.unassigned) == {"uav1", "uav2", "uav3"} and not set(uav_ids) & set(plan.unassigned)
    assert all(0 <= t.ues_covered <= f.placement.capacity_users for t in plan.targets)
    assert plan.coverage_ratio == pytest.approx(sum(t.ues_covered for t in plan.targets) / n_ues)
    assert all(plan.targets[j].ues_covered == 0 for j in set(range(len(plan.targets))) - set(tgts))
    assert np.all(FENCE.contains(np.array([t.lat for t in plan.targets]), np.array([t.lon for t in plan.targets])))
    # every pair is affordable: recompute the battery need by hand from gcs.energy
    from gcs.energy import battery_energy_j, flight_energy_j, hover_power_w

    a = f.airframes["default"]
    us = {u.id: u for u in uavs(f, tuple(battery))}
    for p in plan.pairs:
        u, t = us[p.uav], plan.targets[p.target]
        need = float(
            flight_energy_j(
                geodesic((u.lat, u.lon), (t.lat, t.lon)) + geodesic((t.lat, t.lon), (u.home_lat, u.home_lon)), a
            )
        )
        need += hover_power_w(a) * f.period_s + 0.25 * battery_energy_j(a)
        assert need <= u.battery_pct / 100 * battery_energy_j(a) + 1e-6
