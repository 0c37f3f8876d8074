"""Section IV-B of the paper, reproduced from Table I.

Computed independently: WGS84 geodesics (pyproj) and brute force over all six
matchings. What the paper's tables say is asserted only where it agrees; where
it does not, the disagreement itself is asserted and explained (docs/planning.md):

* Table II was computed on a sphere (R = 6371 km, haversine-like), not WGS84:
  a spherical pyproj Geod reproduces 7 of its 9 cells to the metre, WGS84 is
  within 1.2 m of those 7.
* Two Table II cells are typos: B->gamma prints 851 m (sphere 815 m: digits
  swapped) and C->alpha prints 117 m (sphere 177 m).
* Table V (sums of the six matchings) was computed from the correct distances:
  all six sums match the spherical cells, and WGS84 to within 1 m.
* So KM over Table II *as printed* would choose A->gamma, B->beta, C->alpha
  (1215 m); the paper's choice A->gamma, B->alpha, C->beta (1256 m) is the true
  minimum, which is what KM over computed distances gives.
"""

import itertools
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from gcs.plan import assign_positions
from gcs.plan.assign import solve_assignment
from gcs.ue_csv import read_points_csv

ROOT = Path(__file__).resolve().parents[1]
CUR = read_points_csv(ROOT / "examples" / "paper_current.csv")
PRED = read_points_csv(ROOT / "examples" / "paper_predicted.csv")

TABLE_I = {
    "A": (39.984536, 116.316354),
    "B": (39.984501, 116.313659),
    "C": (39.98492, 116.314663),
    "alpha": (39.986506, 116.314564),
    "beta": (39.988203, 116.316238),
    "gamma": (39.988461, 116.321711),
}
# rows A, B, C; columns alpha, beta, gamma (metres)
TABLE_II = np.array([[267, 408, 631], [236, 467, 851], [117, 389, 718]], dtype=float)
TYPOS = {(1, 2), (2, 0)}  # B->gamma, C->alpha
TABLE_V = {(0, 1, 2): 1452, (0, 2, 1): 1471, (1, 0, 2): 1362, (1, 2, 0): 1400, (2, 0, 1): 1256, (2, 1, 0): 1275}
KM_CHOICE = (2, 0, 1)  # A->gamma, B->alpha, C->beta (Table III)


def matrix(geod):
    return np.array(
        [
            [geod.inv(CUR.latlon[i, 1], CUR.latlon[i, 0], PRED.latlon[j, 1], PRED.latlon[j, 0])[2] for j in range(3)]
            for i in range(3)
        ]
    )


WGS84 = matrix(Geod(ellps="WGS84"))
SPHERE = matrix(Geod(a=6371000.0, b=6371000.0))


def test_example_files_are_table_i():
    assert CUR.ids == ("A", "B", "C") and PRED.ids == ("alpha", "beta", "gamma")
    for ids, ll in ((CUR.ids, CUR.latlon), (PRED.ids, PRED.latlon)):
        for k, name in enumerate(ids):
            assert tuple(ll[k]) == TABLE_I[name]


def test_table_ii_agrees_except_two_typos():
    for i, j in itertools.product(range(3), range(3)):
        if (i, j) in TYPOS:
            continue
        assert round(SPHERE[i, j]) == TABLE_II[i, j]  # the paper's own (spherical) computation
        assert WGS84[i, j] == pytest.approx(TABLE_II[i, j], abs=1.2)  # ellipsoid vs sphere: < 0.2 %


def test_table_ii_typos():
    assert round(SPHERE[1, 2]) == 815 and TABLE_II[1, 2] == 851  # digits swapped
    assert round(SPHERE[2, 0]) == 177 and TABLE_II[2, 0] == 117  # one digit wrong
    assert abs(WGS84[1, 2] - 851) > 30 and abs(WGS84[2, 0] - 117) > 50


def test_table_v_sums_match_computed_distances():
    for perm, total in TABLE_V.items():
        sphere = sum(round(SPHERE[i, perm[i]]) for i in range(3))
        assert sphere == total
        assert sum(WGS84[i, perm[i]] for i in range(3)) == pytest.approx(total, abs=1.0)


def test_table_v_does_not_follow_from_table_ii_as_printed():
    from_ii = {perm: sum(TABLE_II[i, perm[i]] for i in range(3)) for perm in TABLE_V}
    assert from_ii[(0, 2, 1)] == 1507 != TABLE_V[(0, 2, 1)]
    assert from_ii[(2, 1, 0)] == 1215 != TABLE_V[(2, 1, 0)]
    # KM over the printed Table II would pick a different matching than the paper reports
    res = solve_assignment(TABLE_II)
    assert tuple(res.cols[np.argsort(res.rows)]) == (2, 1, 0) != KM_CHOICE


def test_km_choice_is_the_brute_force_minimum():
    brute = min(itertools.permutations(range(3)), key=lambda p: sum(WGS84[i, p[i]] for i in range(3)))
    assert brute == KM_CHOICE
    pairs, total_d, _ = assign_positions(CUR.latlon, PRED.latlon, "distance")
    assert tuple(j for _, j, _, _ in pairs) == KM_CHOICE
    assert total_d == pytest.approx(sum(WGS84[i, KM_CHOICE[i]] for i in range(3)), abs=1e-6)
    assert round(total_d) == 1256
    # energy cost, same airframe for all: the same matching
    pairs_e, _, _ = assign_positions(CUR.latlon, PRED.latlon, "energy")
    assert tuple(j for _, j, _, _ in pairs_e) == KM_CHOICE
