"""The contract every trajectory predictor implements, and how a predictor module declares itself.

A predictor is a scikit-learn-style estimator (hyper-parameters in ``__init__``,
learned state in ``*_`` attributes) over windows in local metres:

* ``fit(X, Y)``: ``X`` (n_windows, history_steps, 2), ``Y`` (n_windows, horizon_steps, 2),
  both relative to each window's last history point (x east, y north); returns ``self``;
* ``predict(X)``: ``X`` as above, returns (n_windows, :meth:`Predictor.output_steps`, 2)
  in the same relative frame, one row per future step of ``step_s`` seconds;
* ``get_params()`` / ``state_arrays()`` / ``load_arrays()``: what a ``.npz`` model file holds
  (:mod:`gcs.predict.model_io`); ``load_arrays`` raises ``ValueError`` when the arrays do
  not fit the parameters, and the file reader turns that into a one-line error naming the file.

A module of :mod:`gcs.predict` that defines ``PREDICTOR_KINDS`` (a tuple of
:class:`PredictorKind`) is found by :mod:`gcs.predict.registry`: adding a
predictor is that one module plus its test; the factory, the ``gcs predict``
commands, the evaluation baselines, the controller and the plots read the registry.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from gcs.predict.kinematics import KinState

Array = NDArray[np.float64]


@runtime_checkable
class Predictor(Protocol):
    """``fit(X, Y) -> self`` and ``predict(X) -> (n, output_steps(), 2)``, relative local metres (module docstring)."""

    kind: str

    def get_params(self) -> dict[str, Any]: ...

    def set_params(self, **params: Any) -> Self: ...

    def fit(self, X: Array, Y: Array, progress: bool = False) -> Self: ...

    def predict(self, X: Array, progress: bool = False) -> Array: ...

    def output_steps(self) -> int:
        """How many future steps :meth:`predict` returns."""
        ...

    def ensure_horizon(self, steps: int) -> None:
        """Predict at least ``steps`` steps if the model can (an extrapolating baseline always can);
        a model trained for a fixed horizon keeps it, and callers read :meth:`output_steps`."""
        ...

    def state_arrays(self) -> dict[str, NDArray[Any]]: ...

    def load_arrays(self, a: Mapping[str, NDArray[Any]]) -> Self: ...


@runtime_checkable
class StatefulPredictor(Predictor, Protocol):
    """A predictor whose per-UE state can advance one fix at a time (the ESN's reservoir and encoder).

    :class:`gcs.predict.streaming.StreamingPredictor` uses these three calls instead of
    re-running a history buffer; ``predict_from_state`` must equal ``predict`` on the same fixes.
    """

    normalise: bool

    def init_state(self, n: int) -> tuple[Array, KinState, Array]: ...

    def step(self, x: Array, kin: KinState, d_m: Array) -> tuple[Array, Array]: ...

    def predict_from_state(self, x: Array, kin: KinState, u: Array, horizon_steps: int | None = None) -> Array: ...


class ColumnState(Protocol):
    """Per-UE state held by the model itself, one column per UE, for :class:`gcs.predict.streaming.StreamingPredictor`.

    ``rows`` are the stream's row numbers of the UEs; None means all of them in order, so the state is
    advanced and read in place. ``step`` and ``predict`` equal the predictor's ``step`` and
    ``predict_from_state`` on those rows.
    """

    def add(self, k: int) -> None: ...

    def keep(self, idx: NDArray[np.int64]) -> None: ...

    def step(self, rows: NDArray[np.int64] | None, kin: KinState, d_m: Array) -> None: ...

    def predict(self, rows: NDArray[np.int64] | None, kin: KinState, origin_m: Array | None = None) -> Array: ...


@runtime_checkable
class ColumnStreamable(Protocol):
    """A predictor that lays out its own streaming state (:class:`ColumnState`), or None when it cannot."""

    def stream_columns(self) -> ColumnState | None: ...


@dataclass(frozen=True)
class PredictorKind:
    """One registered predictor kind.

    ``name`` is both the spec prefix (``name`` or ``name:ARG`` in the fleet file and on the
    command line) and the ``kind`` stored in model files. ``from_spec(arg, horizon_steps)``
    builds a ready-to-predict model from a spec (for the ESN: loads a file). ``cls`` is
    rebuilt from a file's ``params``. ``train_params`` are the constructor overrides
    ``gcs predict train --model NAME`` starts from; ``baselines`` are the named variants
    every evaluation includes (``name -> factory(horizon_steps)``), ``plotted`` those of
    them drawn next to the evaluated model, ``styles`` their matplotlib line styles.
    """

    name: str
    cls: Callable[..., Predictor]
    summary: str
    spec_help: str
    from_spec: Callable[[str, int], Predictor]
    train_params: Mapping[str, Any] = field(default_factory=dict)
    baselines: Mapping[str, Callable[[int], Predictor]] = field(default_factory=dict)
    plotted: tuple[str, ...] = ()
    styles: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    ablates: tuple[str, ...] = ()
    from_model: Callable[[Predictor], Predictor] | None = None
