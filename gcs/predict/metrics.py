"""Error metrics: ADE, FDE, the paper's weighted RMSE (eq. 3) in metres and degrees, and speed classes.

Eq. 3 of the paper: ``RMSE = sqrt(sum_i w_i ||y_i - yhat_i||^2)`` with ``sum_i w_i = 1``
over the ``M`` predicted positions, where positions belonging to unexpected
movements (U-turns, right-angle turns) get smaller weights. Here a predicted
position is "after an unexpected turn" when the actual path's heading, measured
over ``turn_chunk_steps`` chunks that move at least ``turn_min_move_m``, has
turned by more than ``turn_deg`` from the heading at prediction time; those
positions get weight ``turn_weight`` relative to 1 for the others.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

SLOW_MPS = 2.0


def errors_m(pred: NDArray[Any], true: NDArray[Any]) -> NDArray[Any]:
    """Euclidean error (n, steps) in metres."""
    out: NDArray[Any] = np.linalg.norm(np.asarray(pred) - np.asarray(true), axis=-1)
    return out


def ade_m(pred: NDArray[Any], true: NDArray[Any], steps: int | None = None) -> float:
    """Average displacement error over the first ``steps`` predicted positions (all if None)."""
    e = errors_m(pred, true)[:, :steps]
    return float(e.mean()) if e.size else float("nan")


def fde_m(pred: NDArray[Any], true: NDArray[Any], steps: int | None = None) -> float:
    """Final displacement error at step ``steps`` (the last one if None)."""
    e = errors_m(pred, true)
    if e.size == 0:
        return float("nan")
    return float(e[:, (steps or e.shape[1]) - 1].mean())


def turn_weights(
    X: NDArray[Any],
    Y: NDArray[Any],
    turn_deg: float = 60.0,
    turn_weight: float = 0.5,
    turn_chunk_steps: int = 10,
    turn_min_move_m: float = 15.0,
) -> NDArray[Any]:
    """Eq. 3 weights (n, steps), summing to 1: positions after an unexpected turn count ``turn_weight``."""
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    n, F, _ = Y.shape
    c = turn_chunk_steps
    h0 = X[:, -1] - X[:, max(0, X.shape[1] - 1 - c)]
    path = np.concatenate([np.zeros((n, 1, 2)), Y], axis=1)  # Y is relative to the last history point
    seg = path[:, c::c] - path[:, :-c:c][:, : path[:, c::c].shape[1]]
    moved = np.linalg.norm(seg, axis=-1) >= turn_min_move_m
    cosang = (seg * h0[:, None, :]).sum(-1) / np.maximum(
        np.linalg.norm(seg, axis=-1) * np.linalg.norm(h0, axis=-1)[:, None], 1e-12
    )
    turned = moved & (cosang < np.cos(np.radians(turn_deg))) & (np.linalg.norm(h0, axis=-1)[:, None] >= turn_min_move_m)
    after = np.maximum.accumulate(turned, axis=1)  # once turned, the rest of the future is "unexpected"
    flag = np.zeros((n, F), dtype=bool)
    for j in range(after.shape[1]):
        flag[:, j * c : (j + 1) * c] = after[:, j : j + 1]
    w = np.where(flag, turn_weight, 1.0)
    out: NDArray[Any] = w / w.sum()
    return out


def weighted_rmse(pred: NDArray[Any], true: NDArray[Any], weights: NDArray[Any] | None = None) -> float:
    """Eq. 3: ``sqrt(sum w_i ||y_i - yhat_i||^2)``; uniform weights if none are given."""
    sq = (np.asarray(pred, dtype=float) - np.asarray(true, dtype=float)) ** 2
    sq = sq.sum(axis=-1)
    if sq.size == 0:
        return float("nan")
    w = np.full(sq.shape, 1.0 / sq.size) if weights is None else np.asarray(weights) / np.sum(weights)
    return float(np.sqrt((w * sq).sum()))


def history_speed_mps(X: NDArray[Any], step_s: float, chunk_steps: int = 10) -> NDArray[Any]:
    """Mean speed over the history from 30 s chunk displacements (robust to GPS jitter of a standing UE)."""
    X = np.asarray(X, dtype=float)
    a = X[:, ::chunk_steps]
    d = np.linalg.norm(np.diff(a, axis=1), axis=-1)
    out: NDArray[Any] = d.mean(axis=1) / (chunk_steps * step_s)
    return out


def speed_class(X: NDArray[Any], step_s: float) -> NDArray[np.str_]:
    """``"slow"`` (< 2 m/s over the history) or ``"fast"`` per window."""
    return np.where(history_speed_mps(X, step_s) < SLOW_MPS, "slow", "fast")
