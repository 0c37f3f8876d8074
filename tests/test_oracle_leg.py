"""``oracle-leg`` (gcs bench value): the truth until each UE's current leg ends, then held there.

What is checked holds by construction, whatever the tuning: the generator's fixes are unchanged by the
leg bookkeeping (reference fixes recorded before it existed), its leg ends are where the geometry says
a leg ends, and the oracle plans on the truth before a known turn and on the turning point after it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.data.synthetic import T0_S, generate, leg_ends
from gcs.geo import LocalFrame

# generate(37, 1500 s, seed 11, one kind at a time) as the generator made it before leg_ends existed: for each
# kind, lat and lon of all 37 UEs at every 20th fix, and each UE's mean over all 501 fixes (so a change at any fix
# shows). Compared to 1e-11 deg (about 1 um): numpy's sin/cos/exp may differ in the last bit from one processor to
# another (an ulp at 116 deg is 1.4e-14 deg, so this leaves 700 ulps), while any change to the generator's draws
# or steps moves fixes by centimetres to metres.
BEFORE_LEGS = Path(__file__).parent / "data" / "generate_before_legs.npz"
KINDS = ("egress", "egress_late", "gauss_markov", "group_vehicle", "group_walker", "vehicle", "walker")


@pytest.mark.parametrize("kind", KINDS)
def test_fixes_are_unchanged_by_the_legs(kind):
    tr = generate(37, 1500.0, seed=11, mix=((kind, 1.0),))
    with np.load(BEFORE_LEGS) as ref:
        for axis, got in (("lat", tr.lat_deg), ("lon", tr.lon_deg)):
            got = got.reshape(37, 501)
            np.testing.assert_allclose(got[:, ::20], ref[f"{kind}_{axis}_every20"], rtol=0, atol=1e-11)
            np.testing.assert_allclose(got.mean(axis=1), ref[f"{kind}_{axis}_mean"], rtol=0, atol=1e-11)
    assert leg_ends(37, 1500.0, seed=11, mix=((kind, 1.0),)).shape == (37, 501)


def _xy(kind: str, n: int, duration_s: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, steps, 2) noise-free local metres and (n, steps) leg ends in seconds from the start."""
    tr = generate(n, duration_s, seed=seed, mix=((kind, 1.0),), noise_m=0.0, area_m=1200.0)
    legs = leg_ends(n, duration_s, seed=seed, mix=((kind, 1.0),), area_m=1200.0)
    x, y = LocalFrame(39.9845, 116.3160).to_xy(tr.lat_deg, tr.lon_deg)
    return np.stack([x, y], -1).reshape(n, -1, 2), legs - T0_S  # rows sorted by (ue, t), like legs


def _leg_end_steps(legs_s: np.ndarray) -> list[np.ndarray]:
    return [np.unique(row[np.isfinite(row)] / 3.0).astype(int) for row in legs_s]


def test_walker_legs_are_straight_and_turn_where_they_end():
    """A lone random-waypoint walker goes straight from one leg end to the next (a pause is standing still on
    the line's end), and at a leg end it sets off in a new direction: the leg ends are its waypoints."""
    xy, legs = _xy("walker", 12, 3000.0, seed=7)
    assert np.all(legs[:, 1:] >= legs[:, :-1]) and np.all(legs >= 3.0 * np.arange(legs.shape[1]))  # at or after it
    turns = 0
    for i, ends in enumerate(_leg_end_steps(legs)):
        for a, b in zip(ends[:-1], ends[1:]):
            seg = xy[i, a : b + 1]
            d = seg[-1] - seg[0]
            off = np.abs(d[0] * (seg[:, 1] - seg[0, 1]) - d[1] * (seg[:, 0] - seg[0, 0])) / max(np.hypot(*d), 1e-9)
            assert off.max() < 1e-6  # every fix of the leg on the straight line between its ends
            after = xy[i, b + 1 : b + 40]
            moved = after[np.hypot(*(after - xy[i, b]).T) > 1.0]
            if len(moved) and np.hypot(*d) > 1.0:
                heading = moved[0] - xy[i, b]
                cos = heading @ d / (np.hypot(*heading) * np.hypot(*d))
                assert cos < 1.0 - 1e-6  # the next leg goes another way
                turns += 1
    assert turns > 30


def test_street_grid_legs_are_one_street_to_a_crossing():
    """A street-grid vehicle's leg is one street (200 m blocks): its fixes from the previous leg's end up to its
    own last fix before the end lie on one grid line, and it ends at most one step (14 m/s x 3 s) past a crossing."""
    xy, legs = _xy("vehicle", 10, 1500.0, seed=3)
    checked = 0
    for i, ends in enumerate(_leg_end_steps(legs)):
        for a, b in zip(ends[:-1], ends[1:]):
            seg = xy[i, a:b]
            on_x = np.allclose(seg[:, 0], np.round(seg[0, 0] / 200.0) * 200.0, atol=1e-6)
            on_y = np.allclose(seg[:, 1], np.round(seg[0, 1] / 200.0) * 200.0, atol=1e-6)
            assert on_x or on_y
            near = np.abs(xy[i, b] - np.round(xy[i, b] / 200.0) * 200.0)
            assert near.min() < 1e-6 and near.max() <= 14.0 * 3.0 + 1e-6
            checked += 1
    assert checked > 300


