"""ForecastGuard: least-squares shrinkage toward "last position" (and blending of several predictors), per UE and
per lead, never worse than "last position" nor than any one predictor on its record."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from gcs.predict.guard import ForecastGuard, blend, bound_box, bound_speed, simplex_least_squares


def test_factor_by_hand() -> None:
    g = ForecastGuard(prior_strength=0.0)
    d = np.array([[[10.0, 0.0], [20.0, 0.0]], [[0.0, 4.0], [0.0, 8.0]], [[3.0, 0.0], [6.0, 0.0]]])
    a = np.array([[[5.0, 0.0], [10.0, 0.0]], [[0.0, 4.0], [0.0, 8.0]], [[-3.0, 0.0], [-6.0, 0.0]]])
    g.update(["half", "exact", "backwards"], d, a)
    f = g.weights(["half", "exact", "backwards"], 2)[..., 0]
    assert np.allclose(f, [[0.5, 0.5], [1.0, 1.0], [0.0, 0.0]])  # <d,a>/<d,d>: 50/100, 1, negative -> 0
    # pooled over the three UEs, per lead: (50 + 16 - 9) / (100 + 16 + 9) = 0.456 at lead 0
    assert np.allclose(g.pooled(2)[:, 0], [57 / 125, 4 * 57 / (4 * 125)])
    assert np.allclose(g.weights(["new"], 2), g.pooled(2))  # a UE never seen borrows the fleet's record
    assert np.allclose(ForecastGuard(initial=0.25).weights(["x"], 3), 0.25)  # before any record


def test_forgetting_and_prior() -> None:
    g = ForecastGuard(forgetting=0.5, prior_strength=0.0)
    one = np.array([[[10.0, 0.0]]])
    g.update(["u"], one, np.array([[[10.0, 0.0]]]))  # right once (num 100, den 100)
    g.update(["u"], one, np.array([[[-10.0, 0.0]]]))  # then wrong: num 0.5*100 - 100, den 0.5*100 + 100
    assert np.isclose(g.weights(["u"], 1)[0, 0, 0], 0.0)
    g.update(["u"], one, np.array([[[10.0, 0.0]]]))  # num 0.5*(-50) + 100 = 75, den 0.5*150 + 100 = 175
    assert np.isclose(g.weights(["u"], 1)[0, 0, 0], 75 / 175)
    # a prior of strength 1 pulls a UE with one record halfway to the pooled factor
    h = ForecastGuard(prior_strength=1.0)
    h.update(["a", "b"], np.array([[[10.0, 0.0]], [[10.0, 0.0]]]), np.array([[[10.0, 0.0]], [[0.0, 0.0]]]))
    assert np.allclose(h.pooled(1), 0.5) and np.allclose(h.weights(["a", "b"], 1)[:, 0, 0], [0.75, 0.25])


def test_invalid_samples_are_not_scored_and_shapes_checked() -> None:
    g = ForecastGuard(prior_strength=0.0)
    d = np.ones((1, 2, 2))
    a = np.array([[[1.0, 1.0], [np.nan, np.nan]]])
    g.update(["u"], d, a, valid=np.array([[True, True]]))
    assert np.allclose(g.weights(["u"], 2)[0, :, 0], [1.0, 1.0])  # lead 1 unknown: the initial factor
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
        err_shrunk += w * ((blend(alpha, d) - a) ** 2).sum(-1)
        err_last += w * (a**2).sum(-1)
    assert np.all(err_shrunk <= err_last + 1e-6)


def test_speed_bound() -> None:
    d = np.array([[[300.0, 400.0], [30.0, 40.0]]])  # 500 m and 50 m
    out = bound_speed(d, np.array([10.0, 10.0]), 20.0)  # at most 200 m in 10 s
    assert np.allclose(out, [[[120.0, 160.0], [30.0, 40.0]]])


def test_blend_by_hand() -> None:
    """Two predictors: one right, one wrong -> all weight on the right one; both half right -> shared."""
    g = ForecastGuard(prior_strength=0.0)
    east, north = np.array([10.0, 0.0]), np.array([0.0, 10.0])
    d = np.array([[[east, north]], [[east, north]]])  # (2 UEs, 1 lead, K=2, 2)
    a = np.array([[north], [(east + north) / 2]])  # UE 0 went north; UE 1 half-way between the two
    g.update(["u", "v"], d, a)
    w = g.weights(["u", "v"], 1)[:, 0]
    assert np.allclose(w, [[0.0, 1.0], [0.5, 0.5]])
    assert np.allclose(blend(w[:, None], d), a)
    # pooled over both: minimise |10 a1 - 0|^2 + |10 a2 - 10|^2 + |10 a1 - 5|^2 + |10 a2 - 5|^2 -> a = (0.25, 0.75)
    assert np.allclose(g.pooled(1), [[0.25, 0.75]])
    assert np.allclose(ForecastGuard().update(["x"], d[:1], a[:1]).weights(["new"], 1), [[[0.0, 1.0]]])
    fresh = ForecastGuard(initial=0.5)
    fresh.update(["x"], d[:1] * 0.0, a[:1])  # a record of zero forecasts says nothing: the start factors
    assert np.allclose(fresh.weights(["y"], 1), [[[0.5, 0.0]]])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_simplex_least_squares_matches_a_generic_solver(seed: int, K: int) -> None:
    """The enumerated optimum equals scipy's SLSQP on the same constrained problem (an independent solver)."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(6, K))
    y = X @ rng.uniform(-1.0, 1.5, K) + rng.normal(0, 2.0, 6)
    G, b = X.T @ X, X.T @ y
    ours = simplex_least_squares(G[None], b[None])[0]

    def f(z: np.ndarray) -> float:
        return float(z @ G @ z - 2 * z @ b)

    ref = minimize(
        f,
        np.full(K, 0.1),
        method="SLSQP",
        bounds=[(0, None)] * K,
        constraints=[{"type": "ineq", "fun": lambda z: 1 - z.sum()}],
    )
    assert ours.min() >= 0 and ours.sum() <= 1 + 1e-9
    assert f(ours) <= ref.fun + 1e-6 * max(1.0, abs(ref.fun))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 4))
