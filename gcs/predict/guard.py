"""Never worse than "last position", nor than any one predictor: online blending of forecasts from their record.

Every period the controller sees what really happened to the UEs it forecast. For K forecasts of one UE
at one lead, displacements ``d_k`` (forecast minus the position at forecast time), and the actual
displacement ``a``, the blended forecast ``sum_k alpha_k d_k`` has squared error
``sum |sum_k alpha_k d_k - a|^2`` over the record, minimised over the simplex

    alpha_k >= 0,  sum_k alpha_k <= 1        (stacked least squares, Breiman 1996)

``alpha = 0`` is reactive (plan on the current position), ``alpha = e_k`` trusts predictor k alone. With
one forecast (K = 1) this is ``alpha* = sum <d, a> / sum <d, d>`` clipped to [0, 1]: the shrinkage
guard. Because 0 and every ``e_k`` are in the simplex and ``alpha*`` minimises the error over it, the
blend is never farther from what happened than "last position", nor than any single predictor, on the
forecasts it was fitted to (tested properties). The sums are kept per UE and per lead (sample index
across the period, so a long lead that overshoots is shrunk more than a short one, i.e. the lead
shrinks), forgotten exponentially (``forgetting`` per update), and pooled over all UEs. A UE's factors
are its own optimum averaged with the pooled one, weighted by its (forgotten) number of scored periods
against ``prior_strength``: a UE seen for one period borrows half the fleet's record, a new UE starts
from it (``initial`` on the first forecast before any record). A convex mix of simplex points stays in it.

It works the same for any predictor (ESN, constant velocity, Kalman): it only sees forecasts and outcomes.

>>> g = ForecastGuard()
>>> d = np.array([[[10.0, 0.0]]])  # one UE, one lead: forecast 10 m east
>>> _ = g.update(["u"], d, np.array([[[5.0, 0.0]]]))  # it went 5 m
>>> round(float(g.weights(["u"], 1)[0, 0, 0]), 3)
0.5
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.predict.rows import drop_rows

Array = NDArray[np.float64]


def _as_stack(forecast_m: Array) -> Array:
    """(N, S, 2) one forecast, or (N, S, K, 2) K of them, as (N, S, K, 2)."""
    f = np.asarray(forecast_m, dtype=float)
    return f[:, :, None, :] if f.ndim == 3 else f


def simplex_least_squares(gram: Array, cross: Array) -> Array:
    """``argmin a'Ga - 2a'b`` over ``a >= 0, sum(a) <= 1``, batched: ``gram`` (..., K, K), ``cross`` (..., K).

    Exact for small K: the optimum of a convex quadratic over the simplex solves the equality-constrained
    problem on its support (free weights, with or without ``sum = 1`` active), so the best feasible of
    those 2^(K+1) - 1 candidates (and 0) is it. A tiny ridge keeps collinear forecasts solvable.
    """
    G = np.asarray(gram, dtype=float)
    b = np.asarray(cross, dtype=float)
    K = b.shape[-1]
    ridge = 1e-9 * np.trace(G, axis1=-2, axis2=-1)[..., None, None] + 1e-12
    G = G + ridge * np.eye(K)
    best = np.zeros(b.shape)
    best_obj = np.zeros(b.shape[:-1])  # the objective of alpha = 0
    for r in range(1, K + 1):
        for free in itertools.combinations(range(K), r):
            f = np.array(free)
            Gf, bf = G[..., f[:, None], f[None, :]], b[..., f]
            for on_edge in (False, True):
                if on_edge:  # sum = 1 active: the KKT system with one multiplier
                    M = np.zeros((*Gf.shape[:-2], r + 1, r + 1))
                    M[..., :r, :r], M[..., :r, r], M[..., r, :r] = Gf, 1.0, 1.0
                    rhs = np.concatenate([bf, np.ones((*bf.shape[:-1], 1))], axis=-1)
                    a_f = np.linalg.solve(M, rhs[..., None])[..., :r, 0]
                else:
                    a_f = np.linalg.solve(Gf, bf[..., None])[..., 0]
                ok = (a_f >= -1e-12).all(-1) & (a_f.sum(-1) <= 1.0 + 1e-9)
                a = np.zeros(b.shape)
                a[..., f] = np.clip(a_f, 0.0, None)
                obj = np.einsum("...i,...ij,...j->...", a, G, a) - 2.0 * (a * b).sum(-1)
                take = ok & (obj < best_obj - 1e-12 * np.abs(best_obj))
                best[take], best_obj[take] = a[take], obj[take]
    return best


class ForecastGuard:
    """Per-UE, per-lead blend factors of K forecasts from their past record (scikit-learn-style parameters).

    Parameters
    ----------
    forgetting : float
        Weight kept by the past at each update (0.7: the last ~3 periods dominate).
    prior_strength : float
        How many of its own periods a UE's record needs to outweigh the fleet-wide (pooled) factors.
    initial : float
        Factor of the first forecast before any has been scored (1: trust the primary predictor until it
        has a record; the others start at 0).
    """

    def __init__(self, forgetting: float = 0.7, prior_strength: float = 1.0, initial: float = 1.0) -> None:
        if not (0.0 <= forgetting < 1.0) or prior_strength < 0 or not (0.0 <= initial <= 1.0):
            raise ValueError("need 0 <= forgetting < 1, prior_strength >= 0 and 0 <= initial <= 1")
        self.forgetting = forgetting
        self.prior_strength = prior_strength
        self.initial = initial
        self.n_forecasts: int | None = None  # K, fixed by the first update
        self._index: dict[str, int] = {}
        self._gram = np.zeros((0, 0, 0, 0))  # (UEs, leads, K, K): forgotten sum of <d_k, d_j>
        self._cross = np.zeros((0, 0, 0))  # (UEs, leads, K): forgotten sum of <d_k, a>
        self._cnt = np.zeros((0, 0))  # (UEs, leads): forgotten count of scored forecasts
        self._pool_gram = np.zeros((0, 0, 0))  # (leads, K, K) the same, pooled over UEs
        self._pool_cross = np.zeros((0, 0))

    def _grow(self, ue_ids: Sequence[str], n_leads: int, K: int) -> NDArray[np.int64]:
        if self.n_forecasts is None:
            self.n_forecasts = K
            self._gram, self._cross = np.zeros((0, 0, K, K)), np.zeros((0, 0, K))
            self._pool_gram, self._pool_cross = np.zeros((0, K, K)), np.zeros((0, K))
        elif K != self.n_forecasts:
            raise ValueError(f"{K} forecasts per UE; this guard has scored {self.n_forecasts}")
        for u in dict.fromkeys(ue_ids):
            if u not in self._index:
                self._index[u] = len(self._index)
        rows, cols = len(self._index), max(n_leads, self._cnt.shape[1])
        if self._cnt.shape != (rows, cols):
            for name in ("_gram", "_cross", "_cnt"):
                old = getattr(self, name)
                grown = np.zeros((rows, cols, *old.shape[2:]))
                grown[: old.shape[0], : old.shape[1]] = old
                setattr(self, name, grown)
            for name in ("_pool_gram", "_pool_cross"):
                old = getattr(self, name)
                grown = np.zeros((cols, *old.shape[1:]))
                grown[: old.shape[0]] = old
                setattr(self, name, grown)
        return np.fromiter((self._index[u] for u in ue_ids), dtype=np.int64, count=len(ue_ids))

    def update(
        self, ue_ids: Sequence[str], forecast_m: Array, actual_m: Array, valid: NDArray[np.bool_] | None = None
    ) -> ForecastGuard:
        """Score one period's forecasts: displacements (N, S, 2), or (N, S, K, 2) for K predictors, from each
        UE's position at forecast time, against the actual ones (N, S, 2).

        ``valid`` (N, S) marks the samples whose outcome is known (a UE that vanished mid-period has fewer).
        """
        d = _as_stack(forecast_m)
        a = np.asarray(actual_m, dtype=float)
        if d.ndim != 4 or a.shape != d.shape[:2] + (2,) or d.shape[0] != len(ue_ids):
            raise ValueError(f"forecast {d.shape} and actual {a.shape} must be (len(ue_ids), S[, K], 2) and (.., S, 2)")
        ok = np.isfinite(d).all((-1, -2)) & np.isfinite(a).all(-1)
        if valid is not None:
            ok &= np.asarray(valid, dtype=bool)
        S, K = d.shape[1], d.shape[2]
        rows = self._grow(ue_ids, S, K)
        d, a = np.where(ok[..., None, None], d, 0.0), np.where(ok[..., None], a, 0.0)
        gram = np.einsum("nskc,nsjc->nskj", d, d)
        cross = np.einsum("nskc,nsc->nsk", d, a)
        f = self.forgetting
        self._gram[rows, :S] = f * self._gram[rows, :S] + gram
        self._cross[rows, :S] = f * self._cross[rows, :S] + cross
        self._cnt[rows, :S] = f * self._cnt[rows, :S] + ok
        self._pool_gram[:S] = f * self._pool_gram[:S] + gram.sum(axis=0)
        self._pool_cross[:S] = f * self._pool_cross[:S] + cross.sum(axis=0)
        return self

    def _start(self, n_leads: int) -> Array:
        K = self.n_forecasts or 1
        out = np.zeros((n_leads, K))
        out[:, 0] = self.initial
        return out

    def pooled(self, n_leads: int) -> Array:
        """The fleet-wide factors (n_leads, K) (``initial`` on the first forecast where nothing is scored yet)."""
        out = self._start(n_leads)
        if self.n_forecasts is None:
            return out
        m = min(n_leads, self._pool_cross.shape[0])
        has = np.trace(self._pool_gram[:m], axis1=-2, axis2=-1) > 1e-12
        out[:m][has] = simplex_least_squares(self._pool_gram[:m][has], self._pool_cross[:m][has])
        return out

    def weights(self, ue_ids: Sequence[str], n_leads: int) -> Array:
        """Blend factors (N, n_leads, K), on the simplex, for these UEs' next forecasts."""
        prior = self.pooled(n_leads)
        out = np.broadcast_to(prior, (len(ue_ids), *prior.shape)).copy()
        known = np.array([u in self._index for u in ue_ids], dtype=bool)
        if not known.any() or self._cnt.shape[1] == 0:
            return out
        rows = np.array([self._index[u] for u, k in zip(ue_ids, known) if k], dtype=np.int64)
        m = min(n_leads, self._cnt.shape[1])
        gram, cross = self._gram[rows, :m], self._cross[rows, :m]
        moved = np.trace(gram, axis1=-2, axis2=-1) > 1e-12  # a UE that never moved in a forecast: no evidence
        own = np.zeros(cross.shape)
        own[moved] = simplex_least_squares(gram[moved], cross[moved])
        n_own = np.where(moved, self._cnt[rows, :m], 0.0)[..., None]
        total = n_own + self.prior_strength
        mixed = (n_own * own + self.prior_strength * prior[:m]) / np.maximum(total, 1e-12)
        out[np.flatnonzero(known), :m] = np.where(total > 1e-12, mixed, prior[:m])
        return out

    def forget(self, ue_ids: Sequence[str]) -> None:
        """Drop UEs that left (their rows are compacted; the pooled record keeps what they taught)."""
        dropped = drop_rows(self._index, ue_ids)
        if dropped is None:
            return
        self._index, keep = dropped
        self._gram, self._cross, self._cnt = self._gram[keep], self._cross[keep], self._cnt[keep]


