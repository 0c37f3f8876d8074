"""From the fixes the loop collects to the UE positions the placement plans for (no I/O, no clock).

:class:`Forecaster` is what the controller holds. Each period it

1. feeds the fixes that arrived since the last decision to a streaming predictor, on the predictor's
   clock (``prediction.step_s``, a whole multiple of lambda): the state (ESN reservoir and encoder, or a
   baseline's ring buffer) is carried from fix to fix, never re-run over the whole window. If the window
   no longer reaches back to the last fix it fed (tau shorter than T), it rebuilds the state from the
   window, which is what the batch form does;
2. scores its previous period's forecast against what the UEs really did, in a
   :class:`gcs.predict.guard.ForecastGuard` (``prediction.guard``);
3. forecasts each UE at the sample times of the coming period, bounds the forecast (no UE faster than
   ``prediction.max_ue_speed_m_s``; a sample that would leave the geofence stays at the current
   position), and shrinks it toward the current position by the guard's factors, down to reactive.

What the placement gets (``prediction.planner``):

* ``whole_period`` (default): each UE's forecast trajectory at ``samples_per_period`` equally weighted
  times ``(j + 1/2) T / S`` after the decision: the UAV-BSs serve through the whole period, and the
  planner counts the users served at once at every sample (:func:`gcs.plan.plan_period`);
* ``midpoint``: the paper's one point per UE at ``T / 2``, for the reproduction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import Fleet
from ..errors import InputError
from ..feed.base import Window
from ..fence import Fence
from ..predict.guard import ForecastGuard, bound_speed
from ..predict.protocol import Predictor
from ..predict.streaming import StreamingPredictor

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Prediction:
    """What the placement plans for at one decision."""

    ue_ids: tuple[str, ...]
    current_latlon: Array  # (N, 2) at the decision time
    predicted_latlon: Array  # (N, 2) midpoint, or (N, S, 2) the whole period's samples
    lead_s: float  # midpoint: the lead; whole period: the mean lead of the samples
    mean_shift_m: float  # mean distance current -> planned-for position (after the guard)
    weights: Array | None = None  # (S,) sample weights (whole period), None for one point per UE
    planner: str = "midpoint"
    guard_factor: float | None = None  # mean shrinkage applied (1 = raw forecast, 0 = reactive)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "n_ues": len(self.ue_ids),
            "lead_s": self.lead_s,
            "mean_shift_m": round(self.mean_shift_m, 2),
            "planner": self.planner,
        }
        if self.guard_factor is not None:
            out["guard_factor"] = round(self.guard_factor, 3)
        return out


def step_ratio(fleet: Fleet) -> int:
    """How many lambda samples make one predictor step; an :class:`InputError` if not a whole number."""
    r = fleet.prediction.step_s / fleet.sample_interval_s
    k = int(round(r))
    if k < 1 or abs(r - k) > 1e-6:
        raise InputError(
            f"prediction.step_s ({fleet.prediction.step_s:g}) must be a whole multiple of sample_interval_s ({fleet.sample_interval_s:g})"
        )
    return k


def sample_leads_s(fleet: Fleet) -> Array:
    """Seconds after the decision that the placement plans for: ``[T/2]``, or ``(j + 1/2) T / S``."""
    T = fleet.period_s
    if fleet.prediction.planner == "midpoint":
        return np.array([T / 2.0])
    S = fleet.prediction.samples_per_period
    return (np.arange(S) + 0.5) * T / S


@dataclass
class _Pending:
    """The last decision's forecast, kept to be scored once its period has happened."""

    ue_ids: tuple[str, ...]
    t_decide: float
    current_xy: Array  # (N, 2)
    times_s: Array  # (S,) absolute feed times of the samples
    displacement_m: Array  # (N, S, 2) bounded, not shrunk: the predictor's own record


