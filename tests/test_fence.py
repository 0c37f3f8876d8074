"""gcs.fence: polygon checks, containment with exclusion zones, nearest allowed point."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.fence import Fence, polygon_problem
from gcs.geo import LocalFrame

SQUARE = ((39.9755, 116.3030), (39.9755, 116.3290), (39.9935, 116.3290), (39.9935, 116.3030), (39.9755, 116.3030))
HOLE = ((39.9830, 116.3130), (39.9830, 116.3190), (39.9860, 116.3190), (39.9860, 116.3130), (39.9830, 116.3130))


def test_polygon_problems():
    assert polygon_problem(SQUARE) is None
    assert "does not close" in polygon_problem(SQUARE[:-1])
    assert "at least 3" in polygon_problem(((0, 0), (0, 1), (0, 0)))
    bowtie = ((0.0, 0.0), (0.0, 0.01), (0.01, 0.0), (0.01, 0.01), (0.0, 0.0))
    assert "not a simple polygon" in polygon_problem(bowtie)
    assert "zero area" in polygon_problem(((0, 0), (0, 0.01), (0, 0), (0, 0)))


def test_contains_with_exclusion_zone():
    f = Fence(SQUARE, (HOLE,), margin_m=10.0)
    lat = np.array([39.9800, 39.9845, 39.9700, 39.9935])
    lon = np.array([116.3100, 116.3160, 116.3160, 116.3100])
    # inside; inside the hole; south of the square; on the north edge (boundary counts as inside)
    assert f.contains(lat, lon).tolist() == [True, False, False, True]


def test_nearest_allowed_keeps_the_margin():
    f = Fence(SQUARE, (HOLE,), margin_m=10.0)
    lat, lon = f.nearest_allowed(39.9700, 116.3160)  # 611 m south of the fence
    frame = f.frame
    # independent: the south edge is the parallel 39.9755; the point must be ~margin north of it, same longitude.
    assert lat > 39.9755 and bool(f.contains(lat, lon))
    x, y = frame.to_xy(lat, lon)
    _, y_edge = frame.to_xy(39.9755, 116.3160)
    assert float(y - y_edge) == pytest.approx(10.0, abs=0.5)
    assert lon == pytest.approx(116.3160, abs=1e-5)
    # a point deep inside is returned unchanged
    assert f.nearest_allowed(39.9800, 116.3100) == (39.9800, 116.3100)
    # a point inside the hole is pushed out of it
    assert bool(f.contains(*f.nearest_allowed(39.9845, 116.3160)))


_FRAME = LocalFrame(39.9845, 116.316)
_FENCES = {
    True: Fence(SQUARE, (HOLE,), margin_m=5.0, frame=_FRAME),
    False: Fence(SQUARE, (), margin_m=5.0, frame=_FRAME),
}


@settings(max_examples=60, deadline=None)
@given(st.floats(39.95, 40.02), st.floats(116.27, 116.36), st.booleans())
def test_nearest_allowed_is_always_allowed(lat, lon, with_hole):
    f = _FENCES[with_hole]
    la, lo = f.nearest_allowed(lat, lon)
    assert bool(f.contains(la, lo))


def test_path_allowed_segments():
    f = _FENCES[True]
    # west -> east across the hole; west -> a little east (stays west of it); south of the hole; zero length
    lat2 = np.array([39.9845, 39.9845, 39.9800, 39.9845])
    lon2 = np.array([116.3250, 116.3060, 116.3250, 116.3050])
    assert f.path_allowed(39.9845, 116.3050, lat2, lon2).tolist() == [False, True, True, True]
    # a leg that leaves the inclusion polygon
    assert not bool(f.path_allowed(39.9800, 116.3050, 39.9700, 116.3050))


def test_path_allowed_concave_fence():
    # an L-shaped fence: the straight leg between the two arms cuts the missing corner
    ell = ((0.0, 0.0), (0.0, 0.02), (0.01, 0.02), (0.01, 0.01), (0.02, 0.01), (0.02, 0.0), (0.0, 0.0))
    f = Fence(ell, ())
    assert bool(f.contains(0.005, 0.018)) and bool(f.contains(0.018, 0.005))
    assert not bool(f.path_allowed(0.005, 0.018, 0.018, 0.005))
    assert bool(f.path_allowed(0.005, 0.018, 0.005, 0.005))


def test_collinear_ring_along_a_parallel_is_degenerate():
    # Points on one parallel are not exactly collinear in a metric frame (a parallel is not a
    # geodesic), so a naive zero-area test lets this 1.7 km sliver through as a "fence".
    ring = [(39.98, 116.31), (39.98, 116.32), (39.98, 116.33), (39.98, 116.31)]
    assert "zero area" in polygon_problem(ring)
