"""The project's one reader of the trajectory interchange: CSV with header ``ue_id,t,lat,lon`` (t in Unix s, UTC).

Used by ``gcs predict --data FILE.csv`` and by the replay feed (``gcs fly --feed
csv:FILE``), so both accept the same files and count the same drop reasons.

* The header row names the columns, in any order; ``id`` is accepted for
  ``ue_id`` and extra columns are ignored. A missing column is an
  :class:`InputError` naming the file.
* The text is UTF-8 (a BOM is accepted) under the size cap of
  :func:`gcs.textio.read_text`.
* Reading is forgiving row by row: a row that cannot be a fix is skipped and
  counted under the live feed's reason (:func:`gcs.feed.base.parse_fix`:
  ``missing_field``, ``bad_id``, ``not_number``, ``non_finite``, ``lat_range``,
  ``lon_range``), and a second fix of a UE at the same time is
  ``duplicate_time``. Rows out of time order are sorted, not dropped (a replay
  file can be sorted); :attr:`TrajCsv.reordered` says how many were.
* A file with no usable row at all is an :class:`InputError`.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.data.fixes import BadFix, parse_fix
from gcs.data.trajectory import Trajectories
from gcs.errors import InputError
from gcs.textio import csv_rows, read_text

HEADER = ("ue_id", "t", "lat", "lon")
ID_ALIASES = ("ue_id", "id")


@dataclass(frozen=True)
class TrajCsv:
    """What a ``ue_id,t,lat,lon`` file held: the fixes (sorted by UE then time), drops by reason, rows re-sorted."""

    traj: Trajectories
    skipped: Counter[str]
    reordered: int
    rows: int


def _columns(path: Path, header: list[str]) -> tuple[int, int, int, int]:
    cols = [h.strip().lower() for h in header]
    id_col = next((cols.index(a) for a in ID_ALIASES if a in cols), None)
    missing = ([] if id_col is not None else ["ue_id"]) + [c for c in HEADER[1:] if c not in cols]
    if id_col is None or missing:
        got = ",".join(cols)[:80] or "nothing"
        raise InputError(
            f"{path}: line 1: header: missing column(s) {', '.join(missing)} (got {got!r}); expected ue_id,t,lat,lon"
        )
    return id_col, cols.index("t"), cols.index("lat"), cols.index("lon")


def read_fixes(path: str | Path) -> TrajCsv:
    """Read a ``ue_id,t,lat,lon`` file; see the module docstring for the rules."""
    path = Path(path)
    rows = csv_rows(path, read_text(path, "file"))
    first = next(rows, None)
    if first is None:
        raise InputError(f"{path}: empty file; expected a header 'ue_id,t,lat,lon' and data rows")
    cols = _columns(path, first[1])
    width = max(cols) + 1
    skipped: Counter[str] = Counter()
    ue: list[str] = []
    tt: list[float] = []
    lat: list[float] = []
    lon: list[float] = []
    n_rows = 0
    for _, row in rows:
        if not any(c.strip() for c in row):
            continue  # blank line
        n_rows += 1
        if len(row) < width:
            skipped["missing_field"] += 1
            continue
        try:
            fix = parse_fix({"ue_id": row[cols[0]], "t": row[cols[1]], "lat": row[cols[2]], "lon": row[cols[3]]})
        except BadFix as err:
            skipped[err.reason] += 1
            continue
        ue.append(fix.ue_id)
        tt.append(fix.t)
        lat.append(fix.lat)
        lon.append(fix.lon)
    if not ue:
        why = ", ".join(f"{k} {v}" for k, v in sorted(skipped.items()))
        raise InputError(f"{path}: no usable rows ({n_rows} data row(s), all skipped{': ' + why if why else ''})")
    reordered = _out_of_order(np.asarray(ue), np.asarray(tt))
    traj = Trajectories.from_arrays(ue, tt, lat, lon)
    dup = np.r_[False, (traj.ue_id[1:] == traj.ue_id[:-1]) & (np.diff(traj.t_s) <= 0)]
    if dup.any():
        skipped["duplicate_time"] += int(dup.sum())
        traj = Trajectories(traj.ue_id[~dup], traj.t_s[~dup], traj.lat_deg[~dup], traj.lon_deg[~dup])
    return TrajCsv(traj, skipped, reordered, n_rows)


def _out_of_order(ue: np.ndarray, t: np.ndarray) -> int:
    """How many rows come earlier in a UE's own time than the row of that UE before them (file order)."""
    order = np.argsort(ue, kind="stable")  # each UE's rows, in file order
    u, tt = ue[order], t[order]
    return int(np.count_nonzero((u[1:] == u[:-1]) & (tt[1:] < tt[:-1])))


def write_csv(traj: Trajectories, path: str | Path) -> None:
    """Write ``ue_id,t,lat,lon`` (t with millisecond, coordinates with 1e-7 degree resolution)."""
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        for row in zip(traj.ue_id, traj.t_s, traj.lat_deg, traj.lon_deg):
            w.writerow((row[0], f"{row[1]:.3f}", f"{row[2]:.7f}", f"{row[3]:.7f}"))
