"""Flight-log records as the page draws them: positions in the fence's local metric frame, big arrays thinned.

The page draws in metres east/north of the fence's centre (the same azimuthal-equidistant
:class:`~gcs.geo.LocalFrame` the planner uses), so it needs no map projection of its own and works
offline. Every record keeps its fields (read by name); this module only *adds* ``x``/``y`` next to
``lat``/``lon`` and, for the two per-UE records, replaces the lat/lon arrays by thinned x/y arrays:

- ``ues``: at most :data:`UE_COLUMNS` of the record's sample times (evenly spaced, the last always
  kept), the UE ids dropped (the page draws points, it does not name them);
- ``prediction``: the predicted position of every UE, as ``px``/``py``.

Pure functions: a record in, a record out, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pyproj import Transformer
from shapely.geometry import MultiPolygon, Polygon

from ..config import Fleet, parse_fleet
from ..errors import InputError
from ..fence import Fence
from ..fly.log import _clean
from ..plan.radio import coverage_radius_m

#: Sample times of a ``ues`` record kept for the page (the report keeps them all).
UE_COLUMNS = 4


@dataclass(frozen=True)
class Frame:
    """What projecting a run's records needs: its fleet, fence (with the local frame) and coverage radius."""

    fleet: Fleet
    fence: Fence
    radius_m: float

    @classmethod
    def of_start(cls, start: dict[str, Any]) -> Frame:
        if "fleet" not in start:
            raise InputError("flight log: 'start' record has no 'fleet': not a gcs flight log")
        fleet = parse_fleet(start["fleet"], "flight log start.fleet")
        return cls(fleet, fleet.geofence.fence(), coverage_radius_m(fleet.altitude_m, fleet.placement))

    def xy(self, lat: Any, lon: Any) -> tuple[np.ndarray, np.ndarray]:
        """Metres east/north, rounded to 0.1 m; NaN where the input is missing."""
        la = np.asarray(lat, dtype=float)
        lo = np.asarray(lon, dtype=float)
        x, y = self.fence.local.to_xy(la, lo)
        return np.round(x, 1), np.round(y, 1)

    def point(self, lat: Any, lon: Any) -> list[float] | None:
        if lat is None or lon is None or not (math.isfinite(lat) and math.isfinite(lon)):
            return None
        x, y = self.xy(lat, lon)
        return [float(x), float(y)]

    def ring(self, latlon: Any) -> list[list[float]]:
        a = np.asarray(latlon, dtype=float).reshape(-1, 2)
        x, y = self.xy(a[:, 0], a[:, 1])
        out: list[list[float]] = np.column_stack([x, y]).tolist()
        return out


def _rings(geom: Any) -> list[list[list[float]]]:
    """Exterior and interior rings of a (multi)polygon as [[x, y], ...] lists."""
    polys = list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom] if isinstance(geom, Polygon) else []
    out = []
    for p in polys:
        if p.is_empty:
            continue
        out.append(np.round(np.asarray(p.exterior.coords), 1).tolist())
        out.extend(np.round(np.asarray(r.coords), 1).tolist() for r in p.interiors)
    return out


def mercator_affine(frame: Frame, half_side_m: float = 2000.0) -> dict[str, list[float]]:
    """Least-squares affine maps local metres <-> Web Mercator metres around the fence (for ``--tiles``).

    Over a few km the azimuthal-equidistant frame and Web Mercator differ by a scale and a rotation to
    well under a pixel, so the page places XYZ tiles with six numbers instead of a projection library.
    """
    g = np.linspace(-half_side_m, half_side_m, 9)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    lat, lon = frame.fence.local.to_latlon(x, y)
    mx, my = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True).transform(lon, lat)
    a = np.column_stack([x, y, np.ones_like(x)])
    fwd = np.linalg.lstsq(a, np.column_stack([mx, my]), rcond=None)[0]  # 3x2
    b = np.column_stack([mx, my, np.ones_like(x)])
    inv = np.linalg.lstsq(b, np.column_stack([x, y]), rcond=None)[0]
    return {"to_mercator": fwd.T.ravel().tolist(), "from_mercator": inv.T.ravel().tolist()}