class Forecaster:
    """The loop's predictor: streaming state, online guard, and the period's samples (module docstring).

    The guard's record does not depend on which periods the loop decided: at every period boundary the
    stream passes (boundaries are the first decision time plus whole periods), the forecast it would have
    made is kept and scored once that period is over. So a live run that skipped period 1 (a late takeoff)
    and a dry run that planned it keep the same record, and plan the same later periods.
    """

    def __init__(self, model: Predictor, fleet: Fleet, fence: Fence) -> None:
        self.model, self.fleet, self.fence = model, fleet, fence
        self.frame = fence.local
        self.k = step_ratio(fleet)
        self.step_s = fleet.prediction.step_s
        self.leads_s = sample_leads_s(fleet)
        model.ensure_horizon(max(1, int(math.ceil(float(self.leads_s.max()) / self.step_s))))
        self.history_steps = max(2, int(round(fleet.prediction.history_s / self.step_s)))
        self.stream = StreamingPredictor(model, history_steps=self.history_steps)
        self.guard = ForecastGuard() if fleet.prediction.guard else None
        self.rebuilds = 0  # times the window did not reach back to the last fed fix
        self._fed_t: float | None = None  # feed time of the last fix given to the stream
        self._anchor: float | None = None  # a period boundary (the first decision time)
        self._pending: list[_Pending] = []  # forecasts made at past boundaries, to be scored

    @staticmethod
    def window_s(fleet: Fleet) -> float:
        """How much the loop's collector must keep so the stream never misses a fix between decisions
        (the first decision may come up to 1.5 periods after the initial slot)."""
        return max(fleet.sample_window_s, 2.0 * fleet.period_s + fleet.prediction.step_s)

    # -- 1. streaming state ----------------------------------------------------------------
    def _on_clock(self, t_s: Array) -> NDArray[np.bool_]:
        """Samples on the predictor clock (every ``step_s``, anchored on the first fix ever fed)."""
        anchor = self._fed_t if self._fed_t is not None else float(t_s[0])
        steps = (t_s - anchor) / self.step_s
        return np.abs(steps - np.round(steps)) < 1e-6

    def _is_boundary(self, t: float) -> bool:
        if self._anchor is None:
            return False
        m = (t - self._anchor) / self.fleet.period_s
        return abs(m - round(m)) < 1e-6

    def observe(self, window: Window, t_decide: float | None = None) -> None:
        """Feed the fixes since the last call (rebuild from the window if it does not reach back), keeping the
        forecast of every period boundary passed before ``t_decide``."""
        if window.n_steps == 0:
            return
        if self._fed_t is not None and float(window.t_s[0]) > self._fed_t + self.step_s + 1e-6:
            self.stream = StreamingPredictor(self.model, history_steps=self.history_steps)
            self._fed_t, self.rebuilds = None, self.rebuilds + 1
        new = window.t_s > (self._fed_t if self._fed_t is not None else -math.inf)
        sel = np.flatnonzero(new & self._on_clock(window.t_s))
        if sel.size == 0:
            return
        x, y = self.frame.to_xy(window.lat[:, sel], window.lon[:, sel])
        ids = np.asarray(window.ue_ids, dtype=object)
        for j, col in enumerate(sel):  # one vectorised update per predictor step, not per UE
            ok = np.isfinite(x[:, j]) & np.isfinite(y[:, j])
            if ok.any():
                self.stream.update(list(ids[ok]), np.column_stack([x[ok, j], y[ok, j]]))
            t = self._fed_t = float(window.t_s[col])
            if t_decide is not None and t < t_decide - 1e-6 and self._is_boundary(t):
                upto = Window(window.ue_ids, window.t_s[: col + 1], window.lat[:, : col + 1], window.lon[:, : col + 1])
                self._pending.append(self._forecast(upto, t)[0])
        present = set(ids[window.present()].tolist())
        gone = [u for u in self.stream.ids() if u not in present]
        if gone:  # left the area (stale): its state would only pull a forecast from the past
            self.stream.forget(gone)

    def forecast_xy(self, ue_ids: tuple[str, ...], current_xy: Array, times_s: Array) -> Array:
        """Raw forecast displacements (N, S, 2) from ``current_xy`` at absolute ``times_s``."""
        out = np.zeros((len(ue_ids), times_s.size, 2))
        known = self.stream.known(ue_ids)
        if not known.any() or self._fed_t is None:
            return out
        ids = list(np.asarray(ue_ids, dtype=object)[known])
        ahead = self.stream.predict(ids)  # (n, H, 2) absolute, steps after the last fed fix
        last = self.stream.last_xy(ids)
        path = np.concatenate([last[:, None, :], ahead], axis=1)
        idx = np.clip(np.round((times_s - self._fed_t) / self.step_s).astype(int), 0, path.shape[1] - 1)
        out[known] = path[:, idx] - current_xy[known][:, None, :]
        return out

    def _forecast(self, window: Window, t: float) -> tuple[_Pending, Array]:
        """The bounded, unshrunk forecast at ``t`` from the stream's state, and the current lat/lon (N, 2)."""
        w = window.filled()
        cur_ll = np.column_stack([w.lat[:, -1], w.lon[:, -1]]) if w.n_ues and w.n_steps else np.zeros((0, 2))
        cur = self.frame.points_xy(cur_ll[:, 0], cur_ll[:, 1])
        times = t + self.leads_s
        raw = self.forecast_xy(w.ue_ids, cur, times)
        disp = bound_speed(raw, self.leads_s, self.fleet.prediction.max_ue_speed_m_s)
        return _Pending(w.ue_ids, t, cur, times, disp), cur_ll

    # -- 2. the guard's record -------------------------------------------------------------
    def _score(self, p: _Pending, window: Window) -> None:
        if self.guard is None or window.n_steps == 0:
            return
        col = np.clip(np.searchsorted(window.t_s, p.times_s - 1e-6), 0, window.n_steps - 1)
        hit = np.abs(window.t_s[col] - p.times_s) <= self.fleet.sample_interval_s / 2 + 1e-6
        rows = {u: i for i, u in enumerate(window.ue_ids)}
        r = np.array([rows.get(u, -1) for u in p.ue_ids], dtype=np.int64)
        lat = np.where(r[:, None] >= 0, window.lat[np.maximum(r, 0)][:, col], np.nan)
        lon = np.where(r[:, None] >= 0, window.lon[np.maximum(r, 0)][:, col], np.nan)
        x, y = self.frame.to_xy(lat, lon)
        actual = np.stack([x, y], axis=-1) - p.current_xy[:, None, :]
        self.guard.update(list(p.ue_ids), p.displacement_m, actual, np.isfinite(actual).all(-1) & hit[None, :])

    # -- 3. the period's samples -----------------------------------------------------------
    def decide(self, window: Window, t_decide: float) -> Prediction:
        """Everything one decision needs from prediction (module docstring, steps 1-3)."""
        if self._anchor is None:
            self._anchor = t_decide
        self.observe(window, t_decide)
        done = [p for p in self._pending if p.times_s[-1] <= t_decide + 1e-6]
        for p in done:
            self._score(p, window)
        pend, cur_ll = self._forecast(window, t_decide)
        self._pending = [p for p in self._pending if p not in done] + [pend]
        factor = self.guard.weights(list(pend.ue_ids), self.leads_s.size) if self.guard is not None else None
        shrunk = pend.displacement_m if factor is None else pend.displacement_m * factor[..., None]
        pos = pend.current_xy[:, None, :] + shrunk
        ll = self.frame.points_latlon(pos.reshape(-1, 2)).reshape(pos.shape)
        if ll.size:
            out = ~np.asarray(self.fence.contains(ll[..., 0], ll[..., 1]), dtype=bool)
            inside_now = np.asarray(self.fence.contains(cur_ll[:, 0], cur_ll[:, 1]), dtype=bool).reshape(-1)
            back = out & inside_now[:, None]  # forecast leaves the fence: plan where the UE is
            ll[back] = np.broadcast_to(cur_ll[:, None, :], ll.shape)[back]
            shrunk[back] = 0.0
        shift = float(np.hypot(shrunk[..., 0], shrunk[..., 1]).mean()) if shrunk.size else 0.0
        whole = self.fleet.prediction.planner == "whole_period"
        return Prediction(
            ue_ids=pend.ue_ids,
            current_latlon=cur_ll,
            predicted_latlon=ll if whole else ll[:, 0],
            lead_s=float(self.leads_s.mean()),
            mean_shift_m=shift,
            weights=np.full(self.leads_s.size, 1.0 / self.leads_s.size) if whole else None,
            planner=self.fleet.prediction.planner,
            guard_factor=float(factor.mean()) if factor is not None and factor.size else None,
        )
