"""Baselines behind the ESN's interface: last position, constant velocity, constant-velocity Kalman filter.

All take ``X`` (n, history_steps, 2) metres relative to the last point and
return (n, horizon_steps, 2). They are exact on the motions they assume
(standing still; a straight line at constant speed), which the tests check.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from gcs.predict.protocol import PredictorKind

Array = NDArray[np.float64]


class _Baseline:
    kind = "baseline"
    _param_names: tuple[str, ...] = ("horizon_steps",)

    def __init__(self, horizon_steps: int = 100) -> None:
        self.horizon_steps = horizon_steps

    def get_params(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._param_names}

    def set_params(self, **params: Any) -> Self:
        for k, v in params.items():
            if k not in self._param_names:
                raise ValueError(f"unknown {self.kind} parameter {k!r}")
            setattr(self, k, v)
        return self

    def fit(self, X: Array, Y: Array, progress: bool = False) -> Self:
        self.horizon_steps = int(np.asarray(Y).shape[1])
        return self

    def output_steps(self) -> int:
        return int(self.horizon_steps)

    def ensure_horizon(self, steps: int) -> None:
        """Extrapolation reaches any horizon."""
        self.horizon_steps = max(int(self.horizon_steps), int(steps))

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        return {}

    def load_arrays(self, a: Mapping[str, NDArray[Any]]) -> Self:
        return self


class LastPosition(_Baseline):
    """The UE stays where it was last seen."""

    kind = "last"

    def predict(self, X: Array, progress: bool = False) -> Array:
        X = np.asarray(X, dtype=float)
        return np.repeat(X[:, -1:, :], self.horizon_steps, axis=1)


class ConstantVelocity(_Baseline):
    """``p_T + k v`` with ``v = (p_T - p_{T-w}) / w`` over the last ``window_steps`` steps."""

    kind = "cv"
    _param_names = ("horizon_steps", "window_steps")

    def __init__(self, horizon_steps: int = 100, window_steps: int = 10) -> None:
        super().__init__(horizon_steps)
        self.window_steps = window_steps

    def predict(self, X: Array, progress: bool = False) -> Array:
        X = np.asarray(X, dtype=float)
        w = int(min(max(self.window_steps, 1), X.shape[1] - 1))
        v = (X[:, -1] - X[:, -1 - w]) / w
        k = np.arange(1, self.horizon_steps + 1, dtype=float)
        return X[:, -1:, :] + k[None, :, None] * v[:, None, :]


class KalmanCV(_Baseline):
    """Constant-velocity Kalman filter per axis (white-noise acceleration), then extrapolation.

    The covariance recursion does not depend on the data, so the gains are
    computed once and the filter runs vectorised over all windows and both axes.
    ``fit`` picks the process/measurement noise ratio ``q_over_r`` from a grid by
    ADE on the training windows (``q_over_r=None``); a given value is kept.
    """

    kind = "kalman"
    _param_names = ("horizon_steps", "q_over_r")
    GRID = tuple(10.0 ** np.arange(-6.0, 1.0, 0.5))

    def __init__(self, horizon_steps: int = 100, q_over_r: float | None = 1e-3) -> None:
        super().__init__(horizon_steps)
        self.q_over_r = q_over_r

    @staticmethod
    def _gains(n_steps: int, q_over_r: float) -> Array:
        F = np.array([[1.0, 1.0], [0.0, 1.0]])
        Q = q_over_r * np.array([[1 / 3, 1 / 2], [1 / 2, 1.0]])
        P = np.diag([1.0, 1e4])  # r = 1: first fix known to GPS accuracy, velocity unknown
        K = np.empty((n_steps, 2))
        for t in range(n_steps):
            if t > 0:
                P = F @ P @ F.T + Q
            S = P[0, 0] + 1.0
            K[t] = P[:, 0] / S
            P = P - np.outer(K[t], P[0, :])
        return K

    def filter(self, X: Array, q_over_r: float) -> tuple[Array, Array]:
        """Filtered position and velocity (metres, metres/step) at the last history step."""
        X = np.asarray(X, dtype=float)
        K = self._gains(X.shape[1], q_over_r)
        p = X[:, 0].copy()
        v = np.zeros_like(p)
        for t in range(X.shape[1]):
            if t > 0:
                p = p + v
            r = X[:, t] - p
            p = p + K[t, 0] * r
            v = v + K[t, 1] * r
        return p, v

    def _predict_with(self, X: Array, q: float) -> Array:
        p, v = self.filter(X, q)
        k = np.arange(1, self.horizon_steps + 1, dtype=float)
        return p[:, None, :] + k[None, :, None] * v[:, None, :]

    def fit(self, X: Array, Y: Array, progress: bool = False) -> Self:
        super().fit(X, Y)
        if self.q_over_r is None:
            X = np.asarray(X, dtype=float)
            Y = np.asarray(Y, dtype=float)
            idx = np.random.default_rng(0).permutation(X.shape[0])[:2000]
            errs = [np.linalg.norm(self._predict_with(X[idx], q) - Y[idx], axis=-1).mean() for q in self.GRID]
            self.q_over_r = float(self.GRID[int(np.argmin(errs))])
        return self

    def predict(self, X: Array, progress: bool = False) -> Array:
        return self._predict_with(X, 1e-3 if self.q_over_r is None else self.q_over_r)


def _no_arg(name: str, arg: str) -> None:
    if arg:
        raise ValueError(f"{name} takes no argument")


def _last(arg: str, horizon_steps: int) -> LastPosition:
    _no_arg("last", arg)
    return LastPosition(horizon_steps)


def _cv(arg: str, horizon_steps: int) -> ConstantVelocity:
    try:
        window = int(arg) if arg else 10
    except ValueError:
        raise ValueError("the window must be an integer number of steps") from None
    if window < 1:
        raise ValueError("the window must be at least 1 step")
    return ConstantVelocity(horizon_steps, window_steps=window)


def _kalman(arg: str, horizon_steps: int) -> KalmanCV:
    _no_arg("kalman", arg)
    return KalmanCV(horizon_steps)


PREDICTOR_KINDS = (
    PredictorKind(
        "last",
        LastPosition,
        "the UE stays where it was last seen",
        "last",
        _last,
        baselines={"last": LastPosition},
        styles={"last": {"color": "tab:brown", "ls": ":"}},
    ),
    PredictorKind(
        "cv",
        ConstantVelocity,
        "constant velocity over the last WINDOW steps (default 10)",
        "cv[:WINDOW]",
        _cv,
        baselines={"cv": lambda h: ConstantVelocity(h, window_steps=10), "cv30": lambda h: ConstantVelocity(h, 30)},
        plotted=("cv30",),
        styles={"cv": {"color": "tab:gray", "ls": ":"}, "cv30": {"color": "tab:olive", "ls": ":"}},
    ),
    PredictorKind(
        "kalman",
        KalmanCV,
        "constant-velocity Kalman filter (noise ratio tuned on the training windows)",
        "kalman",
        _kalman,
        train_params={"q_over_r": None},
        baselines={"kalman": lambda h: KalmanCV(h, q_over_r=None)},
        plotted=("kalman",),
        styles={"kalman": {"color": "tab:green", "ls": "-."}},
    ),
)
