"""The reservoir ablation: the ESN's readout on a delay line of the same normalised inputs, no reservoir.

Does the reservoir add anything? This model keeps everything of
:class:`~gcs.predict.esn.EchoStateNetwork` except the reservoir: the same causal heading- and
speed-normalised inputs (:mod:`gcs.predict.kinematics`), the same targets (body frame, residual over
the EMA extrapolation), the same ``S**2`` row weights, ridge, speed bins and gate. Where the ESN's
readout sees the reservoir state ``x(t)`` (a nonlinear fading memory of the inputs), this one sees the
last ``lags`` inputs themselves, ``[u(t), u(t-1), ..., u(t-lags+1)]``: a linear memory of the same
information. ``gcs predict eval`` fits it on the ESN model's own training users and reports it beside
the ESN (docs/prediction.md, "Reservoir ablation").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from gcs.predict.esn import EchoStateNetwork
from gcs.predict.kinematics import N_INPUTS, KinState, encode, encode_sequence
from gcs.predict.protocol import Predictor, PredictorKind

Array = NDArray[np.float64]


class DelayLineReadout(EchoStateNetwork):
    """Ridge readout on the last ``lags`` normalised inputs (the ESN without its reservoir); direct mode only."""

    kind = "ridge"

    def __init__(self, lags: int = 30, **esn_params: Any) -> None:
        esn_params.pop("n_reservoir", None)
        super().__init__(n_reservoir=N_INPUTS * lags, **esn_params)
        self.lags = lags

    def get_params(self) -> dict[str, Any]:
        return {**super().get_params(), "lags": self.lags}

    @classmethod
    def like(cls, model: Predictor) -> DelayLineReadout:
        """The ablation of a fitted ESN: its normalisation, targets, ridge and bins, no reservoir."""
        keep = {"ridge", "ema_beta", "residual", "gate", "step_s", "weight_power", "speed_bins_mps", "normalise"}
        return cls(**{k: v for k, v in model.get_params().items() if k in keep})

    def init_reservoir(self) -> None:
        """Nothing to draw: the 'state' is the delay line."""
        if self.mode != "direct":
            raise ValueError("the delay-line ablation has the direct readout only")
        self._validate()

    def _build_aug(self) -> None:
        return None

    def run(self, X: Array, keep_every: int = 0, keep_from: int = 0) -> Any:
        """``(x, kin, u)`` after each window: ``x`` the last ``lags`` inputs, newest first, zero before the start."""
        if keep_every:
            raise ValueError("the delay-line ablation has the direct readout only")
        U, _, _, kin = encode_sequence(np.diff(X, axis=1), self.step_s, self.ema_beta, self.normalise)
        lagged = np.zeros((X.shape[0], self.lags, N_INPUTS))
        k = min(self.lags, U.shape[1])
        lagged[:, :k] = U[:, ::-1][:, :k]
        u = U[:, -1].copy() if U.shape[1] else np.zeros((X.shape[0], N_INPUTS))
        return lagged.reshape(X.shape[0], -1), kin, u

    def step(self, x: Array, kin: KinState, d_m: Array) -> tuple[Array, Array]:
        u = encode(kin, d_m, self.step_s, self.ema_beta)
        return np.hstack([u, x[:, :-N_INPUTS]]), u

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "W_out": self.W_out_,
            "log_scale_range": self.log_scale_range_,
            "shape": np.array([self.history_steps_, self.horizon_steps_]),
        }

    def _check_arrays(self, a: Mapping[str, NDArray[Any]]) -> None:
        missing = {"W_out", "log_scale_range", "shape"} - set(a)
        if missing:
            raise ValueError(f"ridge model is missing array(s): {', '.join(sorted(missing))}")
        want = (len(self.speed_bins_mps) + 1, self.n_reservoir + N_INPUTS + 1, 2 * int(a["shape"][1]))
        if a["W_out"].shape != want:
            raise ValueError(f"W_out has shape {a['W_out'].shape}, expected {want} for lags={self.lags}")

    def load_arrays(self, a: Mapping[str, NDArray[Any]]) -> Self:
        self._check_arrays(a)
        self.W_out_ = np.asarray(a["W_out"], dtype=float)
        self.log_scale_range_ = np.asarray(a["log_scale_range"], dtype=float)
        self.history_steps_, self.horizon_steps_ = (int(v) for v in a["shape"])
        return self


def _from_spec(arg: str, horizon_steps: int) -> DelayLineReadout:
    from gcs.predict.model_io import load_model

    if not arg:
        raise ValueError("ridge needs a model file: ridge:PATH.npz (gcs predict train --model ridge)")
    model = load_model(arg, expect_kind="ridge")[0]
    assert isinstance(model, DelayLineReadout)
    return model


PREDICTOR_KINDS = (
    PredictorKind(
        "ridge",
        DelayLineReadout,
        "ablation: the ESN's readout on the last LAGS normalised inputs, no reservoir",
        "ridge:PATH.npz",
        _from_spec,
        ablates=("esn",),
        from_model=DelayLineReadout.like,
        styles={"ridge": {"color": "tab:purple", "ls": "-."}},
    ),
)
