"""The live loop's Forecaster: streaming state equals the batch form, the guard falls back to reactive."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs.config import Fleet, parse_fleet
from gcs.data.synthetic import generate
from gcs.feed.base import Window
from gcs.fly.predict import Forecaster, sample_leads_s
from gcs.predict.baselines import ConstantVelocity, LastPosition
from gcs.predict.esn import EchoStateNetwork
from gcs.predict.protocol import Predictor

ROOT = Path(__file__).resolve().parents[2]
BASE = yaml.safe_load((ROOT / "fleet_configs" / "sim-3.yaml").read_text())


def _fleet(period_s: float = 60.0, window_s: float = 900.0, **prediction: Any) -> Fleet:
    d = copy.deepcopy(BASE)
    d["period_s"], d["sample_window_s"] = period_s, window_s
    base = {k: v for k, v in d.get("prediction", {}).items() if k != "blend"}  # one predictor unless asked
    d["prediction"] = {**base, "history_s": 300.0, **prediction}
    return parse_fleet(d, "test")


def _grid(n: int, duration_s: float, seed: int = 0) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    tr = generate(n, duration_s, 3.0, 39.9845, 116.3160, seed=seed, area_m=1200.0)
    ue = np.asarray(tr.ue_id).astype(str)
    ids = tuple(sorted(set(ue.tolist())))
    t = np.unique(np.asarray(tr.t_s, dtype=float))
    lat = np.full((len(ids), t.size), np.nan)
    lon = np.full((len(ids), t.size), np.nan)
    r, c = np.searchsorted(np.array(ids), ue), np.searchsorted(t, tr.t_s)
    lat[r, c], lon[r, c] = tr.lat_deg, tr.lon_deg
    return ids, t, lat, lon


def _window(grid: tuple[Any, ...], upto: int, window_s: float) -> Window:
    ids, t, lat, lon = grid
    lo = max(0, upto - int(window_s / 3.0))
    return Window(ids, t[lo : upto + 1], lat[:, lo : upto + 1], lon[:, lo : upto + 1])


def _trained_esn() -> EchoStateNetwork:
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(0, 0.3, (40, 140, 2)) + rng.normal(0, 1.5, (40, 1, 2)), axis=1)
    path -= path[:, 99:100]
    return EchoStateNetwork(n_reservoir=30, dtype="float64").fit(path[:, :100], path[:, 100:])


@pytest.mark.parametrize("model", [ConstantVelocity(window_steps=10), _trained_esn()], ids=["cv", "esn"])
def test_streaming_forecast_equals_the_batch_form(model: Predictor) -> None:
    """Fed period by period, the carried state predicts what the batch predictor predicts on all the fixes."""
    fleet = _fleet(guard=False, clip_to_seen=False)  # the raw forecasts, unbounded by the seen area
    grid = _grid(12, 700.0)
    ids, t, lat, lon = grid
    fc = Forecaster(model, fleet, fleet.geofence.fence())
    frame = fc.frame
    x, y = frame.to_xy(lat, lon)
    xy = np.stack([x, y], axis=-1)  # (n, steps, 2)
    for upto in (100, 120, 140, 160, 180):  # decisions every 60 s = 20 samples
        pred = fc.decide(_window(grid, upto, fleet.sample_window_s), float(t[upto]))
        hist = xy[:, : upto + 1]
        if hasattr(model, "history_steps_"):  # the ESN consumes the whole history from the first fix
            X = hist
        else:  # a baseline's ring buffer holds the last history_s, padded with the first fix
            need = fc.history_steps
            X = np.concatenate([np.repeat(hist[:, :1], max(0, need - hist.shape[1]), axis=1), hist], axis=1)[:, -need:]
        batch = model.predict(X - X[:, -1:]) + X[:, -1:]  # (n, H, 2) absolute
        steps = np.round(sample_leads_s(fleet) / 3.0).astype(int)  # the decision is on the predictor clock
        want = frame.points_latlon(batch[:, steps - 1].reshape(-1, 2)).reshape(len(ids), -1, 2)
        assert pred.predicted_latlon.shape == (len(ids), 10, 2)
        assert np.allclose(pred.predicted_latlon, want, atol=1e-9, rtol=0)
    assert fc.rebuilds == 0


def test_a_window_shorter_than_the_period_rebuilds_from_the_window() -> None:
    fleet = _fleet(period_s=60.0, window_s=30.0, guard=False, planner="midpoint")
    grid = _grid(5, 400.0)
    fc = Forecaster(ConstantVelocity(window_steps=5), fleet, fleet.geofence.fence())
    for upto in (40, 60, 80):
        pred = fc.decide(_window(grid, upto, fleet.sample_window_s), float(grid[1][upto]))
        assert pred.predicted_latlon.shape == (5, 2) and pred.weights is None
    assert fc.rebuilds == 2


def _shuttles_and_straights(fc: Forecaster) -> tuple[tuple[str, ...], Any]:
    """Three UEs shuttling back and forth on 20-sample legs and three on straight lines (2 m a step), decided
    every 60 s (20 samples) for 600 s: the UE ids and the last decision's Prediction."""
    steps = 200
    k = np.arange(steps)
    phase = np.where((k // 20) % 2 == 0, k % 20, 20 - k % 20).astype(float)  # back and forth, 20-sample legs
    shuttle = np.stack([4.0 * phase, np.zeros(steps)], axis=-1)
    straight = np.stack([2.0 * k, np.zeros(steps)], axis=-1)
    xy = np.stack([shuttle + [i * 50.0, 0.0] for i in range(3)] + [straight + [0.0, 100.0 + 50 * i] for i in range(3)])
    lat, lon = fc.frame.to_latlon(xy[..., 0], xy[..., 1])
    ids = tuple(f"u{i}" for i in range(6))
    t = 1_700_000_000.0 + 3.0 * k
    for upto in range(19, steps, 20):
        pred = fc.decide(Window(ids, t[: upto + 1], lat[:, : upto + 1], lon[:, : upto + 1]), float(t[upto]))
    return ids, pred


def test_the_guard_falls_back_to_reactive_where_forecasts_lose() -> None:
    """UEs that reverse every period: constant velocity is always wrong, the guard learns to plan on the
    current positions (factor 0); UEs on straight lines keep their forecast (factor 1)."""
    fleet = _fleet(period_s=60.0)
    fc = Forecaster(ConstantVelocity(window_steps=5), fleet, fleet.geofence.fence())
    ids, pred = _shuttles_and_straights(fc)
    n = len(ids)
    assert fc.guard is not None
    factor = fc.guard.weights(list(ids), 10)
    # the shuttles turn one step after each decision: only the first lead (3 s) is right for them. A straight
    # UE's own factor is 1 over 9 scored periods forgotten at 0.7 (weight (1 - 0.7**9) / 0.3 = 3.2) against
    # a fleet prior of weight 1 in [0, 1]: at least 3.2 / 4.2.
    own = (1 - 0.7**9) / 0.3
    assert np.all(factor[:3, 1:] < 0.05) and np.all(factor[3:] >= own / (own + 1) - 1e-9)
    planned = fc.frame.points_xy(pred.predicted_latlon[..., 0].ravel(), pred.predicted_latlon[..., 1].ravel())
    now = fc.frame.points_xy(pred.current_latlon[:, 0], pred.current_latlon[:, 1])
    moved = np.hypot(*(planned.reshape(n, 10, 2) - now[:, None, :]).transpose(2, 0, 1))
    assert moved[:3, 1:].max() < 0.05 * 4.0 * 20  # planned (almost) where the shuttles are
    # the straight ones keep at least that share of the 57 s ahead (19 steps of 2 m) forecast
    assert np.all(moved[3:, -1] >= own / (own + 1) * 2.0 * 19 - 1e-6) and np.all(moved[3:, -1] <= 2.0 * 19 + 1e-6)


def test_blend_moves_the_weight_to_the_predictor_that_is_right() -> None:
    """``prediction.blend``: "last" blended with constant velocity. On straight lines cv is right and "last" is
    not, so the weight moves to cv and the plan is cv's forecast; on shuttles neither is right beyond the
    first lead and the plan stays where the UEs are (both weights 0)."""
    fleet = _fleet(period_s=60.0, blend=["cv"])
    fc = Forecaster(LastPosition(), fleet, fleet.geofence.fence(), blend=[ConstantVelocity(window_steps=5)])
    ids, pred = _shuttles_and_straights(fc)
    n = len(ids)
    assert fc.guard is not None
    w = fc.guard.weights(list(ids), 10)  # (UEs, leads, [last, cv])
    assert w.shape == (n, 10, 2)
    # a straight UE's own record (cv exactly right: weight 1 on cv) over 9 periods forgotten at 0.7 (weight 3.2)
    # against a fleet prior of weight 1 whose cv weight is in [0, 1] (as in the shrinkage test above)
    own = (1 - 0.7**9) / 0.3
    assert np.all(w[3:, :, 1] >= own / (own + 1) - 1e-9) and np.all(w[:3, 1:].sum(-1) < 0.05)
    planned = fc.frame.points_xy(pred.predicted_latlon[..., 0].ravel(), pred.predicted_latlon[..., 1].ravel())
    now = fc.frame.points_xy(pred.current_latlon[:, 0], pred.current_latlon[:, 1])
    moved = planned.reshape(n, 10, 2) - now[:, None, :]
    cv_ahead = 2.0 * np.round(sample_leads_s(fleet) / 3.0)  # cv straight on: 2 m per step of lead
    assert np.all(moved[3:, :, 0] >= own / (own + 1) * cv_ahead - 1e-6) and np.all(moved[3:, :, 0] <= cv_ahead + 1e-6)
    assert np.abs(moved[3:, :, 1]).max() < 1e-6
    assert np.hypot(moved[:3, 1:, 0], moved[:3, 1:, 1]).max() < 0.05 * 4.0 * 20
    assert pred.summary()["blend_weights"][1] > 0.35  # the logged mean weight of cv (on half the UEs)


def test_blend_needs_the_guard() -> None:
    with pytest.raises(Exception, match="blend: needs guard"):
        _fleet(guard=False, blend=["cv"])


def test_forecasts_stay_in_the_area_the_crowd_fills_unless_it_moves_on() -> None:
    """prediction.clip_to_seen: a walker heading for the edge of where anyone has been (a UE standing at
    x = 500 m) is forecast to stop there; when the whole crowd moves east, its box moves with it and the
    front's forecast goes on (constant velocity, 2 m per 3 s step, leads up to 57 s = 38 m)."""
    fleet = _fleet(period_s=60.0, guard=False)  # history_s 300
    k = np.arange(200)
    walker = np.stack([2.0 * k, np.zeros(200)], axis=-1)  # x = 398 m at the last step, heading east
    bounded = np.stack([walker, np.broadcast_to([420.0, 30.0], (200, 2))])
    moving = np.stack([walker, walker + [-50.0, 30.0]])  # both east: the walker is the crowd's front
    t = 1_700_000_000.0 + 3.0 * k
    ahead = {}
    for name, xy in (("bounded", bounded), ("moving", moving)):
        fc = Forecaster(ConstantVelocity(window_steps=5), fleet, fleet.geofence.fence())
        lat, lon = fc.frame.to_latlon(xy[..., 0], xy[..., 1])
        pred = fc.decide(Window(("w", "o"), t, lat, lon), float(t[-1]))
        planned = fc.frame.points_xy(pred.predicted_latlon[0, :, 0], pred.predicted_latlon[0, :, 1])
        ahead[name] = planned[:, 0] - 398.0
    want = 2.0 * np.round(sample_leads_s(fleet) / 3.0)  # cv's own forecast: 2 m per step of lead
    assert np.allclose(ahead["moving"], want, atol=1e-6)
    assert np.allclose(ahead["bounded"], np.minimum(want, 420.0 - 398.0), atol=1e-6)