def blend(factors: Array, forecast_m: Array) -> Array:
    """The planned displacements (N, S, 2): ``sum_k alpha_k d_k`` for factors (N, S, K) and forecasts
    (N, S, 2) or (N, S, K, 2)."""
    out: Array = (np.asarray(factors, dtype=float)[..., None] * _as_stack(forecast_m)).sum(axis=2)
    return out


def bound_speed(displacement_m: Array, lead_s: Array, max_speed_m_s: float) -> Array:
    """Scale each forecast displacement (N, S, 2) down so that no UE moves faster than ``max_speed_m_s``
    on average over its lead ``lead_s`` (S,): a long-lead extrapolation of a GPS jump stays plausible.
    (For K forecasts per UE, (N, S, K, 2), give the leads as (S, 1).)"""
    d = np.asarray(displacement_m, dtype=float)
    dist = np.hypot(d[..., 0], d[..., 1])
    limit = max_speed_m_s * np.asarray(lead_s, dtype=float)[None, :]
    scale = np.where(dist > limit, limit / np.maximum(dist, 1e-12), 1.0)
    out: Array = d * scale[..., None]
    return out


def bound_box(
    displacement_m: Array, current_xy: Array, lo_xy: Array, hi_xy: Array, lead_s: Array, growth_m_s: Array
) -> Array:
    """Clip each forecast (N, S, K, 2), a displacement from ``current_xy`` (N, 2), into the box ``lo_xy`` ..
    ``hi_xy`` (2,) grown, at lead ``lead_s`` (S,), by ``growth_m_s`` (4,: the rates at which the lo x, lo y,
    hi x and hi y sides have been moving out), and widened per UE to hold its current position: a forecast
    stays inside the area the crowd is seen to fill, which follows a crowd on the move (a UE already
    outside it is not pulled back, only kept from going farther out)."""
    d = np.asarray(displacement_m, dtype=float)
    cur = np.asarray(current_xy, dtype=float)[:, None, None, :]
    g = np.asarray(growth_m_s, dtype=float)
    lead = np.asarray(lead_s, dtype=float)[None, :, None, None]
    lo = np.minimum(np.asarray(lo_xy, dtype=float) - g[:2] * lead, cur)
    hi = np.maximum(np.asarray(hi_xy, dtype=float) + g[2:] * lead, cur)
    out: Array = np.clip(cur + d, lo, hi) - cur
    return out
