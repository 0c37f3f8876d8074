"""Geofence geometry: an inclusion polygon with exclusion zones, in a local metric frame.

The same :class:`Fence` answers "is this target allowed?" for the planner, the
controller's last check before a command leaves, and the report. Targets
outside are moved to the nearest allowed point, kept ``margin_m`` inside the
boundary so that GPS noise and overshoot on arrival do not breach the fence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from .geo import LocalFrame

LatLon = tuple[float, float]


def polygon_problem(vertices: Sequence[LatLon]) -> str | None:
    """Why a closed lat/lon ring is not a usable fence polygon, or ``None`` if it is.

    The ring must repeat its first vertex at the end (as GeoJSON does), so a
    truncated list in a config file is caught instead of being silently closed.
    """
    if len(vertices) < 4:
        return f"needs at least 3 distinct vertices plus the closing one, got {len(vertices)} points"
    if tuple(vertices[0]) != tuple(vertices[-1]):
        return f"does not close: last vertex {tuple(vertices[-1])} differs from first {tuple(vertices[0])}"
    if len({tuple(v) for v in vertices[:-1]}) < 3:
        return "has zero area: fewer than 3 distinct vertices"
    frame = LocalFrame.around([v[0] for v in vertices[:-1]], [v[1] for v in vertices[:-1]])
    poly = Polygon(frame.points_xy([v[0] for v in vertices], [v[1] for v in vertices]))
    if not poly.is_valid:
        return f"is not a simple polygon ({shapely.is_valid_reason(poly)})"
    # area/perimeter is half the mean width of a thin shape: below 1 m the ring is a sliver
    # (collinear or coincident vertices), which no vehicle can be kept inside.
    if poly.area <= 0.0 or poly.area / poly.length < 1.0:
        return f"has zero area: degenerate ring ({poly.area:.3g} m^2 inside {poly.length:.0f} m of boundary)"
    return None


@dataclass(frozen=True)
class Fence:
    """Allowed flight area: inside ``inclusion`` and outside every ``exclusions`` polygon.

    Vertices are (lat, lon) degrees in closed rings. An empty inclusion means
    "no horizontal limit" (only exclusion zones apply).
    """

    inclusion: tuple[LatLon, ...]
    exclusions: tuple[tuple[LatLon, ...], ...] = ()
    margin_m: float = 5.0
    frame: LocalFrame | None = None
    _allowed: BaseGeometry = field(init=False, repr=False, compare=False)
    _shrunk: BaseGeometry = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        frame = self.frame
        if frame is None:
            # Centre on the distinct vertices (closing vertices repeat the first ones).
            distinct = list(self.inclusion[:-1]) + [v for z in self.exclusions for v in z[:-1]]
            if not distinct:
                raise ValueError("a fence needs an inclusion polygon, exclusion zones, or an explicit frame")
            frame = LocalFrame.around([p[0] for p in distinct], [p[1] for p in distinct])
            object.__setattr__(self, "frame", frame)
        # No inclusion polygon: a 1000 km disk stands in for "anywhere".
        region = Polygon(frame.points_xy(*zip(*self.inclusion))) if self.inclusion else Point(0.0, 0.0).buffer(1e6)
        for zone in self.exclusions:
            region = region.difference(Polygon(frame.points_xy(*zip(*zone))))
        object.__setattr__(self, "_allowed", region)
        # The margin-shrunk area is what nearest_allowed aims for; an area thinner than the margin keeps the whole.
        shrunk = region.buffer(-self.margin_m) if self.margin_m > 0 else region
        object.__setattr__(self, "_shrunk", shrunk if not shrunk.is_empty else region)
        shapely.prepare(region)

    @property
    def local(self) -> LocalFrame:
        """The metric frame the fence is drawn in (set in ``__post_init__`` when not given)."""
        assert self.frame is not None
        return self.frame

    def allowed_area_m2(self) -> float:
        """Area left for targets once kept ``margin_m`` inside the boundary (0: the margin swallows the fence)."""
        shrunk = self._allowed.buffer(-self.margin_m) if self.margin_m > 0 else self._allowed
        return float(shrunk.area)

    def contains(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> NDArray[np.bool_]:
        """True where a point is allowed (boundary counts as inside)."""
        xy = self.local.points_xy(lat_deg, lon_deg)
        ok = shapely.covers(self._allowed, shapely.points(xy))
        return np.asarray(ok, dtype=bool).reshape(np.shape(lat_deg))

    def path_allowed(
        self, lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike
    ) -> NDArray[np.bool_]:
        """True where the straight segment from point 1 to point 2 stays inside the allowed area.

        A vehicle sent to a goto target flies (nearly) straight, so a target is
        only safe for a UAV if the leg to it does not cross an exclusion zone or
        leave a concave inclusion polygon. Broadcast over arrays.
        """
        frame = self.local
        # Project each end in its own (small) shape; an n x m problem has only n + m ends.
        la1, lo1 = np.broadcast_arrays(np.asarray(lat1_deg, dtype=float), np.asarray(lon1_deg, dtype=float))
        la2, lo2 = np.broadcast_arrays(np.asarray(lat2_deg, dtype=float), np.asarray(lon2_deg, dtype=float))
        shape = np.broadcast_shapes(la1.shape, la2.shape)
        x1, y1 = frame.to_xy(la1, lo1)
        x2, y2 = frame.to_xy(la2, lo2)
        region = self._allowed
        if region.convex_hull.area - region.area <= 1e-9 * max(region.area, 1.0):
            # Convex allowed area: a segment is inside exactly when both ends are.
            in1 = np.asarray(
                shapely.covers(region, shapely.points(np.reshape(x1, -1), np.reshape(y1, -1))), dtype=bool
            ).reshape(la1.shape)
            in2 = np.asarray(
                shapely.covers(region, shapely.points(np.reshape(x2, -1), np.reshape(y2, -1))), dtype=bool
            ).reshape(la2.shape)
            ok = in1 & in2
        else:
            bx1, by1, bx2, by2 = (np.broadcast_to(v, shape).ravel() for v in (x1, y1, x2, y2))
            ok = shapely.covers(
                region,
                shapely.linestrings(np.stack([np.column_stack([bx1, by1]), np.column_stack([bx2, by2])], axis=1)),
            )
        return np.asarray(ok, dtype=bool).reshape(shape)

    def nearest_allowed(self, lat_deg: float, lon_deg: float) -> LatLon:
        """The allowed point nearest to (lat, lon), ``margin_m`` inside the boundary where possible.

        A point already allowed and at least the margin away from the edge is
        returned unchanged.
        """
        frame = self.local
        x, y = frame.to_xy(lat_deg, lon_deg)
        p = Point(float(x), float(y))
        target = self._shrunk
        if target.covers(p):
            return float(lat_deg), float(lon_deg)
        q = nearest_points(target, p)[0]
        lat, lon = frame.to_latlon(q.x, q.y)
        return float(lat), float(lon)
