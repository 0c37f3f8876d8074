"""Echo State Network for multi-UE trajectory prediction (numpy/scipy, batched over UEs).

Reservoir update (leaky-integrator form of Jaeger 2001, the paper's eq. 1)::

    x(t) = (1 - a) x(t-1) + a tanh(W_in u(t) + b + W x(t-1))

(``a`` per unit: ``leak_rate``, or spread over ``leak_rate * 10**U(-leak_spread, 0)`` for several memory time scales)

with ``W`` a sparse random ``N_x x N_x`` matrix (``connectivity`` non-zeros per row,
normal weights) scaled to ``spectral_radius``, ``W_in`` uniform in
``[-input_scaling, input_scaling]`` and ``b`` uniform in ``[-bias_scaling, bias_scaling]``.
The inputs ``u`` are the heading- and speed-normalised displacements of
:mod:`gcs.predict.kinematics`. The readout is linear (the paper's eq. 2) on
``f = [x, u, 1]``::

    y = W_out f,   W_out = argmin sum_i S_i^2 ||f_i W_out - t_i||^2 / sum_i S_i^2 + ridge ||W_out||^2

(``S_i`` the speed scale that normalised window ``i``, so the loss is in metres)
solved in closed form from normal equations accumulated chunk by chunk, so
``N_x = 5000`` needs one ``N_x x N_x`` matrix, never the full state history.

Two output modes (measured against each other in ``docs/prediction.md``):

* ``direct``: one readout gives all ``horizon`` future positions (body frame,
  divided by the speed scale) from the state at the end of the history;
* ``autoregressive``: the readout gives the next normalised displacement, fed
  back as input ``horizon`` times.

With ``residual=True`` the targets are the *difference* from an EMA
constant-velocity extrapolation, so ridge shrinkage pulls the ESN towards that
baseline instead of towards "stand still"; with ``gate=True`` a UE whose speed
scale lies outside the range seen in training gets the plain extrapolation.
``speed_bins_mps`` gives one readout per speed band; ``weight_power`` changes the
row weights to ``S_i**weight_power``; ``normalise=False`` is the ablation without
heading/speed normalisation. :class:`gcs.predict.streaming.StreamingPredictor`
advances the same state one fix at a time (:meth:`step`, :meth:`predict_from_state`).

>>> import numpy as np
>>> t = np.arange(400.0)[None, :, None] * np.array([1.0, 0.5])
>>> X, Y = t[:, :300] - t[:, 299:300], t[:, 300:] - t[:, 299:300]
>>> m = EchoStateNetwork(n_reservoir=50, seed=0).fit(np.repeat(X, 4, 0), np.repeat(Y, 4, 0))
>>> bool(np.abs(m.predict(X) - Y).max() < 1.0)
True
"""

from __future__ import annotations

import itertools
import os
import sys
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Self, TypeVar

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg
from numpy.typing import NDArray

from gcs.predict.kinematics import N_INPUTS, KinState, cv_body, encode, encode_sequence, frame, from_body, to_body
from gcs.predict.protocol import PredictorKind

MODES = ("direct", "autoregressive")


def _check_xy(X: NDArray[Any], Y: NDArray[Any] | None = None) -> None:
    if X.ndim != 3 or X.shape[2] != 2 or X.shape[1] < 2:
        raise ValueError(f"X must have shape (n_windows, history_steps >= 2, 2), got {X.shape}")
    if Y is not None and (Y.ndim != 3 or Y.shape[2] != 2 or Y.shape[0] != X.shape[0]):
        raise ValueError(f"Y must have shape (n_windows={X.shape[0]}, horizon_steps, 2), got {Y.shape}")


def spectral_radius_of(W: sp.spmatrix) -> float:
    """Largest |eigenvalue| of a sparse square matrix (ARPACK, deterministic start; dense fallback)."""
    n = W.shape[0]
    if n <= 400:
        return float(np.abs(np.linalg.eigvals(W.toarray())).max())
    try:
        vals = scipy.sparse.linalg.eigs(
            W, k=1, which="LM", return_eigenvectors=False, v0=np.ones(n), tol=1e-6, maxiter=20 * n
        )
        return float(np.abs(vals).max())
    except scipy.sparse.linalg.ArpackNoConvergence:
        return float(np.abs(np.linalg.eigvals(W.toarray())).max())


