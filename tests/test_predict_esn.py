"""ESN: equations vs a naive per-UE implementation, ridge vs sklearn/lstsq, chunking, streaming, determinism, modes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.linear_model import Ridge

from gcs.predict.esn import EchoStateNetwork
from gcs.predict.kinematics import cv_body, scale_m, to_body
from gcs.predict.streaming import StreamingPredictor


def _walks(n: int, H: int = 40, F: int = 10, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    speed = rng.uniform(0.5, 15.0, n)[:, None, None]
    steps = speed * (np.array([1.0, 0.0]) + 0.3 * rng.standard_normal((n, H + F - 1, 2)))
    path = np.concatenate([np.zeros((n, 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    path = path - path[:, H - 1 : H]
    return path[:, :H], path[:, H:]


def _naive_final_state(m: EchoStateNetwork, xs: np.ndarray) -> np.ndarray:
    """One UE, plain Python encoder from the documented formula, dense matrices."""
    W = m.W_.toarray()
    x = np.zeros(m.n_reservoir)
    v = None
    s = 0.0
    for t in range(1, xs.shape[0]):
        d = xs[t] - xs[t - 1]
        if v is None:
            v, s = d.copy(), math.hypot(*d)
        sp = math.hypot(*v)
        h = v / sp if sp > 1e-9 else np.array([1.0, 0.0])
        S = max(s, 0.05)
        u = np.array(
            [
                max(-5, min(5, (d[0] * h[0] + d[1] * h[1]) / S)),
                max(-5, min(5, (-d[0] * h[1] + d[1] * h[0]) / S)),
                0.5 * math.log(S / m.step_s),
                sp / S,
            ]
        )
        v = (1 - m.ema_beta) * v + m.ema_beta * d
        s = (1 - m.ema_beta) * s + m.ema_beta * math.hypot(*d)
        x = (1 - m.leak_rate) * x + m.leak_rate * np.tanh(m.W_in_ @ u + m.b_ + W @ x)
    return x


def test_reservoir_matches_naive_equations() -> None:
    X, _ = _walks(5)
    m = EchoStateNetwork(n_reservoir=40, leak_rate=0.4, dtype="float64", seed=3)
    m.init_reservoir()
    x, kin, u = m.run(X)
    for i in range(X.shape[0]):
        assert np.allclose(x[i], _naive_final_state(m, X[i]), atol=1e-10)
    # the reservoir is scaled to the requested spectral radius
    assert abs(np.abs(np.linalg.eigvals(m.W_.toarray())).max() - m.spectral_radius) < 1e-8


def _weighted_design(m: EchoStateNetwork, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, kin, u = m.run(X)
    F = m.features(x, u)
    T = (to_body(kin, Y) - cv_body(kin, Y.shape[1])).reshape(len(X), -1)
    return F, T, scale_m(kin)


def test_ridge_readout_matches_sklearn_and_lstsq() -> None:
    X, Y = _walks(60)
    m = EchoStateNetwork(n_reservoir=30, ridge=1e-2, dtype="float64").fit(X, Y)
    F, T, S = _weighted_design(m, X, Y)
    # the documented loss: sum S_i^2 ||f_i W - t_i||^2 / sum S_i^2 + ridge ||W||^2
    ref = Ridge(alpha=1e-2 * (S**2).sum(), fit_intercept=False, solver="cholesky").fit(F, T, sample_weight=S**2)
    assert m.W_out_.shape[0] == 1 and np.allclose(m.W_out_[0], ref.coef_.T, rtol=1e-6, atol=1e-8)
    m0 = EchoStateNetwork(n_reservoir=30, ridge=0.0, dtype="float64").fit(X, Y)
    lst = np.linalg.lstsq(F * S[:, None], T * S[:, None], rcond=None)[0]
    assert np.allclose(F @ m0.W_out_[0], F @ lst, atol=1e-6)


def test_chunked_accumulation_equals_one_shot() -> None:
    X, Y = _walks(50)
    for mode in ("direct", "autoregressive"):
        kw = dict(n_reservoir=25, mode=mode, washout=5, ar_every=3, dtype="float64")
        a, b = EchoStateNetwork(chunk_size=7, **kw), EchoStateNetwork(chunk_size=1000, **kw)
        a.init_reservoir()
        b.init_reservoir()
        A1, B1, n1, l1 = a.accumulate(X, Y)
        A2, B2, n2, l2 = b.accumulate(X, Y)
        assert np.allclose(A1, A2, rtol=1e-12, atol=1e-12) and np.allclose(B1, B2, rtol=1e-12, atol=1e-12)
        assert n1 == pytest.approx(n2, rel=1e-12) and np.array_equal(np.sort(l1), np.sort(l2))
        pa, pb = a.solve(A1, B1, n1, l1).predict(X), b.solve(A2, B2, n2, l2).predict(X)
        assert np.allclose(pa, pb, rtol=1e-6, atol=1e-6)


def test_deterministic_for_a_seed() -> None:
    X, Y = _walks(30)
    a = EchoStateNetwork(n_reservoir=20, seed=1).fit(X, Y).predict(X)
    b = EchoStateNetwork(n_reservoir=20, seed=1).fit(X, Y).predict(X)
    c = EchoStateNetwork(n_reservoir=20, seed=2).fit(X, Y).predict(X)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("mode,normalise", [("direct", True), ("autoregressive", True), ("direct", False)])
def test_streaming_equals_batch(mode: str, normalise: bool) -> None:
    X, Y = _walks(40)
    m = EchoStateNetwork(n_reservoir=20, mode=mode, washout=5, dtype="float64", normalise=normalise).fit(X, Y)
    batch = m.predict(X[:6])
    sp = StreamingPredictor(m)
    ids = [f"ue{i}" for i in range(6)]
    origin = np.array([1000.0, -500.0])  # streaming works in absolute metres of any frame
    for t in range(X.shape[1]):
        order = ids[::-1] if t % 2 else ids  # arrival order must not matter
        rows = [ids.index(u) for u in order]
        sp.update(order, X[rows, t] + origin)
    got = sp.predict(ids) - (X[:6, -1] + origin)[:, None, :]
    assert np.allclose(got, batch, atol=1e-8)
    sp.forget(["ue0"])
    assert len(sp) == 5 and np.allclose(sp.predict(ids[1:]) - origin, batch[1:] + X[1:6, -1][:, None, :], atol=1e-8)


@pytest.mark.parametrize("mode", ["direct", "autoregressive"])
def test_exact_on_constant_velocity_of_any_speed_and_direction(mode: str) -> None:
    """Normalised inputs make every straight constant-speed track look the same; the residual is zero."""
    rng = np.random.default_rng(4)
    ang = rng.uniform(-np.pi, np.pi, 20)
    spd = rng.uniform(1.0, 40.0, 20)
    k = np.arange(-39, 11, dtype=float)
    path = (spd * 3.0)[:, None, None] * k[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)[:, None, :]
    X, Y = path[:, :40], path[:, 40:]
    m = EchoStateNetwork(n_reservoir=20, mode=mode, washout=5).fit(X, Y)
    assert np.abs(m.predict(X) - Y).max() < 1e-3 * spd.max()


def test_gate_falls_back_to_extrapolation_outside_training_speeds() -> None:
    X, Y = _walks(40)
    m = EchoStateNetwork(n_reservoir=20, dtype="float64").fit(X / 50.0, Y / 50.0)  # trained on slow UEs only
    x, kin, u = m.run(X)
    fast = m._outside(u)
    assert fast.any()
    p = m.predict_from_state(x, kin, u)
    base = np.cumsum(np.repeat(kin.v[:, None, :], Y.shape[1], axis=1), axis=1)
    assert np.allclose(p[fast], base[fast], atol=1e-9)


def test_bad_shapes_are_reported() -> None:
    m = EchoStateNetwork(n_reservoir=10)
    with pytest.raises(ValueError, match="X must have shape"):
        m.fit(np.zeros((3, 5)), np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="Y must have shape"):
        m.fit(np.zeros((3, 5, 2)), np.zeros((4, 2, 2)))
    with pytest.raises(ValueError, match="not fitted"):
        m.predict(np.zeros((3, 5, 2)))


def test_reservoir_and_readout_agree_with_reservoirpy() -> None:
    """An independent ESN implementation given the same weights and inputs gives the same states and readout."""
    rpy = pytest.importorskip("reservoirpy", reason="reservoirpy (bench extra) not installed")
    from reservoirpy.nodes import Reservoir

    from gcs.predict.kinematics import encode_sequence

    X, Y = _walks(8)
    m = EchoStateNetwork(n_reservoir=30, leak_rate=0.5, leak_spread=1.0, dtype="float64", seed=2)
    m.init_reservoir()
    x, _, _ = m.run(X)
    U, _, _, _ = encode_sequence(np.diff(X, axis=1), m.step_s, m.ema_beta)
    res = Reservoir(units=30, lr=m._leak.astype(float), W=m.W_.toarray(), Win=m.W_in_, bias=m.b_, input_dim=4)
    ref = np.asarray(res.run(U))[:, -1]
    assert np.allclose(x, ref, atol=1e-12)
    del rpy


def test_speed_band_readouts_equal_separate_fits() -> None:
    """With speed bins, each band's readout is the single-readout fit on that band's windows alone."""
    X, Y = _walks(60)
    kw = dict(n_reservoir=20, ridge=1e-2, dtype="float64", seed=5)
    both = EchoStateNetwork(speed_bins_mps=(4.0,), **kw).fit(X, Y)
    _, _, u = both.run(X)
    band = both._bins(u[:, 2])
    assert set(band.tolist()) == {0, 1}
    for b in (0, 1):
        alone = EchoStateNetwork(**kw).fit(X[band == b], Y[band == b])
        assert np.allclose(both.W_out_[b], alone.W_out_[0], rtol=1e-8, atol=1e-10)
    p = both.predict(X)
    for b in (0, 1):
        alone = EchoStateNetwork(**kw).fit(X[band == b], Y[band == b])
        # same band readout, but the gate range is the pooled one: compare on windows inside both ranges
        inside = ~alone._outside(u[band == b]) & ~both._outside(u[band == b])
        assert np.allclose(p[band == b][inside], alone.predict(X[band == b])[inside], atol=1e-8)
