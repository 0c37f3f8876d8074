"""Read ``id,lat,lon`` CSV files (UE snapshots, current and target UAV positions).

A header row is required and must name ``id``, ``lat`` and ``lon`` (any order;
extra columns are ignored, so a GeoLife export with ``t`` still reads). Any
problem is one :class:`gcs.errors.InputError` line ``FILE: row N: column C: problem``,
where N counts lines of the file (the header is row 1), as a spreadsheet does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .textio import csv_rows, read_text

REQUIRED = ("id", "lat", "lon")
LIMITS = {"lat": 90.0, "lon": 180.0}


@dataclass(frozen=True)
class PointsCsv:
    """Ids in file order and their (lat, lon) degrees as an (N, 2) array."""

    ids: tuple[str, ...]
    latlon: NDArray[np.float64]


def read_points_csv(path: str | Path) -> PointsCsv:
    """Read and validate an ``id,lat,lon`` file."""
    path = Path(path)
    rows = list(csv_rows(path, read_text(path, "file")))
    if not rows or all(not any(c.strip() for c in r) for _, r in rows):
        raise InputError(f"{path}: empty file; expected a header row 'id,lat,lon' and data rows")
    header = [c.strip().lower() for c in rows[0][1]]
    for col in REQUIRED:
        if col not in header:
            raise InputError(
                f"{path}: row 1: column {col}: missing from the header (got {','.join(header) or 'nothing'}; need id,lat,lon)"
            )
    idx = {c: header.index(c) for c in REQUIRED}
    ids: list[str] = []
    seen: dict[str, int] = {}
    coords: list[tuple[float, float]] = []
    for n, row in rows[1:]:
        if not any(c.strip() for c in row):
            continue  # blank line
        if len(row) < len(header):
            raise InputError(f"{path}: row {n}: expected {len(header)} columns, got {len(row)}")
        uid = row[idx["id"]].strip()
        if not uid:
            raise InputError(f"{path}: row {n}: column id: empty")
        if uid in seen:
            raise InputError(f"{path}: row {n}: column id: duplicate id {uid!r} (also row {seen[uid]})")
        vals = []
        for col in ("lat", "lon"):
            raw = row[idx[col]].strip()
            try:
                v = float(raw)
            except ValueError:
                raise InputError(f"{path}: row {n}: column {col}: not a number: {raw!r}") from None
            if not math.isfinite(v):
                raise InputError(f"{path}: row {n}: column {col}: not a finite number: {raw!r}")
            if abs(v) > LIMITS[col]:
                raise InputError(
                    f"{path}: row {n}: column {col}: {raw} is out of range [-{LIMITS[col]:g}, {LIMITS[col]:g}]"
                )
            vals.append(v)
        seen[uid] = n
        ids.append(uid)
        coords.append((vals[0], vals[1]))
    if not ids:
        raise InputError(f"{path}: no data rows after the header")
    return PointsCsv(tuple(ids), np.array(coords, dtype=float))
