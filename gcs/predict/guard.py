"""Never worse than "last position": online shrinkage of each predictor's forecasts from its own record.

Every period the controller sees what really happened to the UEs it forecast. For a forecast
displacement ``d`` (forecast minus the position at forecast time) and the actual displacement ``a``,
the shrunk forecast ``alpha * d`` has squared error ``sum |alpha d - a|^2``, minimised by

    alpha* = sum <d, a> / sum <d, d>        (least squares; clipped to [0, 1])

``alpha = 1`` trusts the forecast, ``alpha = 0`` is reactive (plan on the current position). Because
0 is inside the clip range and ``alpha*`` minimises the error over it, the shrunk forecast is never
farther from what happened than "last position" on the forecasts it was fitted to (a tested property).
The sums are kept per UE and per lead (sample index across the period, so a long lead that overshoots
is shrunk more than a short one, i.e. the lead shrinks), forgotten exponentially (``forgetting`` per
update), and pooled over all UEs. A UE's factor is its own ``alpha*`` averaged with the pooled one,
weighted by its (forgotten) number of scored periods against ``prior_strength``: a UE seen for one
period borrows half the fleet's record, a new UE starts from it (``initial`` before any record).

It works the same for any predictor (ESN, constant velocity, Kalman): it only sees forecasts and outcomes.

>>> g = ForecastGuard()
>>> d = np.array([[[10.0, 0.0]]])  # one UE, one lead: forecast 10 m east
>>> _ = g.update(["u"], d, np.array([[[5.0, 0.0]]]))  # it went 5 m
>>> round(float(g.weights(["u"], 1)[0, 0]), 3)
0.5
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.predict.rows import drop_rows

Array = NDArray[np.float64]


class ForecastGuard:
    """Per-UE, per-lead shrinkage factors from past forecasts (scikit-learn-style parameters in ``__init__``).

    Parameters
    ----------
    forgetting : float
        Weight kept by the past at each update (0.7: the last ~3 periods dominate).
    prior_strength : float
        How many of its own periods a UE's record needs to outweigh the fleet-wide (pooled) factor.
    initial : float
        Factor before any forecast has been scored (1: trust the predictor until it has a record).
    """

    def __init__(self, forgetting: float = 0.7, prior_strength: float = 1.0, initial: float = 1.0) -> None:
        if not (0.0 <= forgetting < 1.0) or prior_strength < 0 or not (0.0 <= initial <= 1.0):
            raise ValueError("need 0 <= forgetting < 1, prior_strength >= 0 and 0 <= initial <= 1")
        self.forgetting = forgetting
        self.prior_strength = prior_strength
        self.initial = initial
        self._index: dict[str, int] = {}
        self._num = np.zeros((0, 0))  # (UEs, leads): forgotten sum of <d, a>
        self._den = np.zeros((0, 0))  # forgotten sum of <d, d>
        self._cnt = np.zeros((0, 0))  # forgotten count of scored forecasts
        self._pool_num = np.zeros(0)  # (leads,) the same, pooled over UEs
        self._pool_den = np.zeros(0)

    def _grow(self, ue_ids: Sequence[str], n_leads: int) -> NDArray[np.int64]:
        new = [u for u in dict.fromkeys(ue_ids) if u not in self._index]
        for u in new:
            self._index[u] = len(self._index)
        rows, cols = len(self._index), max(n_leads, self._num.shape[1])
        if self._num.shape != (rows, cols):
            for name in ("_num", "_den", "_cnt"):
                old = getattr(self, name)
                grown = np.zeros((rows, cols))
                grown[: old.shape[0], : old.shape[1]] = old
                setattr(self, name, grown)
            for name in ("_pool_num", "_pool_den"):
                old = getattr(self, name)
                setattr(self, name, np.concatenate([old, np.zeros(cols - old.size)]))
        return np.fromiter((self._index[u] for u in ue_ids), dtype=np.int64, count=len(ue_ids))

    def update(
        self, ue_ids: Sequence[str], forecast_m: Array, actual_m: Array, valid: NDArray[np.bool_] | None = None
    ) -> ForecastGuard:
        """Score one period's forecasts: displacements (N, S, 2) from each UE's position at forecast time.

        ``valid`` (N, S) marks the samples whose outcome is known (a UE that vanished mid-period has fewer).
        """
        d = np.asarray(forecast_m, dtype=float)
        a = np.asarray(actual_m, dtype=float)
        if d.shape != a.shape or d.ndim != 3 or d.shape[0] != len(ue_ids):
            raise ValueError(f"forecast {d.shape} and actual {a.shape} must both be (len(ue_ids), S, 2)")
        ok = np.isfinite(d).all(-1) & np.isfinite(a).all(-1)
        if valid is not None:
            ok &= np.asarray(valid, dtype=bool)
        rows = self._grow(ue_ids, d.shape[1])
        S = d.shape[1]
        da = np.where(ok, (np.nan_to_num(d) * np.nan_to_num(a)).sum(-1), 0.0)
        dd = np.where(ok, (np.nan_to_num(d) ** 2).sum(-1), 0.0)
        f = self.forgetting
        self._num[rows, :S] = f * self._num[rows, :S] + da
        self._den[rows, :S] = f * self._den[rows, :S] + dd
        self._cnt[rows, :S] = f * self._cnt[rows, :S] + ok
        self._pool_num[:S] = f * self._pool_num[:S] + da.sum(axis=0)
        self._pool_den[:S] = f * self._pool_den[:S] + dd.sum(axis=0)
        return self

    def pooled(self, n_leads: int) -> Array:
        """The fleet-wide factor per lead (``initial`` where nothing has been scored yet)."""
        out = np.full(n_leads, self.initial)
        m = min(n_leads, self._pool_den.size)
        den = self._pool_den[:m]
        has = den > 1e-12
        out[:m][has] = np.clip(self._pool_num[:m][has] / den[has], 0.0, 1.0)
        return out

    def weights(self, ue_ids: Sequence[str], n_leads: int) -> Array:
        """Shrinkage factors (N, n_leads) in [0, 1] for these UEs' next forecasts."""
        prior = self.pooled(n_leads)
        out = np.broadcast_to(prior, (len(ue_ids), n_leads)).copy()
        known = np.array([u in self._index for u in ue_ids], dtype=bool)
        if not known.any() or self._num.shape[1] == 0:
            return out
        rows = np.array([self._index[u] for u, k in zip(ue_ids, known) if k], dtype=np.int64)
        m = min(n_leads, self._num.shape[1])
        den = self._den[rows, :m]
        own = np.clip(self._num[rows, :m] / np.where(den > 1e-12, den, 1.0), 0.0, 1.0)
        n_own = np.where(den > 1e-12, self._cnt[rows, :m], 0.0)  # a UE that never moved in a forecast: no evidence
        mixed = (n_own * own + self.prior_strength * prior[:m]) / np.maximum(n_own + self.prior_strength, 1e-12)
        out[np.flatnonzero(known), :m] = np.where(n_own + self.prior_strength > 1e-12, mixed, prior[:m])
        return out

    def forget(self, ue_ids: Sequence[str]) -> None:
        """Drop UEs that left (their rows are compacted; the pooled record keeps what they taught)."""
        dropped = drop_rows(self._index, ue_ids)
        if dropped is None:
            return
        self._index, keep = dropped
        self._num, self._den, self._cnt = self._num[keep], self._den[keep], self._cnt[keep]


def bound_speed(displacement_m: Array, lead_s: Array, max_speed_m_s: float) -> Array:
    """Scale each forecast displacement (N, S, 2) down so that no UE moves faster than ``max_speed_m_s``
    on average over its lead ``lead_s`` (S,): a long-lead extrapolation of a GPS jump stays plausible."""
    d = np.asarray(displacement_m, dtype=float)
    dist = np.hypot(d[..., 0], d[..., 1])
    limit = max_speed_m_s * np.asarray(lead_s, dtype=float)[None, :]
    scale = np.where(dist > limit, limit / np.maximum(dist, 1e-12), 1.0)
    out: Array = d * scale[..., None]
    return out