def test_blend_is_never_farther_than_last_position_or_any_one_predictor(seed: int, periods: int) -> None:
    rng = np.random.default_rng(seed)
    g = ForecastGuard(forgetting=0.8, prior_strength=0.0)
    n, S, K = 5, 3, 2
    ids = [f"u{i}" for i in range(n)]
    history = []
    for _ in range(periods):
        d = rng.normal(0, 50, (n, S, K, 2))
        a = rng.normal(0, 30, (n, S, 2)) + rng.uniform(-0.5, 1.5) * d[:, :, rng.integers(K)]
        g.update(ids, d, a)
        history.append((d, a))
    alpha = g.weights(ids, S)
    err = {"blend": np.zeros((n, S)), "last": np.zeros((n, S)), **{k: np.zeros((n, S)) for k in range(K)}}
    for age, (d, a) in enumerate(reversed(history)):
        w = 0.8**age
        err["blend"] += w * ((blend(alpha, d) - a) ** 2).sum(-1)
        err["last"] += w * (a**2).sum(-1)
        for k in range(K):
            err[k] += w * ((d[:, :, k] - a) ** 2).sum(-1)
    for other in ("last", *range(K)):
        assert np.all(err["blend"] <= err[other] + 1e-6), other


def test_seen_box_clip_by_hand() -> None:
    """bound_box: a forecast stops at the box's side, a UE outside is only kept from going farther out, and a
    side that has been moving out lets a forecast through at that rate."""
    lo, hi, still = np.array([0.0, 0.0]), np.array([100.0, 100.0]), np.zeros(4)
    cur = np.array([[90.0, 50.0], [150.0, 50.0], [150.0, 50.0]])
    d = np.array([[30.0, 0.0], [30.0, 0.0], [-30.0, 0.0]])[:, None, None, :]  # (3 UEs, 1 lead, K=1, 2)
    out = bound_box(d, cur, lo, hi, np.array([20.0]), still)
    assert np.allclose(out[:, 0, 0], [[10.0, 0.0], [0.0, 0.0], [-30.0, 0.0]])
    grown = bound_box(d[:1] * 2, cur[:1], lo, hi, np.array([20.0]), np.array([0.0, 0.0, 1.0, 0.0]))
    assert np.allclose(grown[0, 0, 0], [30.0, 0.0])  # hi x at 100 + 1 m/s * 20 s = 120: from 90, +30
