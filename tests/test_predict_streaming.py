"""The streaming ESN's column layout (ReservoirColumns) against the row-by-row reference and a plain-numpy ESN.

The reference is the per-UE state kept as rows and advanced with ``EchoStateNetwork.step`` /
``predict_from_state`` (the state held in float64 between steps, as the row-layout stream held it);
the brute force is the documented equations written out here with dense matrices, one UE at a time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.predict.esn import EchoStateNetwork, ReservoirColumns
from gcs.predict.kinematics import KinState
from gcs.predict.ridge import DelayLineReadout
from gcs.predict.streaming import StreamingPredictor


def _walks(n: int, T: int, seed: int) -> np.ndarray:
    """(n, T, 2) absolute positions in metres: random speeds, headings and jitter, some standing UEs."""
    rng = np.random.default_rng(seed)
    speed = rng.choice([0.0, 0.3, 2.0, 12.0], n)[:, None, None] * rng.uniform(0.5, 1.5, (n, 1, 1))
    ang = rng.uniform(-np.pi, np.pi, (n, 1))
    head = np.stack([np.cos(ang), np.sin(ang)], -1)
    steps = speed * (head + 0.4 * rng.standard_normal((n, T, 2))) + 0.05 * rng.standard_normal((n, T, 2))
    return rng.uniform(-3000.0, 3000.0, (n, 1, 2)) + np.cumsum(steps, axis=1)


def _model(**kw: object) -> EchoStateNetwork:
    X = _walks(80, 45, seed=1)
    X = X - X[:, 34:35]
    params = {"n_reservoir": 37, "washout": 5, "leak_spread": 0.5, "seed": 2, **kw}
    return EchoStateNetwork(**params).fit(X[:, :35], X[:, 35:])  # type: ignore[arg-type]


class _RowReference:
    """The row layout: ``x`` (n, N_x) float64, advanced by ``EchoStateNetwork.step`` for the UEs listed."""

    def __init__(self, m: EchoStateNetwork, n: int) -> None:
        self.m = m
        self.x = np.zeros((n, m.n_reservoir))
        self.u = np.zeros((n, 4))
        self.kin = KinState.zeros(n, m.normalise)
        self.last = np.zeros((n, 2))
        self.count = np.zeros(n, dtype=int)

    def update(self, rows: np.ndarray, xy: np.ndarray) -> None:
        seen = self.count[rows] > 0
        r = rows[seen]
        kin = self.kin.take(r)
        x, u = self.m.step(self.x[r], kin, xy[seen] - self.last[r])
        self.x[r], self.u[r] = x, u
        self.kin.put(r, kin)
        self.last[rows] = xy
        self.count[rows] += 1

    def predict(self, rows: np.ndarray) -> np.ndarray:
        rel = self.m.predict_from_state(self.x[rows], self.kin.take(rows), self.u[rows])
        return rel + self.last[rows][:, None, :]


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"speed_bins_mps": (1.0,)},
        {"residual": False, "gate": True},
        {"residual": False, "gate": False},
        {"residual": True, "gate": False, "normalise": False},
        {"dtype": "float64"},
        {"mode": "autoregressive"},
    ],
    ids=["default", "speed-bins", "no-residual", "plain", "no-normalise", "float64", "autoregressive"],
)
def test_columns_equal_the_row_reference(kw: dict[str, object]) -> None:
    """Same reservoir states bit for bit and the same forecasts to 1e-9 m, whichever UEs report in whatever
    order: all in row order (in place), shuffled, some missing a step, new ones joining, some forgotten."""
    m = _model(**kw)
    n, T = 30, 40
    P = _walks(n, T, seed=3)
    ids = [f"u{i}" for i in range(n)]
    sp, ref = StreamingPredictor(m), _RowReference(m, n)
    assert isinstance(sp.columns, ReservoirColumns)
    rng = np.random.default_rng(4)
    live = list(range(20))  # u20.. join at step 10
    for t in range(T):
        if t == 10:
            live += list(range(20, n))
        if t % 3 == 0:
            rows = np.array(live)  # every known UE in row order: the in-place path
        else:
            rows = rng.permutation(live)[: len(live) - t % 2 * 3]  # shuffled, some missing
        sp.update([ids[i] for i in rows], P[rows, t])
        ref.update(rows, P[rows, t])
        x, u = sp.columns.states()
        order = np.array([sp._index[ids[i]] for i in live])  # the stream's row of each live UE
        assert np.array_equal(x[order], ref.x[live].astype(m.dtype)) and np.array_equal(u[order], ref.u[live])
        if t % 5 == 4:
            q = rng.permutation(live)
            got = sp.predict([ids[i] for i in q])
            assert np.abs(got - ref.predict(q)).max() < 1e-9
    sp.forget(["u3", "u25"])
    keep = [i for i in live if i not in (3, 25)]
    got = sp.predict([ids[i] for i in keep])
    assert len(sp) == n - 2 and np.abs(got - ref.predict(np.array(keep))).max() < 1e-9


def _plain_esn_forecast(m: EchoStateNetwork, xs: np.ndarray) -> np.ndarray:
    """One UE's forecast (horizon, 2) from its absolute fixes ``xs`` (T, 2), written from the documented
    equations with dense float64 matrices and no code of the package beyond the fitted weights."""
    W, W_in, b, a = m.W_.toarray(), m.W_in_, m.b_, m._leak.astype(float)
    x, v, s = np.zeros(m.n_reservoir), np.zeros(2), 0.0
    u = np.zeros(4)
    for t in range(1, xs.shape[0]):
        d = xs[t] - xs[t - 1]
        if t == 1:
            v, s = d.copy(), math.hypot(*d)
        sp = math.hypot(*v)
        h = v / sp if sp > 1e-9 else np.array([1.0, 0.0])
        S = max(s, 0.05)
        u = np.array(
            [
                np.clip((d[0] * h[0] + d[1] * h[1]) / S, -5, 5),
                np.clip((-d[0] * h[1] + d[1] * h[0]) / S, -5, 5),
                0.5 * math.log(S / m.step_s),
                sp / S,
            ]
        )
        v = (1 - m.ema_beta) * v + m.ema_beta * d
        s = (1 - m.ema_beta) * s + m.ema_beta * math.hypot(*d)
        x = (1 - a) * x + a * np.tanh(W @ x + W_in @ u + b)
    body = (np.concatenate([x, u, [1.0]]) @ m.W_out_[0]).reshape(-1, 2)
    sp = math.hypot(*v)
    h = v / sp if sp > 1e-9 else np.array([1.0, 0.0])
    S = max(s, 0.05)
    lo, hi = m.log_scale_range_
    if not lo <= u[2] <= hi:  # the gate: plain extrapolation outside the training speeds
        body[:] = 0.0
    k = np.arange(1, body.shape[0] + 1)[:, None]
    world = S * (body[:, :1] * h + body[:, 1:] * np.array([-h[1], h[0]]))
    return xs[-1] + world + k * v


def test_columns_equal_a_plain_numpy_esn() -> None:
    m = _model(dtype="float64")
    P = _walks(12, 30, seed=5)
    sp = StreamingPredictor(m)
    ids = [f"u{i}" for i in range(len(P))]
    for t in range(P.shape[1]):
        sp.update(ids, P[:, t])
    got = sp.predict(ids)
    want = np.stack([_plain_esn_forecast(m, p) for p in P])
    assert np.abs(got - want).max() < 1e-8


def test_threads_do_not_change_the_states() -> None:
    m = _model(n_reservoir=90)
    P = _walks(25, 12, seed=6)
    out = []
    for threads in (1, 3):
        sp = StreamingPredictor(m)
        assert sp.columns is not None
        sp.columns.threads = threads  # type: ignore[attr-defined]
        for t in range(P.shape[1]):
            sp.update([f"u{i}" for i in range(len(P))], P[:, t])
        out.append((sp.columns.states()[0], sp.predict([f"u{i}" for i in range(len(P))])))  # type: ignore[attr-defined]
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_a_subclass_with_its_own_step_keeps_the_row_layout() -> None:
    assert DelayLineReadout(lags=3).stream_columns() is None
    assert StreamingPredictor(DelayLineReadout(lags=3)).columns is None
