"""ForecastGuard: least-squares shrinkage toward "last position", per UE and per lead, never worse than it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.predict.guard import ForecastGuard, bound_speed


def test_factor_by_hand() -> None:
    g = ForecastGuard(prior_strength=0.0)
    d = np.array([[[10.0, 0.0], [20.0, 0.0]], [[0.0, 4.0], [0.0, 8.0]], [[3.0, 0.0], [6.0, 0.0]]])
    a = np.array([[[5.0, 0.0], [10.0, 0.0]], [[0.0, 4.0], [0.0, 8.0]], [[-3.0, 0.0], [-6.0, 0.0]]])
    g.update(["half", "exact", "backwards"], d, a)
    f = g.weights(["half", "exact", "backwards"], 2)
    assert np.allclose(f, [[0.5, 0.5], [1.0, 1.0], [0.0, 0.0]])  # <d,a>/<d,d>: 50/100, 1, negative -> 0
    # pooled over the three UEs, per lead: (50 + 16 - 9) / (100 + 16 + 9) = 0.456 at lead 0
    assert np.allclose(g.pooled(2), [57 / 125, 4 * 57 / (4 * 125)])
    assert np.allclose(g.weights(["new"], 2), g.pooled(2))  # a UE never seen borrows the fleet's record
    assert np.allclose(ForecastGuard(initial=0.25).weights(["x"], 3), 0.25)  # before any record


def test_forgetting_and_prior() -> None:
    g = ForecastGuard(forgetting=0.5, prior_strength=0.0)
    one = np.array([[[10.0, 0.0]]])
    g.update(["u"], one, np.array([[[10.0, 0.0]]]))  # right once (num 100, den 100)
    g.update(["u"], one, np.array([[[-10.0, 0.0]]]))  # then wrong: num 0.5*100 - 100, den 0.5*100 + 100
    assert np.isclose(g.weights(["u"], 1)[0, 0], 0.0)
    g.update(["u"], one, np.array([[[10.0, 0.0]]]))  # num 0.5*(-50) + 100 = 75, den 0.5*150 + 100 = 175
    assert np.isclose(g.weights(["u"], 1)[0, 0], 75 / 175)
    # a prior of strength 1 pulls a UE with one record halfway to the pooled factor
    h = ForecastGuard(prior_strength=1.0)
    h.update(["a", "b"], np.array([[[10.0, 0.0]], [[10.0, 0.0]]]), np.array([[[10.0, 0.0]], [[0.0, 0.0]]]))
    assert np.allclose(h.pooled(1), 0.5) and np.allclose(h.weights(["a", "b"], 1)[:, 0], [0.75, 0.25])


def test_invalid_samples_are_not_scored_and_shapes_checked() -> None:
    g = ForecastGuard(prior_strength=0.0)
    d = np.ones((1, 2, 2))
    a = np.array([[[1.0, 1.0], [np.nan, np.nan]]])
    g.update(["u"], d, a, valid=np.array([[True, True]]))
    assert np.allclose(g.weights(["u"], 2)[0], [1.0, 1.0])  # lead 1 unknown: the initial factor
    with pytest.raises(ValueError):
        g.update(["u", "v"], d, a)
    g.forget(["u"])
    assert np.allclose(g.weights(["u"], 2), g.pooled(2))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5), st.sampled_from([0.0, 0.5, 0.9]))
def test_shrunk_forecasts_are_never_farther_than_last_position(seed: int, periods: int, forgetting: float) -> None:
    """On the (forgotten-weighted) record it was fitted to, alpha * d is no farther from what happened than 0."""
    rng = np.random.default_rng(seed)
    g = ForecastGuard(forgetting=forgetting, prior_strength=0.0)
    n, S = 7, 3
    err_shrunk, err_last = np.zeros((n, S)), np.zeros((n, S))
    history = []
    for _ in range(periods):
        d = rng.normal(0, 50, (n, S, 2))
        a = rng.normal(0, 50, (n, S, 2)) + rng.uniform(-1, 2) * d
        g.update([f"u{i}" for i in range(n)], d, a)
        history.append((d, a))
    alpha = g.weights([f"u{i}" for i in range(n)], S)
    for k, (d, a) in enumerate(reversed(history)):
        w = forgetting**k
        err_shrunk += w * ((alpha[..., None] * d - a) ** 2).sum(-1)
        err_last += w * (a**2).sum(-1)
    assert np.all(err_shrunk <= err_last + 1e-6)


def test_speed_bound() -> None:
    d = np.array([[[300.0, 400.0], [30.0, 40.0]]])  # 500 m and 50 m
    out = bound_speed(d, np.array([10.0, 10.0]), 20.0)  # at most 200 m in 10 s
    assert np.allclose(out, [[[120.0, 160.0], [30.0, 40.0]]])