class EchoStateNetwork:
    """ESN trajectory predictor; scikit-learn style (hyper-parameters in ``__init__``, learned state in ``*_``)."""

    kind = "esn"

    # Defaults from ``gcs predict search`` on the GeoLife training users (docs/prediction.md, "Hyper-parameters").
    def __init__(
        self,
        n_reservoir: int = 500,
        spectral_radius: float = 0.6,
        leak_rate: float = 0.6,
        input_scaling: float = 0.9,
        bias_scaling: float = 0.2,
        connectivity: int = 10,
        ridge: float | None = None,
        mode: str = "direct",
        ema_beta: float = 0.04,
        residual: bool = True,
        gate: bool = True,
        washout: int = 50,
        ar_every: int = 5,
        chunk_size: int | None = None,
        step_s: float = 3.0,
        seed: int = 0,
        dtype: str = "float32",
        leak_spread: float = 0.0,
        weight_power: float = 2.0,
        speed_bins_mps: tuple[float, ...] | list[float] = (),
        normalise: bool = True,
    ) -> None:
        self.n_reservoir = n_reservoir
        self.spectral_radius = spectral_radius
        self.leak_rate = leak_rate
        self.input_scaling = input_scaling
        self.bias_scaling = bias_scaling
        self.connectivity = connectivity
        self.ridge = ridge
        self.mode = mode
        self.ema_beta = ema_beta
        self.residual = residual
        self.gate = gate
        self.washout = washout
        self.ar_every = ar_every
        self.chunk_size = chunk_size
        self.step_s = step_s
        self.seed = seed
        self.dtype = dtype
        self.leak_spread = leak_spread
        self.weight_power = weight_power
        self.speed_bins_mps = tuple(float(v) for v in speed_bins_mps)
        self.normalise = normalise

    # ------------------------------------------------------------------ parameters
    def get_params(self) -> dict[str, Any]:
        return {
            k: getattr(self, k)
            for k in (
                "n_reservoir",
                "spectral_radius",
                "leak_rate",
                "input_scaling",
                "bias_scaling",
                "connectivity",
                "ridge",
                "mode",
                "ema_beta",
                "residual",
                "gate",
                "washout",
                "ar_every",
                "chunk_size",
                "step_s",
                "seed",
                "dtype",
                "leak_spread",
                "weight_power",
                "speed_bins_mps",
                "normalise",
            )
        }

    def set_params(self, **params: Any) -> Self:
        for k, v in params.items():
            if k not in self.get_params():
                raise ValueError(f"unknown ESN parameter {k!r}")
            setattr(self, k, v)
        return self

    def _validate(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.n_reservoir < 1 or not (0 < self.leak_rate <= 1) or self.ridge_value() < 0 or self.connectivity < 1:
            raise ValueError("need n_reservoir >= 1, 0 < leak_rate <= 1, ridge >= 0, connectivity >= 1")

    def ridge_value(self) -> float:
        """``ridge``, or the searched default of the mode when it is None: 1.0 direct, 0.01 autoregressive."""
        if self.ridge is not None:
            return float(self.ridge)
        return 1.0 if self.mode == "direct" else 0.01

    def init_reservoir(self) -> None:
        """Draw ``W_in``, ``b`` and ``W`` from ``seed`` (deterministic)."""
        self._validate()
        n = self.n_reservoir
        rng = np.random.default_rng(self.seed)
        self.W_in_ = rng.uniform(-self.input_scaling, self.input_scaling, (n, N_INPUTS))
        self.b_ = rng.uniform(-self.bias_scaling, self.bias_scaling, n)
        k = min(self.connectivity, n)
        rows = np.repeat(np.arange(n), k)
        cols = rng.integers(0, n, n * k)
        vals = rng.standard_normal(n * k)
        W = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
        W.sum_duplicates()
        rho = spectral_radius_of(W)
        self.W_ = (W * (self.spectral_radius / rho)).tocsr() if rho > 0 else W
        self._build_aug()

    def _build_aug(self) -> None:
        """``[W | W_in | b]`` as one CSR matrix in the run dtype: one sparse product per step does all of eq. 1's sum."""
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype!r}")
        # per-unit leak rates: leak_rate * 10**U(-leak_spread, 0) (several memory time scales), drawn from seed + 1
        r = (
            np.random.default_rng(self.seed + 1).uniform(-self.leak_spread, 0.0, self.n_reservoir)
            if self.leak_spread > 0
            else 0.0
        )
        self._leak = (self.leak_rate * 10.0 ** np.broadcast_to(r, (self.n_reservoir,))).astype(self.dtype)
        self._W_aug = sp.hstack(
            [self.W_, sp.csr_matrix(self.W_in_), sp.csr_matrix(self.b_[:, None])], format="csr"
        ).astype(self.dtype)

    # ------------------------------------------------------------------ dynamics
    def init_state(self, n: int) -> tuple[NDArray[np.float64], KinState, NDArray[np.float64]]:
        """Fresh ``(x, kin, u)`` for ``n`` UEs: zero reservoir, empty encoder, zero last input."""
        return (
            np.zeros((n, self.n_reservoir), dtype=self.dtype),
            KinState.zeros(n, self.normalise),
            np.zeros((n, N_INPUTS)),
        )

    def step(
        self, x: NDArray[np.float64], kin: KinState, d_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance ``n`` UEs by one displacement each: returns new ``(x, u)``; ``kin`` advances in place."""
        u = encode(kin, d_m, self.step_s, self.ema_beta)
        z = np.hstack([x, u, np.ones((x.shape[0], 1))]).astype(self.dtype).T
        pre = np.tanh(self._W_aug @ z).T
        return ((1.0 - self._leak) * x + self._leak * pre).astype(self.dtype), u

    def stream_columns(self) -> ReservoirColumns | None:
        """A :class:`ReservoirColumns` for streaming many UEs through this model (None when ``step`` is not the
        reservoir's own, as in a subclass with another state)."""
        return ReservoirColumns(self) if type(self).step is EchoStateNetwork.step else None

    def run(self, X: NDArray[np.float64], keep_every: int = 0, keep_from: int = 0) -> Any:
        """States after consuming each window's sequence (n, T+1, 2) from a fresh start: ``(x, kin, u)``.

        Same maths as repeated :meth:`step`, but the encoder runs over whole sequences
        at once and the reservoir state is kept transposed (N_x, n) so the sparse
        product is CSR x C-ordered dense. With ``keep_every > 0`` it also returns the
        list of ``(t, x_t, u_t)`` for ``t >= keep_from`` with ``(t - keep_from) % keep_every == 0``.
        """
        D = np.diff(X, axis=1)
        U, V, S, kin = encode_sequence(D, self.step_s, self.ema_beta, self.normalise)
        Ut = np.ascontiguousarray(U.transpose(1, 2, 0), dtype=self.dtype)  # (T, 4, n)
        N = self.n_reservoir
        z = np.zeros((N + N_INPUTS + 1, X.shape[0]), dtype=self.dtype)  # [x; u; 1], state transposed
        z[-1] = 1.0
        xT = z[:N]
        a = self._leak[:, None]
        kept = []
        for t in range(Ut.shape[0]):
            z[N : N + N_INPUTS] = Ut[t]
            pre = self._W_aug @ z
            np.tanh(pre, out=pre)
            xT *= 1.0 - a
            pre *= a
            xT += pre
            if keep_every and t >= keep_from and (t - keep_from) % keep_every == 0:
                kept.append((t, xT.T.copy(), U[:, t]))
        if keep_every:
            return kept, U, V, S
        return np.ascontiguousarray(xT.T), kin, U[:, -1].copy() if U.shape[1] else np.zeros((X.shape[0], N_INPUTS))

    @staticmethod
    def features(x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Readout input ``f = [x, u, 1]`` (float64 whatever the run dtype)."""
        return np.hstack([x.astype(float), u, np.ones((x.shape[0], 1))])

    # ------------------------------------------------------------------ training
    def fit(self, X: NDArray[np.float64], Y: NDArray[np.float64], progress: bool = False) -> Self:
        """Train the readout on windows ``X`` (n, H, 2) -> ``Y`` (n, F, 2) (metres, relative to X's last point)."""
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        _check_xy(X, Y)
        self.init_reservoir()
        self.solve(*self.accumulate(X, Y, progress))
        return self

    def accumulate(
        self, X: NDArray[np.float64], Y: NDArray[np.float64], progress: bool = False
    ) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any], NDArray[Any]]:
        """Normal equations ``(A, B, weight_sum, log_scales)`` over ``X, Y`` in chunks of ``chunk_size`` windows.

        Separate from :meth:`solve` so a search can try many ``ridge`` values on one pass.
        """
        from tqdm import tqdm

        self.history_steps_ = X.shape[1]
        self.horizon_steps_ = Y.shape[1]
        n_out = 2 * self.horizon_steps_ if self.mode == "direct" else 2
        dim = self.n_reservoir + N_INPUTS + 1
        nb = len(self.speed_bins_mps) + 1
        A = np.zeros((nb, dim, dim))
        B = np.zeros((nb, dim, n_out))
        rows = np.zeros(nb)
        log_scales = []
        cs = self._chunk() if self.mode == "direct" else max(16, self._chunk() // 4)
        for c0 in tqdm(
            range(0, X.shape[0], cs),
            desc=f"ESN N_x={self.n_reservoir} fit",
            unit="chunk",
            disable=not progress,
            file=sys.stderr,
            leave=False,
        ):
            Xc, Yc = X[c0 : c0 + cs], Y[c0 : c0 + cs]
            if self.mode == "direct":
                x, kin, u = self.run(Xc)
                F = self.features(x, u)
                T = to_body(kin, Yc)
                if self.residual:
                    T = T - cv_body(kin, self.horizon_steps_)
                T = T.reshape(T.shape[0], -1)
                ls, S = u[:, 2], frame(kin)[2]
            else:
                F, T, ls, S = self._ar_samples(Xc, Yc)
            # rows weighted by S**weight_power (S the speed scale that normalised the target): with power 2 the
            # loss is in metres, not scale units, so a standing UE (tiny S) cannot dominate with huge targets
            w = S**self.weight_power
            sw = np.sqrt(w)[:, None]
            F, T = F * sw, T * sw
            bins = self._bins(ls)
            for b in range(nb):
                sel = bins == b
                if sel.any():
                    Fb = F[sel]
                    A[b] += Fb.T @ Fb
                    B[b] += Fb.T @ T[sel]
                    rows[b] += float(w[sel].sum())
            log_scales.append(ls)
        return A, B, rows, np.concatenate(log_scales) if log_scales else np.zeros(0)

    def _bins(self, log_scale: NDArray[np.float64]) -> NDArray[np.int64]:
        """Readout index per row: which ``speed_bins_mps`` interval the speed scale ``S / step_s`` falls in."""
        if not self.speed_bins_mps:
            return np.zeros(log_scale.shape[0], dtype=np.int64)
        return np.searchsorted(np.asarray(self.speed_bins_mps), np.exp(2.0 * log_scale), side="right")

    def solve(self, A: NDArray[Any], B: NDArray[Any], rows: NDArray[Any], log_scales: NDArray[Any]) -> EchoStateNetwork:
        """Per speed bin ``W_out = (A / rows + ridge I)^-1 B / rows``; a bin without samples gets the pooled readout."""
        rows = np.atleast_1d(np.asarray(rows, dtype=float))
        if rows.sum() <= 0:
            raise ValueError("no training samples (history too short for the washout?)")

        def one(a: NDArray[Any], b: NDArray[Any], r: float) -> NDArray[Any]:
            a = a / r
            a[np.diag_indices_from(a)] += self.ridge_value()
            try:
                out: NDArray[Any] = scipy.linalg.solve(a, b / r, assume_a="pos")
            except (np.linalg.LinAlgError, scipy.linalg.LinAlgError):
                out = np.linalg.lstsq(a, b / r, rcond=None)[0]
            return out

        empty = rows <= 0
        pooled = one(A.sum(axis=0), B.sum(axis=0), float(rows.sum())) if empty.any() else np.zeros(0)
        self.W_out_ = np.stack([pooled if empty[b] else one(A[b], B[b], float(rows[b])) for b in range(A.shape[0])])
        self.log_scale_range_ = (
            np.quantile(log_scales, [0.005, 0.995]) if log_scales.size else np.array([-np.inf, np.inf])
        )
        self.n_train_samples_ = int(log_scales.size)
        return self

    def readout(self, x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``f @ W_out`` with each row's speed-bin readout (one product per bin, not per UE)."""
        F = self.features(x, u)
        if self.W_out_.shape[0] == 1:
            one: NDArray[np.float64] = F @ self.W_out_[0]
            return one
        bins = self._bins(u[:, 2])
        out = np.empty((F.shape[0], self.W_out_.shape[2]))
        for b in range(self.W_out_.shape[0]):
            sel = bins == b
            if sel.any():
                out[sel] = F[sel] @ self.W_out_[b]
        return out

    def _ar_samples(
        self, Xc: NDArray[Any], Yc: NDArray[Any]
    ) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any], NDArray[Any]]:
        """Teacher-forced one-step samples over history + future (every ``ar_every`` steps after ``washout``)."""
        seq = np.concatenate([Xc, Yc], axis=1)
        D = np.diff(seq, axis=1)
        kept, U, V, S = self.run(seq[:, :-1], keep_every=self.ar_every, keep_from=self.washout)
        feats, targets, ls, scales = [], [], [], []
        for t, x, u in kept:
            kin = KinState(V[:, t], S[:, t], np.full(x.shape[0], t + 1, dtype=np.int64), self.normalise)
            nxt = to_body(kin, D[:, t + 1][:, None, :])[:, 0]
            if self.residual:
                nxt = nxt - cv_body(kin, 1)[:, 0]
            feats.append(self.features(x, u))
            targets.append(nxt)
            ls.append(u[:, 2])
            scales.append(frame(kin)[2])
        if not feats:
            return np.zeros((0, self.n_reservoir + N_INPUTS + 1)), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        return np.vstack(feats), np.vstack(targets), np.concatenate(ls), np.concatenate(scales)

    # ------------------------------------------------------------------ prediction
    def predict_from_state(
        self, x: NDArray[np.float64], kin: KinState, u: NDArray[np.float64], horizon_steps: int | None = None
    ) -> NDArray[np.float64]:
        """Future positions (n, horizon, 2) relative to the current point, from reservoir/encoder state.

        ``direct`` mode costs one matrix product (the readout); ``autoregressive``
        runs the reservoir ``horizon`` steps on copies (the caller's state is untouched).
        """
        H = self.horizon_steps_ if horizon_steps is None else horizon_steps
        if self.mode == "direct":
            if H > self.horizon_steps_:
                raise ValueError(f"direct ESN was trained for {self.horizon_steps_} steps, asked for {H}")
            body = self.readout(x, u).reshape(x.shape[0], self.horizon_steps_, 2)[:, :H]
            base = cv_body(kin, H)
            if self.residual:
                if self.gate:
                    body = np.where(self._outside(u)[:, None, None], 0.0, body)
                body = body + base
            elif self.gate:
                body = np.where(self._outside(u)[:, None, None], base, body)
            return from_body(kin, body)
        x = x.copy()
        kin = kin.take(np.arange(x.shape[0]))
        outside = self._outside(u)
        pos = np.zeros((x.shape[0], 2))
        out = np.empty((x.shape[0], H, 2))
        for k in range(H):
            y = self.readout(x, u)
            base = cv_body(kin, 1)[:, 0]
            if self.residual:
                y = np.where(outside[:, None], 0.0, y) + base if self.gate else y + base
            elif self.gate:
                y = np.where(outside[:, None], base, y)
            d = from_body(kin, y[:, None, :])[:, 0]
            pos = pos + d
            out[:, k] = pos
            x, u = self.step(x, kin, d)
        return out

    def _chunk(self) -> int:
        """Windows per chunk: ``chunk_size`` or about 1e6 reservoir values (8 MB) per time step."""
        return int(self.chunk_size) if self.chunk_size else int(np.clip(1_000_000 // self.n_reservoir, 64, 2048))

    def _outside(self, u: NDArray[np.float64]) -> NDArray[np.bool_]:
        lo, hi = self.log_scale_range_
        out: NDArray[np.bool_] = (u[:, 2] < lo) | (u[:, 2] > hi)
        return out

    def predict(self, X: NDArray[np.float64], progress: bool = False) -> NDArray[np.float64]:
        """Future positions (n, horizon_steps, 2) in metres relative to each window's last point."""
        from tqdm import tqdm

        if not hasattr(self, "W_out_"):
            raise ValueError("EchoStateNetwork is not fitted: call fit(X, Y) or load a model file")
        X = np.asarray(X, dtype=float)
        _check_xy(X)
        out = np.empty((X.shape[0], self.horizon_steps_, 2))
        cs = self._chunk()
        for c0 in tqdm(
            range(0, X.shape[0], cs),
            desc="ESN predict",
            unit="chunk",
            disable=not progress,
            file=sys.stderr,
            leave=False,
        ):
            x, kin, u = self.run(X[c0 : c0 + cs])
            out[c0 : c0 + cs] = self.predict_from_state(x, kin, u)
        return out

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """Learned arrays for :mod:`gcs.predict.model_io` (sparse ``W`` as CSR parts)."""
        return {
            "W_in": self.W_in_,
            "b": self.b_,
            "W_data": self.W_.data,
            "W_indices": self.W_.indices,
            "W_indptr": self.W_.indptr,
            "W_out": self.W_out_,
            "log_scale_range": self.log_scale_range_,
            "shape": np.array([self.history_steps_, self.horizon_steps_]),
        }

    def load_arrays(self, a: Mapping[str, NDArray[Any]]) -> Self:
        """Restore the learned arrays; ``ValueError`` naming the array when one is missing or does not fit."""
        self._check_arrays(a)
        n = self.n_reservoir
        self.W_in_ = np.asarray(a["W_in"], dtype=float)
        self.b_ = np.asarray(a["b"], dtype=float)
        self.W_ = sp.csr_matrix((a["W_data"], a["W_indices"], a["W_indptr"]), shape=(n, n))
        self._build_aug()
        self.W_out_ = np.asarray(a["W_out"], dtype=float)
        self.log_scale_range_ = np.asarray(a["log_scale_range"], dtype=float)
        self.history_steps_, self.horizon_steps_ = (int(v) for v in a["shape"])
        return self

    def _check_arrays(self, a: Mapping[str, NDArray[Any]]) -> None:
        need = {"W_in", "b", "W_data", "W_indices", "W_indptr", "W_out", "log_scale_range", "shape"}
        missing = need - set(a)
        if missing:
            raise ValueError(f"ESN model is missing array(s): {', '.join(sorted(missing))}")
        n = self.n_reservoir
        if a["W_in"].shape != (n, N_INPUTS) or a["b"].shape != (n,) or a["W_indptr"].shape != (n + 1,):
            raise ValueError(
                f"reservoir arrays do not match n_reservoir={n} (W_in {a['W_in'].shape}, b {a['b'].shape})"
            )
        idx = a["W_indices"]
        if a["W_data"].shape != idx.shape or (idx.size and (idx.max() >= n or idx.min() < 0)):
            raise ValueError("sparse reservoir matrix is inconsistent")
        if a["shape"].shape != (2,):
            raise ValueError("'shape' must hold (history_steps, horizon_steps)")
        n_out = 2 * int(a["shape"][1]) if self.mode == "direct" else 2
        want = (len(self.speed_bins_mps) + 1, n + N_INPUTS + 1, n_out)
        if a["W_out"].shape != want:
            raise ValueError(
                f"W_out has shape {a['W_out'].shape}, expected {want} for N_x={n}, mode={self.mode}, "
                f"{want[0]} speed bin(s)"
            )

    # ------------------------------------------------------------------ horizon
    def output_steps(self) -> int:
        """The horizon the model was trained for (its readout's length in direct mode)."""
        return int(self.horizon_steps_)

    def ensure_horizon(self, steps: int) -> None:
        """A trained ESN keeps its horizon: callers that need more read :meth:`output_steps` and hold the last point."""


_LEAK_BLOCK = 8  # reservoir units per pass of the streaming leak (8 x 10 000 float64 sums: 640 kB, in cache)
_POOL: tuple[int, ThreadPoolExecutor] | None = None  # (the pid that made it, the pool): a forked child makes its own

_T = TypeVar("_T")
_R = TypeVar("_R")


def _cpus() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _map(fn: Callable[[_T], _R], items: list[_T]) -> list[_R]:
    """``[fn(item) ...]``, on the module's thread pool when there is more than one item."""
    global _POOL
    if len(items) <= 1:
        return [fn(i) for i in items]
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=_cpus(), thread_name_prefix="esn-stream"))
    return list(_POOL[1].map(fn, items))


def _leak_into(x: NDArray[Any], pre: NDArray[Any], keep: NDArray[Any], a: NDArray[Any]) -> None:
    """``x <- keep x + a tanh(pre)`` (``keep = 1 - a``, per unit, from the first row on), a few units at a time so
    the float64 sum stays in cache: the rounding of :meth:`EchoStateNetwork.step` (exact float64 product,
    float64 sum, one rounding to the run dtype), so the states are bit-identical to it."""
    acc = np.empty((_LEAK_BLOCK, x.shape[1]))
    for i in range(0, x.shape[0], _LEAK_BLOCK):
        j = min(i + _LEAK_BLOCK, x.shape[0])
        p, s = pre[i:j], acc[: j - i]
        np.tanh(p, out=p)
        p *= a[i:j]
        np.multiply(x[i:j], keep[i:j], out=s, dtype=np.float64)
        s += p
        x[i:j] = s


class ReservoirColumns:
    """The streaming state of many UEs for one ESN, each UE one *column* of a single ``[x; u; 1]`` buffer.

    The same maths as :meth:`EchoStateNetwork.step` followed by
    :meth:`EchoStateNetwork.predict_from_state`, laid out for 10 000 UEs a step. Why columns: the
    reservoir's sparse product ``[W | W_in | b] @ [x; u; 1]`` runs fastest as CSR times a C-ordered
    dense matrix (vectorised along the UEs), and the readout is one GEMM over the same buffer, so a step
    and a forecast cost the two products, the ``tanh`` and the final rotation, with no ``hstack``,
    transpose or dtype copy of the (UEs x N_x) state. The leak is applied in place with the same rounding as
    :meth:`EchoStateNetwork.step`, so the reservoir states are bit-identical to it; the
    float64 readout differs from it only by the summation order of the GEMM (about 1e-12 m).

    Columns follow the caller's row numbers: ``rows=None`` means all columns in order (no gather or
    scatter); otherwise the listed columns are gathered, advanced and written back.
    """

    def __init__(self, model: EchoStateNetwork) -> None:
        self.model = model
        n = model.n_reservoir
        #: rows ``[0, N_x)`` the reservoir state (run dtype), then the last input ``u`` (run dtype), then ones
        self.z = np.zeros((n + N_INPUTS + 1, 0), dtype=model.dtype)
        #: the last inputs in float64: the readout uses them at full precision, like ``features``
        self.u = np.zeros((N_INPUTS, 0))
        self._f64 = np.zeros((0, 0))  # the readout's float64 copy of ``z``, kept between calls
        #: ``float64`` (default): the readout of ``predict_from_state``, to about 1e-12 m; ``float32``: a float32
        #: GEMM on the float32 state, half the cost, forecasts within about 2e-3 m (``gcs bench predict`` measures
        #: both and their ADE)
        self.readout_dtype = "float64"
        self._W32: NDArray[Any] = np.zeros((0, 0, 0), dtype=np.float32)
        self._W32_of: NDArray[Any] | None = None  # the W_out_ that _W32 was cast from
        #: threads the reservoir step is split over (the results do not depend on it)
        self.threads = _cpus()
        self._parts_of: tuple[Any, int] | None = None  # the matrix and thread count the parts were cut for
        self._part_list: list[tuple[int, int, Any]] = []

    def __len__(self) -> int:
        return int(self.z.shape[1])

    def add(self, k: int) -> None:
        """Append ``k`` fresh UEs (zero reservoir, zero last input)."""
        z = np.zeros((self.z.shape[0], k), dtype=self.z.dtype)
        z[-1] = 1.0
        self.z = np.concatenate([self.z, z], axis=1)
        self.u = np.concatenate([self.u, np.zeros((N_INPUTS, k))], axis=1)

    def keep(self, idx: NDArray[np.int64]) -> None:
        """Keep only columns ``idx`` (in that order)."""
        self.z, self.u = np.ascontiguousarray(self.z[:, idx]), np.ascontiguousarray(self.u[:, idx])

    def states(self, rows: NDArray[np.int64] | None = None) -> tuple[NDArray[Any], NDArray[np.float64]]:
        """``(x, u)`` of the listed UEs as rows, ``(n, N_x)`` and ``(n, 4)``, the layout of ``step``."""
        z, u = (self.z, self.u) if rows is None else (self.z[:, rows], self.u[:, rows])
        return np.ascontiguousarray(z[: self.model.n_reservoir].T), np.ascontiguousarray(u.T)

    def step(self, rows: NDArray[np.int64] | None, kin: KinState, d_m: NDArray[np.float64]) -> None:
        """Advance the listed UEs by one displacement each (``kin``: their encoder state, advanced in place)."""
        m, n = self.model, self.model.n_reservoir
        u = encode(kin, d_m, m.step_s, m.ema_beta)
        z = self.z if rows is None else self.z[:, rows]
        z[n : n + N_INPUTS] = u.T
        parts = self._parts()
        # both phases split the reservoir's units across threads (numpy and scipy's sparse product release the
        # GIL); the leak overwrites x only after every part's product has read it
        pres = _map(lambda part: part[2] @ z, parts)  # (units, UEs) each, C order: CSR x C-ordered dense
        a = m._leak[:, None]
        keep = 1.0 - a  # the run dtype, as in ``step``
        _map(
            lambda job: _leak_into(z[job[0][0] : job[0][1]], job[1], keep[job[0][0] :], a[job[0][0] :]),
            [*zip(parts, pres)],
        )
        if rows is None:
            self.u[:] = u.T
        else:
            self.z[:, rows] = z
            self.u[:, rows] = u.T

    def _parts(self) -> list[tuple[int, int, Any]]:
        """``(first unit, end unit, rows of [W | W_in | b])`` per thread, cut at multiples of the leak block."""
        A = self.model._W_aug
        if self._parts_of is None or self._parts_of[0] is not A or self._parts_of[1] != self.threads:
            n = A.shape[0]
            k = max(1, min(self.threads, -(-n // _LEAK_BLOCK)))
            cuts = [min(n, round(n * i / k / _LEAK_BLOCK) * _LEAK_BLOCK) for i in range(k)] + [n]
            self._part_list = [(a, b, A[a:b]) for a, b in itertools.pairwise(cuts) if b > a]
            self._parts_of = (A, self.threads)
        return self._part_list

    def predict(
        self, rows: NDArray[np.int64] | None, kin: KinState, origin_m: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """:meth:`EchoStateNetwork.predict_from_state` for the listed UEs (``kin`` theirs), plus ``origin_m`` (n, 2).

        Direct mode: one float64 GEMM for the whole horizon, then the gate and the rotation out of the body
        frame as one complex product in place, and the constant-velocity base added in the world frame
        (``k v``, equal to ``from_body(cv_body)`` up to rounding, so the body-frame base never exists).
        """
        m = self.model
        if m.mode != "direct":
            x, u = self.states(rows)
            rel = m.predict_from_state(x.astype(float), kin, u)  # float64 x: the rounding of the row layout
            return rel if origin_m is None else rel + origin_m[:, None, :]
        z = self.z if rows is None else self.z[:, rows]
        u = self.u if rows is None else self.u[:, rows]
        H = m.horizon_steps_
        if self.readout_dtype == "float32" and z.dtype == np.float32:
            f: NDArray[Any] = z  # the buffer as it is: x and u in float32
            if self._W32_of is not m.W_out_:
                self._W32, self._W32_of = m.W_out_.astype(np.float32), m.W_out_
            W_out: NDArray[Any] = self._W32
        else:
            if self._f64.shape != z.shape:
                self._f64 = np.empty(z.shape)
            f = self._f64
            np.copyto(f[:-1], z[:-1])  # x in float64 (u is overwritten below at full precision)
            f[m.n_reservoir : m.n_reservoir + N_INPUTS] = u
            f[-1] = 1.0
            W_out = m.W_out_
        if W_out.shape[0] == 1:
            r = np.asarray(f.T @ W_out[0], dtype=float)  # (n, 2 H): the whole horizon in one product
        else:
            bins = m._bins(u[2])
            r = np.empty((z.shape[1], W_out.shape[2]))
            for b in range(W_out.shape[0]):
                sel = np.flatnonzero(bins == b)
                if sel.size:
                    r[sel] = f[:, sel].T @ W_out[b]
        h, _, scale = frame(kin)
        outside = m._outside(u.T) if m.gate else np.zeros(z.shape[1], dtype=bool)
        # from_body(body) = S (b_x h + b_y h_perp) is the complex product (b_x + i b_y) * S (h_x + i h_y): the
        # readout's interleaved (x, y) pairs are viewed as complex numbers, rotated, scaled and gated in place
        rot = np.where(outside, 0.0, scale) * (h[:, 0] + 1j * h[:, 1])
        c = np.ones(z.shape[1]) if m.residual else outside.astype(float)  # how much constant velocity
        out = r.view(np.complex128)  # (n, H) of x + i y
        out *= rot[:, None]
        base = np.multiply.outer(c * (kin.v[:, 0] + 1j * kin.v[:, 1]), np.arange(1.0, H + 1.0))  # k v
        if origin_m is not None:
            base += (origin_m[:, 0] + 1j * origin_m[:, 1])[:, None]
        out += base
        pos: NDArray[np.float64] = r.reshape(-1, H, 2)
        return pos


def _from_spec(arg: str, horizon_steps: int) -> EchoStateNetwork:
    from gcs.predict.model_io import DEFAULT_ESN, load_model

    model = load_model(arg or DEFAULT_ESN, expect_kind="esn")[0]
    assert isinstance(model, EchoStateNetwork)
    return model


PREDICTOR_KINDS = (
    PredictorKind(
        "esn",
        EchoStateNetwork,
        "Echo State Network from a model file (plain 'esn': the shipped synthetic-trained model)",
        "esn[:PATH.npz]",
        _from_spec,
        styles={"esn": {"color": "tab:blue", "ls": "--"}},
    ),
)
