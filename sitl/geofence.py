"""The vehicle's geofence: MAVLink fence items turned into :class:`gcs.fence.Fence` geometry.

PX4 semantics (navigator/geofence.cpp): a point is allowed when it lies inside
at least one inclusion area (if there are any) and outside every exclusion
area. Polygons come as runs of ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION``
(5001) / ``..._EXCLUSION`` (5002) items whose param1 is the vertex count;
circles as ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION`` (5003) / ``..._EXCLUSION``
(5004) with the radius in param1. Circles become 72-gons built with
:func:`gcs.geo.destination` so all geometry goes through one library.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.fence import Fence
from gcs.geo import destination

POLY_IN, POLY_OUT, CIRCLE_IN, CIRCLE_OUT = 5001, 5002, 5003, 5004
FENCE_COMMANDS = (POLY_IN, POLY_OUT, CIRCLE_IN, CIRCLE_OUT)


@dataclass(frozen=True)
class FenceItem:
    """One stored MISSION_ITEM_INT of mission type FENCE (kept verbatim for download)."""

    command: int
    frame: int
    param1: float
    param2: float
    lat_deg: float
    lon_deg: float
    alt_m: float


def _circle_ring(lat: float, lon: float, radius_m: float, n: int = 72) -> tuple[tuple[float, float], ...]:
    az = np.linspace(0.0, 360.0, n, endpoint=False)
    la, lo = destination(np.full(n, lat), np.full(n, lon), az, np.full(n, radius_m))
    ring = [(float(a), float(b)) for a, b in zip(la, lo)]
    return tuple(ring + [ring[0]])


def items_problem(items: list[FenceItem]) -> str | None:
    """Why a fence upload is unusable (PX4 answers MAV_MISSION_INVALID), or None."""
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in FENCE_COMMANDS:
            return f"item {i}: command {it.command} is not a fence item"
        if it.command in (POLY_IN, POLY_OUT):
            n = int(it.param1)
            if n < 3:
                return f"item {i}: polygon with {n} vertices"
            run = items[i : i + n]
            if len(run) < n or any(r.command != it.command for r in run):
                return f"item {i}: polygon declares {n} vertices but has fewer"
            i += n
        else:
            if it.param1 <= 0:
                return f"item {i}: circle radius {it.param1}"
            i += 1
    return None


class VehicleFence:
    """Allowed region of one vehicle (empty = no fence)."""

    def __init__(self, items: list[FenceItem] | None = None) -> None:
        self.items: list[FenceItem] = []
        self._areas: list[Fence] = []
        self.set_items(items or [])

    def set_items(self, items: list[FenceItem]) -> None:
        inclusions: list[tuple[tuple[float, float], ...]] = []
        exclusions: list[tuple[tuple[float, float], ...]] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in (POLY_IN, POLY_OUT):
                n = int(it.param1)
                vertices = [(r.lat_deg, r.lon_deg) for r in items[i : i + n]]
                (inclusions if it.command == POLY_IN else exclusions).append(tuple(vertices + [vertices[0]]))
                i += n
            else:
                circle = _circle_ring(it.lat_deg, it.lon_deg, it.param1)
                (inclusions if it.command == CIRCLE_IN else exclusions).append(circle)
                i += 1
        self.items = list(items)
        if not items:
            self._areas = []
        elif inclusions:
            self._areas = [Fence(inc, tuple(exclusions), margin_m=0.0) for inc in inclusions]
        else:
            self._areas = [Fence((), tuple(exclusions), margin_m=0.0)]

    @property
    def active(self) -> bool:
        return bool(self._areas)

    def contains(self, lat_deg: float, lon_deg: float) -> bool:
        """True when (lat, lon) is allowed (always, without a fence)."""
        if not self._areas:
            return True
        return any(bool(f.contains(lat_deg, lon_deg)) for f in self._areas)