def start_extra(frame: Frame) -> dict[str, Any]:
    """The static layers, once per run: fence polygons, the margin line, homes, coverage radius."""
    gf, fleet = frame.fleet.geofence, frame.fleet
    allowed = Polygon(frame.ring(gf.inclusion)) if gf.inclusion else None
    for z in gf.exclusions:
        allowed = allowed.difference(Polygon(frame.ring(z))) if allowed is not None else None
    inner = allowed.buffer(-gf.margin_m) if allowed is not None and gf.margin_m > 0 else None
    return {
        "origin": {"lat": frame.fence.local.ref_lat_deg, "lon": frame.fence.local.ref_lon_deg},
        "inclusion": frame.ring(gf.inclusion) if gf.inclusion else [],
        "exclusions": [frame.ring(z) for z in gf.exclusions],
        "margin_m": gf.margin_m,
        "margin_rings": _rings(inner) if inner is not None else [],
        "homes": {v.id: frame.point(v.home.lat, v.home.lon) for v in fleet.vehicles},
        "vehicles": [v.id for v in fleet.vehicles],
        "radius_m": frame.radius_m,
        "altitude_m": fleet.altitude_m,
        "period_s": fleet.period_s,
        "mercator": mercator_affine(frame),
    }


def _ues(rec: dict[str, Any], frame: Frame) -> dict[str, Any]:
    ids, t = rec.get("ue_ids") or [], list(rec.get("t_s") or [])
    n, k = len(ids), len(t)
    out = {key: v for key, v in rec.items() if key not in ("ue_ids", "lat", "lon", "t_s")}
    out["n_ues"] = n
    if n == 0 or k == 0:
        out["cols"] = []
        return out
    lat = np.asarray(rec["lat"], dtype=float).reshape(n, -1)
    lon = np.asarray(rec["lon"], dtype=float).reshape(n, -1)
    keep = np.unique(np.round(np.linspace(0, k - 1, min(k, UE_COLUMNS))).astype(int))
    x, y = frame.xy(lat[:, keep], lon[:, keep])
    out["cols"] = [{"t": t[j], "x": x[:, i], "y": y[:, i]} for i, j in enumerate(keep)]
    return out


def _prediction(rec: dict[str, Any], frame: Frame) -> dict[str, Any]:
    out = {k: v for k, v in rec.items() if k not in ("ue_ids", "predicted")}
    p = np.asarray(rec.get("predicted") or [], dtype=float).reshape(-1, 2)
    out["px"], out["py"] = frame.xy(p[:, 0], p[:, 1])
    return out


def _with_xy(d: dict[str, Any], frame: Frame) -> dict[str, Any]:
    p = frame.point(d.get("lat"), d.get("lon"))
    return {**d, "x": p[0], "y": p[1]} if p else dict(d)


def to_ui(rec: dict[str, Any], frame: Frame) -> dict[str, Any]:
    """One log record as the page reads it (JSON-safe)."""
    kind = rec.get("type")
    if kind == "ues":
        out = _ues(rec, frame)
    elif kind == "prediction":
        out = _prediction(rec, frame)
    elif kind == "plan":
        out = dict(rec)
        out["targets"] = [_with_xy(t, frame) for t in rec.get("targets") or []]
        out["uav_xy"] = {k: frame.point(*v) for k, v in (rec.get("uav_positions") or {}).items()}
    elif kind == "command":
        out = _with_xy(rec, frame)
        if rec.get("from_latlon"):
            out["from_xy"] = frame.point(*rec["from_latlon"])
    elif kind in ("state", "exit") and isinstance(rec.get("vehicles"), dict):
        out = dict(rec)
        out["vehicles"] = {k: _with_xy(v, frame) for k, v in rec["vehicles"].items()}
    elif kind == "start":
        out = {**rec, "ui": start_extra(frame)}
    else:
        out = dict(rec)
    clean: dict[str, Any] = _clean(out)
    return clean