def test_group_members_share_their_centre_s_legs():
    """Members of one group (the same leg ends) move together; the groups' legs differ."""
    xy, legs = _xy("group_vehicle", 40, 1200.0, seed=2)
    rows, group = np.unique(legs, axis=0, return_inverse=True)
    assert 2 <= len(rows) <= 4  # 40 UEs in groups of 10-30
    for g in range(len(rows)):
        members = xy[group.ravel() == g]
        spread = np.hypot(*(members - members.mean(axis=0)).transpose(2, 0, 1))
        assert spread.max() < 50.0 + 15.0  # each member in a 50 m disk about the centre, plus its wobble


def _straight_then_north(turn_s: float, speed_m_s: float = 8.0):
    """Eight UEs driving east at ``speed_m_s`` (1e-5 deg ~ 1 m), all turning north at ``turn_s`` (a fix time):
    the first leg ends there, the second never."""
    from gcs.bench.value import crowd_from
    from gcs.data.trajectory import Trajectories

    t = np.arange(0.0, 1200.0 + 3.0, 3.0)
    n = 8
    lat0 = 39.98 + 1e-4 * np.arange(n)
    lon0 = np.full(n, 116.30)
    east = speed_m_s * 1e-5 * np.minimum(t, turn_s)
    north = speed_m_s * 1e-5 * np.clip(t - turn_s, 0.0, None)
    lat = lat0[:, None] + north[None, :]
    lon = lon0[:, None] + east[None, :]
    ids = [f"u{i}" for i in range(n)]
    traj = Trajectories.from_arrays(np.repeat(ids, t.size), np.tile(t + 1.7e9, n), lat.ravel(), lon.ravel())
    leg_end = np.where(t <= turn_s, turn_s, np.inf)[None, :].repeat(n, axis=0) + 1.7e9
    return crowd_from(traj, 3.0, leg_end), ids, lat0, lon0


def test_oracle_leg_is_the_truth_before_the_turn_and_held_after_it():
    from gcs.bench.value import SCHEMES, oracle_positions
    from gcs.feed.base import Window

    by = {s.name: s for s in SCHEMES}
    turn_s, decide_s, period_s, v = 630.0, 600.0, 60.0, 8.0
    crowd, ids, lat0, lon0 = _straight_then_north(turn_s, v)
    hist_t = 1.7e9 + np.arange(0.0, decide_s + 3.0, 3.0)
    win = Window(
        tuple(ids),
        hist_t,
        np.repeat(lat0[:, None], hist_t.size, axis=1),
        lon0[:, None] + v * 1e-5 * (hist_t - 1.7e9)[None, :],
    )
    lead = (np.arange(10) + 0.5) * period_s / 10  # 3, 9, ..., 57 s: on the 3 s fixes
    pred = oracle_positions(crowd, by["oracle-leg"], period_s)(win, 1.7e9 + decide_s).predicted_latlon
    assert pred.shape == (8, 10, 2)
    t = decide_s + lead
    before = t <= turn_s
    # by hand: east at 8 m/s until 630 s (lon0 + 8e-5 deg/s * t), then the turning point, held (not north)
    want_lon = lon0[:, None] + v * 1e-5 * np.minimum(t, turn_s)[None, :]
    np.testing.assert_allclose(pred[..., 1], want_lon, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred[..., 0], np.repeat(lat0[:, None], 10, axis=1), rtol=0, atol=1e-12)
    assert before.sum() == 5  # 603, ..., 627 s the truth; 633, ..., 657 s held at the turn
    whole = oracle_positions(crowd, by["oracle-whole"], period_s)(win, 1.7e9 + decide_s).predicted_latlon
    np.testing.assert_array_equal(pred[:, before], whole[:, before])
    assert np.all(whole[:, ~before, 0] > lat0[:, None] + 1e-5)  # the truth went north; the oracle does not know
    # after the turn the current leg never ends: oracle-leg is the whole truth
    later = oracle_positions(crowd, by["oracle-leg"], period_s)(win, 1.7e9 + 660.0).predicted_latlon
    whole_later = oracle_positions(crowd, by["oracle-whole"], period_s)(win, 1.7e9 + 660.0).predicted_latlon
    np.testing.assert_array_equal(later, whole_later)


def test_oracle_leg_plans_as_oracle_whole_when_no_leg_ends_within_a_period():
    """With every leg ending after the run, oracle-leg knows all oracle-whole knows: the same plans, the same
    coverage (and with the generator's legs it does not: the vehicle groups turn within a 120 s period)."""
    from gcs.bench.value import SCENARIOS, SCHEMES, Setup, make_crowd, run_scheme

    by = {s.name: s for s in SCHEMES}
    setup = Setup(n_ues=30, warmup_s=120.0, scored_s=240.0, min_periods=2, max_periods=2)
    vehicles = next(s for s in SCENARIOS if s.name == "vehicles")
    crowd = make_crowd(vehicles, 4, setup, setup.duration_s(120.0))
    assert crowd.leg_end is not None and np.isfinite(crowd.leg_end).any()
    leg = run_scheme(crowd, by["oracle-leg"], setup, 120.0)
    whole = run_scheme(crowd, by["oracle-whole"], setup, 120.0)
    assert leg["coverage"] != whole["coverage"]  # the groups do turn within 120 s periods
    crowd.leg_end = np.full_like(crowd.leg_end, np.inf)
    assert run_scheme(crowd, by["oracle-leg"], setup, 120.0) == whole
