"""Geodesy: WGS84 geodesic distances and azimuths, and a local metric frame.

Everything that measures the Earth goes through one :data:`GEOD` (pyproj's
Karney geodesics on WGS84), so the planner, the energy model, the safety
checks and the report agree to the millimetre. Clustering and placement need
Euclidean metres; :class:`LocalFrame` gives them an azimuthal-equidistant
projection centred on the operating area, where distances from the centre are
exact and distortion stays far below a metre over the few kilometres a fleet
of UAV base stations covers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Geod, Transformer

#: The one geodesic calculator the project uses.
GEOD = Geod(ellps="WGS84")


def _inverse(
    lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(forward azimuth in degrees, geodesic distance in metres) from point 1 to point 2, broadcast."""
    lat1, lon1, lat2, lon2 = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lat1_deg, lon1_deg, lat2_deg, lon2_deg))
    )
    az, _, dist = GEOD.inv(lon1.ravel(), lat1.ravel(), lon2.ravel(), lat2.ravel())
    return np.asarray(az, dtype=float).reshape(lat1.shape), np.asarray(dist, dtype=float).reshape(lat1.shape)


def distance_m(
    lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike
) -> NDArray[np.float64]:
    """Geodesic distance in metres between points, broadcast over arrays."""
    return _inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg)[1]


def azimuth_deg(
    lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike
) -> NDArray[np.float64]:
    """Forward azimuth (degrees clockwise from true north) from point 1 to point 2."""
    return _inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg)[0]


def destination(
    lat_deg: ArrayLike, lon_deg: ArrayLike, azimuth: ArrayLike, distance: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Point reached from (lat, lon) after ``distance`` metres along ``azimuth`` degrees."""
    lat, lon, az, d = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (lat_deg, lon_deg, azimuth, distance)))
    lon2, lat2, _ = GEOD.fwd(lon.ravel(), lat.ravel(), az.ravel(), d.ravel())
    return np.asarray(lat2, dtype=float).reshape(lat.shape), np.asarray(lon2, dtype=float).reshape(lat.shape)


def pairwise_distance_m(lat_a: ArrayLike, lon_a: ArrayLike, lat_b: ArrayLike, lon_b: ArrayLike) -> NDArray[np.float64]:
    """Matrix ``D[i, j]`` of geodesic distances from point ``a[i]`` to point ``b[j]``."""
    lat_a = np.asarray(lat_a, dtype=float).reshape(-1, 1)
    lon_a = np.asarray(lon_a, dtype=float).reshape(-1, 1)
    lat_b = np.asarray(lat_b, dtype=float).reshape(1, -1)
    lon_b = np.asarray(lon_b, dtype=float).reshape(1, -1)
    return distance_m(lat_a, lon_a, lat_b, lon_b)


@dataclass(frozen=True)
class LocalFrame:
    """Azimuthal-equidistant metric frame (x east, y north, metres) around a reference point.

    >>> f = LocalFrame(39.9845, 116.3160)
    >>> x, y = f.to_xy(39.9845, 116.3160)
    >>> float(abs(x)) < 1e-6 and float(abs(y)) < 1e-6
    True
    """

    ref_lat_deg: float
    ref_lon_deg: float
    _fwd: Transformer = field(init=False, repr=False, compare=False)
    _inv: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (-90.0 <= self.ref_lat_deg <= 90.0 and -180.0 <= self.ref_lon_deg <= 180.0):
            raise ValueError(f"reference point out of range: lat={self.ref_lat_deg}, lon={self.ref_lon_deg}")
        crs = CRS.from_proj4(
            f"+proj=aeqd +lat_0={self.ref_lat_deg} +lon_0={self.ref_lon_deg} +ellps=WGS84 +units=m +no_defs"
        )
        object.__setattr__(self, "_fwd", Transformer.from_crs("EPSG:4326", crs, always_xy=True))
        object.__setattr__(self, "_inv", Transformer.from_crs(crs, "EPSG:4326", always_xy=True))

    @classmethod
    def around(cls, lat_deg: ArrayLike, lon_deg: ArrayLike) -> LocalFrame:
        """A frame centred on the mean of the given points (fine for areas of a few km)."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        if lat.size == 0:
            raise ValueError("cannot centre a frame on zero points")
        return cls(float(np.mean(lat)), float(np.mean(lon)))

    def to_xy(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Project latitude/longitude (degrees) to local east/north metres."""
        x, y = self._fwd.transform(np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_latlon(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Inverse of :meth:`to_xy`."""
        lon, lat = self._inv.transform(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)

    def points_xy(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) array of local (x, y) metres: the shape clustering and placement take."""
        x, y = self.to_xy(lat_deg, lon_deg)
        return np.column_stack([np.ravel(x), np.ravel(y)])

    def points_latlon(self, xy_m: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) array of (lat, lon) degrees from (N, 2) local metres."""
        xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        lat, lon = self.to_latlon(xy[:, 0], xy[:, 1])
        return np.column_stack([np.ravel(lat), np.ravel(lon)])
