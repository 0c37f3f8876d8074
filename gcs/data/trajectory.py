"""The one in-memory form of UE fixes: columnar arrays sorted by (ue_id, t).

Readers (GeoLife, CSV), the synthetic generator and the feeds all produce a
:class:`Trajectories`, so resampling, windowing and the controller take one
shape whatever the source.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Trajectories:
    """Fixes of many UEs: ``ue_id[i]`` was at ``(lat_deg[i], lon_deg[i])`` at ``t_s[i]`` (Unix seconds, UTC).

    Rows are sorted by ``(ue_id, t_s)``; build with :meth:`from_arrays` to get that guaranteed.
    ``mode`` is an optional transport-mode label per fix (GeoLife ``labels.txt``; ``""`` = unknown).
    """

    ue_id: NDArray[np.str_]
    t_s: NDArray[np.float64]
    lat_deg: NDArray[np.float64]
    lon_deg: NDArray[np.float64]
    mode: NDArray[np.str_] | None = None

    @classmethod
    def from_arrays(
        cls,
        ue_id: ArrayLike,
        t_s: ArrayLike,
        lat_deg: ArrayLike,
        lon_deg: ArrayLike,
        mode: ArrayLike | None = None,
    ) -> Trajectories:
        ue = np.asarray(ue_id).astype(str)
        t = np.asarray(t_s, dtype=float).ravel()
        lat = np.asarray(lat_deg, dtype=float).ravel()
        lon = np.asarray(lon_deg, dtype=float).ravel()
        if not (ue.shape == t.shape == lat.shape == lon.shape):
            raise ValueError(f"column lengths differ: ue_id {ue.shape}, t {t.shape}, lat {lat.shape}, lon {lon.shape}")
        order = np.lexsort((t, ue))
        md = None if mode is None else np.asarray(mode).astype(str)[order]
        return cls(ue[order], t[order], lat[order], lon[order], md)

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def ue_ids(self) -> list[str]:
        """Distinct UE ids in sorted order."""
        return [str(u) for u in np.unique(self.ue_id)]

    def groups(self) -> Iterator[tuple[str, slice]]:
        """``(ue_id, slice)`` of each UE's contiguous rows (rows are sorted by UE)."""
        if len(self) == 0:
            return
        starts = np.flatnonzero(np.r_[True, self.ue_id[1:] != self.ue_id[:-1]])
        ends = np.r_[starts[1:], len(self)]
        for s, e in zip(starts, ends):
            yield str(self.ue_id[s]), slice(int(s), int(e))

    def select(self, ue_ids: list[str] | set[str]) -> Trajectories:
        """Only the rows of the given UEs."""
        keep = np.isin(self.ue_id, np.asarray(sorted(ue_ids), dtype=str))
        return Trajectories(
            self.ue_id[keep],
            self.t_s[keep],
            self.lat_deg[keep],
            self.lon_deg[keep],
            None if self.mode is None else self.mode[keep],
        )
