"""Kuhn-Munkres assignment of UAV-BSs to targets (``scipy.optimize.linear_sum_assignment``).

The paper's EEDO problem (P1) is a minimum-weight perfect bipartite matching of
current positions to next positions. Here it also copes with what a real fleet
brings:

* rectangular problems: more UAVs than targets (some UAVs get none) or fewer
  (some targets stay empty); ``min(n_uav, n_target)`` pairs are made;
* pairs that are not allowed (battery too low for the round trip, path not
  allowed) are excluded by a boolean mask. With ``partial=False`` a problem
  whose allowed pairs cannot give ``min(n_uav, n_target)`` pairs raises
  :class:`gcs.errors.InfeasibleError` naming why; with ``partial=True`` the
  most pairs possible are made and the rest reported.

Excluded pairs get a cost ``big`` larger than any sum of allowed costs, so the
solver first maximises the number of allowed pairs and then minimises their
cost; chosen pairs at ``big`` are then dropped (or make the problem infeasible).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from gcs.errors import InfeasibleError


@dataclass(frozen=True)
class Assignment:
    """Chosen ``(row, col)`` pairs (row = UAV, col = target), their total cost, and what stayed unmatched."""

    rows: NDArray[np.int_]
    cols: NDArray[np.int_]
    total_cost: float
    unmatched_rows: NDArray[np.int_]
    unmatched_cols: NDArray[np.int_]


def _names(names: Sequence[str] | None, n: int, kind: str) -> list[str]:
    return list(names) if names is not None else [f"{kind} {i}" for i in range(n)]


def solve_assignment(
    cost: ArrayLike,
    allowed: ArrayLike | None = None,
    *,
    partial: bool = False,
    row_names: Sequence[str] | None = None,
    col_names: Sequence[str] | None = None,
    reasons: dict[tuple[int, int], str] | None = None,
) -> Assignment:
    """Minimum-cost matching of rows to columns over allowed pairs.

    ``reasons`` (optional, ``(row, col) -> text``) explains excluded pairs in the
    infeasibility message.
    """
    c = np.asarray(cost, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"cost must be a 2-D matrix, got shape {c.shape}")
    n, m = c.shape
    ok = np.ones_like(c, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if ok.shape != c.shape:
        raise ValueError(f"allowed mask shape {ok.shape} differs from cost shape {c.shape}")
    if np.any(~np.isfinite(c[ok])) or np.any(c[ok] < 0):
        raise ValueError("allowed costs must be finite and non-negative")
    rn, cn = _names(row_names, n, "row"), _names(col_names, m, "col")
    empty = np.zeros(0, dtype=int)
    if n == 0 or m == 0:
        return Assignment(empty, empty, 0.0, np.arange(n), np.arange(m))
    big = (float(c[ok].sum()) + 1.0) * 2.0 if ok.any() else 1.0
    work = np.where(ok, c, big)
    rows, cols = linear_sum_assignment(work)
    good = ok[rows, cols]
    if not partial and not good.all():
        raise InfeasibleError(_why(ok, rn, cn, reasons))
    rows, cols = rows[good], cols[good]
    return Assignment(
        rows.astype(int),
        cols.astype(int),
        float(c[rows, cols].sum()),
        np.setdiff1d(np.arange(n), rows),
        np.setdiff1d(np.arange(m), cols),
    )


def _why(ok: NDArray[np.bool_], rn: list[str], cn: list[str], reasons: dict[tuple[int, int], str] | None) -> str:
    n, m = ok.shape
    need = min(n, m)
    dead_rows = [i for i in range(n) if not ok[i].any()]
    dead_cols = [j for j in range(m) if not ok[:, j].any()]

    def because(i: int, j: int) -> str:
        return f" ({reasons[(i, j)]})" if reasons and (i, j) in reasons else ""

    if n <= m and dead_rows:
        i = dead_rows[0]
        return f"infeasible assignment: {rn[i]} has no allowed target{because(i, int(np.argmin(~ok[i])))}"
    if m <= n and dead_cols:
        j = dead_cols[0]
        return f"infeasible assignment: no UAV is allowed to fly to {cn[j]}{because(0, j)}"
    return (
        f"infeasible assignment: the allowed pairs cannot give {need} disjoint UAV-target pairs "
        f"({int(ok.sum())} of {n * m} pairs allowed)"
    )
