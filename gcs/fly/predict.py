"""From the fixes the loop collects to the UE positions the placement plans for (no I/O, no clock).

:class:`Forecaster` is what the controller holds. Each period it

1. feeds the samples taken since the last decision (all of them: the log's drain) to a streaming
   predictor, on the predictor's clock (``prediction.step_s``, a whole multiple of lambda): the state
   (ESN reservoir and encoder, or a baseline's ring buffer) is carried from fix to fix, never re-run over
   the whole window. Samples that do not continue the last fix fed rebuild the state from them;
2. scores the forecasts of past period boundaries against what the UEs really did, in a
   :class:`gcs.predict.guard.ForecastGuard` (``prediction.guard``);
3. forecasts each UE at the sample times of the coming period, bounds the forecast (no UE faster than
   ``prediction.max_ue_speed_m_s``; with ``prediction.clip_to_seen`` none beyond the box the crowd's fixes
   filled over the last ``history_s``; a sample that would leave the geofence stays at the current
   position), and shrinks it toward the current position by the guard's factors, down to reactive.

With ``prediction.blend`` (other predictors, e.g. ``[cv]``) every predictor streams the same fixes, and
the guard fits per UE and lead the non-negative blend of all their forecasts (weights summing to at most
1) that best matched what happened: it can follow whichever predictor has the better record there, mix
them, or fall back to reactive.

What the placement gets (``prediction.planner``):

* ``whole_period`` (default): each UE's forecast trajectory at ``samples_per_period`` equally weighted
  times ``(j + 1/2) T / S`` after the decision: the UAV-BSs serve through the whole period, and the
  planner counts the users served at once at every sample (:func:`gcs.plan.plan_period`);
* ``midpoint``: the paper's one point per UE at ``T / 2``, for the reproduction.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import Fleet
from ..errors import InputError
from ..feed.base import Window
from ..fence import Fence
from ..predict.guard import ForecastGuard, blend, bound_box, bound_speed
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
    guard_factor: float | None = None  # mean total weight applied (1 = raw forecasts, 0 = reactive)
    blend_weights: tuple[float, ...] | None = None  # mean weight of each predictor (model, then blend)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "n_ues": len(self.ue_ids),
            "lead_s": self.lead_s,
            "mean_shift_m": round(self.mean_shift_m, 2),
            "planner": self.planner,
        }
        if self.guard_factor is not None:
            out["guard_factor"] = round(self.guard_factor, 3)
        if self.blend_weights is not None and len(self.blend_weights) > 1:
            out["blend_weights"] = [round(v, 3) for v in self.blend_weights]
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
    """A forecast made at a period boundary, collecting what really happened as the fixes stream by."""

    ue_ids: tuple[str, ...]
    t_decide: float
    current_xy: Array  # (N, 2)
    times_s: Array  # (S,) absolute feed times of the samples
    displacement_m: Array  # (N, S, K, 2) bounded, not shrunk: the K predictors' own record
    actual_xy: Array  # (N, S, 2) NaN until the sample at that time has been seen


class Forecaster:
    """The loop's predictor: streaming state, online guard, and the period's samples (module docstring).

    The controller gives it every sample once (``observe`` at the initial slot, then ``decide`` at each
    decision, with the samples since the previous call). The guard's record does not depend on which
    periods the loop decided: at every period boundary the stream passes (``anchor_s`` plus whole
    periods), the forecast it would have made is kept and scored once that period has streamed by. So a
    live run that skipped period 1 (a late takeoff) and a dry run that planned it keep the same record and
    plan the same later periods, and a warm-up before the initial slot already scores the predictor.
    """

    def __init__(self, model: Predictor, fleet: Fleet, fence: Fence, blend: Sequence[Predictor] = ()) -> None:
        self.models: tuple[Predictor, ...] = (model, *blend)
        self.fleet, self.fence = fleet, fence
        self.frame = fence.local
        self.k = step_ratio(fleet)
        self.step_s = fleet.prediction.step_s
        self.leads_s = sample_leads_s(fleet)
        for m in self.models:
            m.ensure_horizon(max(1, int(math.ceil(float(self.leads_s.max()) / self.step_s))))
        self.history_steps = max(2, int(round(fleet.prediction.history_s / self.step_s)))
        self.streams = self._new_streams()
        self.guard = ForecastGuard() if fleet.prediction.guard else None
        self.rebuilds = 0  # times the samples given did not continue the ones fed before
        self._fed_t: float | None = None  # feed time of the last fix given to the stream
        self._seen_t = -math.inf  # feed time of the last sample seen
        self._anchor: float | None = None  # a period boundary
        self._pending: list[_Pending] = []  # forecasts made at boundaries, collecting their outcome
        self._seen: deque[tuple[float, float, float, float, float]] = deque()  # per sample: t, x/y min/max

    # -- 1. streaming state ----------------------------------------------------------------
    def _on_clock(self, t: float) -> bool:
        """On the predictor clock: every ``step_s`` after the first fix fed."""
        if self._fed_t is None:
            return True
        m = (t - self._fed_t) / self.step_s
        return abs(m - round(m)) < 1e-6

    def _is_boundary(self, t: float) -> bool:
        if self._anchor is None:
            return False
        m = (t - self._anchor) / self.fleet.period_s
        return abs(m - round(m)) < 1e-6

    def observe(self, window: Window, anchor_s: float | None = None, t_decide: float | None = None) -> None:
        """Take the samples of ``window`` not seen yet: feed them to the stream on its clock (rebuilding it
        if they do not continue the last fix fed), fill in the outcome of pending forecasts, score those
        whose period is over, and keep the forecast of every period boundary (``anchor_s`` + k T) passed
        before ``t_decide``."""
        if anchor_s is not None and self._anchor is None:
            self._anchor = float(anchor_s)
        new = np.flatnonzero(window.t_s > self._seen_t + 1e-9)
        if new.size == 0:
            return
        if self._fed_t is not None and float(window.t_s[new[0]]) > self._fed_t + self.step_s + 1e-6:
            self.streams = self._new_streams()
            self._fed_t, self.rebuilds = None, self.rebuilds + 1
        x, y = self.frame.to_xy(window.lat[:, new], window.lon[:, new])
        ids = np.asarray(window.ue_ids, dtype=object)
        fixed = np.isfinite(x) & np.isfinite(y)
        box = np.stack(  # the area the crowd fills, per sample (all at once): x min, x max, y min, y max
            [np.where(fixed, x, np.inf).min(0), np.where(fixed, x, -np.inf).max(0)]
            + [np.where(fixed, y, np.inf).min(0), np.where(fixed, y, -np.inf).max(0)],
            axis=1,
        )
        for j, col in enumerate(new):  # one vectorised step per sample, not per UE
            t = float(window.t_s[col])
            ok = fixed[:, j]
            if self._on_clock(t):
                if ok.any():
                    for stream in self.streams:
                        stream.update(list(ids[ok]), np.column_stack([x[ok, j], y[ok, j]]))
                self._fed_t = t
            self._outcome(window.ue_ids, np.column_stack([x[:, j], y[:, j]]), t)
            if ok.any():
                self._seen.append((t, *box[j].tolist()))
            if self._is_boundary(t) and (t_decide is None or t < t_decide - 1e-6):
                upto = Window(window.ue_ids, window.t_s[: col + 1], window.lat[:, : col + 1], window.lon[:, : col + 1])
                self._pending.append(self._forecast(upto, t)[0])
        self._seen_t = float(window.t_s[new[-1]])
        present = set(ids[window.present()].tolist())
        gone = [u for u in self.streams[0].ids() if u not in present]
        if gone:  # left the area (stale): its state would only pull a forecast from the past
            for stream in self.streams:
                stream.forget(gone)

    def _new_streams(self) -> tuple[StreamingPredictor, ...]:
        return tuple(StreamingPredictor(m, history_steps=self.history_steps) for m in self.models)

    def forecast_xy(self, ue_ids: tuple[str, ...], current_xy: Array, times_s: Array) -> Array:
        """Raw forecast displacements (N, S, K, 2) of the K predictors from ``current_xy`` at absolute ``times_s``."""
        out = np.zeros((len(ue_ids), times_s.size, len(self.streams), 2))
        if self._fed_t is None:
            return out
        steps = np.round((times_s - self._fed_t) / self.step_s).astype(int)
        for k, stream in enumerate(self.streams):  # K predictors, each vectorised over UEs
            known = stream.known(ue_ids)
            if not known.any():
                continue
            ids = list(np.asarray(ue_ids, dtype=object)[known])
            ahead = stream.predict(ids)  # (n, H, 2) absolute, steps after the last fed fix
            path = np.concatenate([stream.last_xy(ids)[:, None, :], ahead], axis=1)
            idx = np.clip(steps, 0, path.shape[1] - 1)
            out[known, :, k] = path[:, idx] - current_xy[known][:, None, :]
        return out

    def _forecast(self, window: Window, t: float) -> tuple[_Pending, Array]:
        """The bounded, unshrunk forecast at ``t`` from the stream's state, and the current lat/lon (N, 2)."""
        w = window.filled()
        cur_ll = np.column_stack([w.lat[:, -1], w.lon[:, -1]]) if w.n_ues and w.n_steps else np.zeros((0, 2))
        cur = self.frame.points_xy(cur_ll[:, 0], cur_ll[:, 1])
        times = t + self.leads_s
        raw = self.forecast_xy(w.ue_ids, cur, times)
        disp = bound_speed(raw, self.leads_s[:, None], self.fleet.prediction.max_ue_speed_m_s)
        box = self.seen_box(t) if self.fleet.prediction.clip_to_seen else None
        if box is not None:
            disp = bound_box(disp, cur, box[0], box[1], self.leads_s, box[2])
        return _Pending(w.ue_ids, t, cur, times, disp, np.full((*disp.shape[:2], 2), np.nan)), cur_ll

    def seen_box(self, t: float) -> tuple[Array, Array, Array] | None:
        """The box every fix seen in the last ``history_s`` before ``t`` fell in, in local metres, as (lo, hi)
        corners, and the rates (m/s, >= 0) at which its four sides (lo x, lo y, hi x, hi y) moved out over
        the last half of it; None until half a history has been seen. Why: in a bounded crowd (a venue, a
        campus, random-waypoint walkers) people stop and turn before the edge of where anyone has been,
        which a straight extrapolation does not know; a crowd on the move (everyone heading for the
        station) pushes its box along, and the box's growth lets its front go on."""
        H = self.fleet.prediction.history_s
        while self._seen and self._seen[0][0] < t - H - 1e-6:
            self._seen.popleft()
        if not self._seen or self._seen[0][0] > t - H / 2:
            return None
        e = np.array(self._seen)
        old = e[e[:, 0] <= t - H / 2]
        now = np.array([e[:, 1].min(), e[:, 3].min(), e[:, 2].max(), e[:, 4].max()])
        then = np.array([old[:, 1].min(), old[:, 3].min(), old[:, 2].max(), old[:, 4].max()])
        growth = np.maximum(np.array([-1.0, -1.0, 1.0, 1.0]) * (now - then), 0.0) / (H / 2)
        return now[:2], now[2:], growth

    # -- 2. the guard's record -------------------------------------------------------------
    def _outcome(self, ue_ids: tuple[str, ...], xy: Array, t: float) -> None:
        """Record the sample at ``t`` (positions ``xy`` of ``ue_ids``) in the pending forecasts it answers."""
        half = self.fleet.sample_interval_s / 2 + 1e-6
        done = []
        for p in self._pending:  # a few boundaries at most, not UEs
            hit = np.flatnonzero(np.abs(p.times_s - t) <= half)
            if hit.size:
                rows = {u: i for i, u in enumerate(ue_ids)}
                r = np.array([rows.get(u, -1) for u in p.ue_ids], dtype=np.int64)
                got = np.where((r >= 0)[:, None], xy[np.maximum(r, 0)], np.nan)
                for s in hit:
                    fill = np.isnan(p.actual_xy[:, s, 0])
                    p.actual_xy[fill, s] = got[fill]
            if t >= p.times_s[-1] - 1e-9:
                done.append(p)
        for p in done:
            self._pending.remove(p)
            if self.guard is not None:
                actual = p.actual_xy - p.current_xy[:, None, :]
                known = np.asarray(np.isfinite(actual).all(axis=-1), dtype=bool)
                self.guard.update(list(p.ue_ids), p.displacement_m, actual, known)

    # -- 3. the period's samples -----------------------------------------------------------
    def decide(self, window: Window, t_decide: float) -> Prediction:
        """Everything one decision needs from prediction (module docstring, steps 1-3). ``window`` holds the
        samples since the previous call (more is fine: samples already seen are skipped)."""
        self.observe(window, anchor_s=t_decide, t_decide=t_decide)
        pend, cur_ll = self._forecast(window, t_decide)
        self._pending.append(pend)
        factor = self.guard.weights(list(pend.ue_ids), self.leads_s.size) if self.guard is not None else None
        shrunk = pend.displacement_m[:, :, 0].copy() if factor is None else blend(factor, pend.displacement_m)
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
            guard_factor=float(factor.sum(-1).mean()) if factor is not None and factor.size else None,
            blend_weights=tuple(float(v) for v in factor.mean((0, 1))) if factor is not None and factor.size else None,
        )
