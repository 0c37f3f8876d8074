"""Model files (``.npz``, never pickle) and the one factory the controller calls, :func:`load_predictor`.

A file holds ``kind`` (``esn``, ``cv``, ``last``, ``kalman``), ``format``,
``params`` (JSON of the constructor arguments), ``meta`` (JSON: training users,
data summary) and the learned arrays. Wrong kind, missing arrays or shapes
that do not match the parameters are an :class:`InputError` naming the file.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gcs.errors import InputError
from gcs.predict.baselines import BASELINES
from gcs.predict.esn import EchoStateNetwork
from gcs.predict.kinematics import N_INPUTS

FORMAT = "uavbs-gcs-predictor/1"
#: Small ESN (N_x=200, 0.7 MB) trained on SYNTHETIC mobility only (``gcs.data.synthetic``), for demos and the
#: controller's default; retrain on real traces for real use (docs/prediction.md).
DEFAULT_ESN = Path(__file__).resolve().parent / "models" / "esn-synthetic.npz"
KINDS = {"esn": EchoStateNetwork, **BASELINES}


def save_model(model: Any, path: str | Path, meta: dict | None = None) -> None:
    """Write a fitted predictor to ``path`` (.npz)."""
    arrays = {f"a_{k}": np.asarray(v) for k, v in model.state_arrays().items()}
    np.savez_compressed(
        Path(path),
        kind=np.array(model.kind),
        format=np.array(FORMAT),
        params=np.array(json.dumps(model.get_params())),
        meta=np.array(json.dumps(meta or {})),
        **arrays,
    )


def _check_esn_shapes(m: EchoStateNetwork, a: dict[str, np.ndarray], where: str) -> None:
    n = m.n_reservoir
    if a["W_in"].shape != (n, N_INPUTS) or a["b"].shape != (n,) or a["W_indptr"].shape != (n + 1,):
        raise InputError(
            f"{where}: reservoir arrays do not match n_reservoir={n} (W_in {a['W_in'].shape}, b {a['b'].shape})"
        )
    if a["W_data"].shape != a["W_indices"].shape or (
        a["W_indices"].size and (a["W_indices"].max() >= n or a["W_indices"].min() < 0)
    ):
        raise InputError(f"{where}: sparse reservoir matrix is inconsistent")
    if a["shape"].shape != (2,):
        raise InputError(f"{where}: 'shape' must hold (history_steps, horizon_steps)")
    n_out = 2 * int(a["shape"][1]) if m.mode == "direct" else 2
    want = (len(m.speed_bins_mps) + 1, n + N_INPUTS + 1, n_out)
    if a["W_out"].shape != want:
        raise InputError(
            f"{where}: W_out has shape {a['W_out'].shape}, expected {want} for N_x={n}, mode={m.mode}, "
            f"{want[0]} speed bin(s)"
        )


def load_model(path: str | Path, expect_kind: str | None = None) -> tuple[Any, dict]:
    """Read a predictor and its ``meta`` from ``path``; clear :class:`InputError` on any problem."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError as err:
        raise InputError(f"{path}: no such model file") from err
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise InputError(f"{path}: not a model file (.npz): {err}") from err
    for key in ("kind", "format", "params"):
        if key not in data:
            raise InputError(f"{path}: not a uavbs-gcs model file (missing '{key}')")
    kind, fmt = str(data["kind"]), str(data["format"])
    if fmt != FORMAT:
        raise InputError(f"{path}: unsupported model format {fmt!r} (expected {FORMAT!r})")
    if kind not in KINDS:
        raise InputError(f"{path}: unknown model kind {kind!r} (known: {', '.join(KINDS)})")
    if expect_kind and kind != expect_kind:
        raise InputError(f"{path}: model kind is {kind!r}, expected {expect_kind!r}")
    try:
        params = json.loads(str(data["params"]))
        meta = json.loads(str(data.get("meta", "{}")))
        model = KINDS[kind](**params)
    except (json.JSONDecodeError, TypeError, ValueError) as err:
        raise InputError(f"{path}: bad model parameters: {err}") from err
    arrays = {k[2:]: v for k, v in data.items() if k.startswith("a_")}
    if kind == "esn":
        need = {"W_in", "b", "W_data", "W_indices", "W_indptr", "W_out", "log_scale_range", "shape"}
        missing = need - set(arrays)
        if missing:
            raise InputError(f"{path}: ESN model is missing array(s): {', '.join(sorted(missing))}")
        _check_esn_shapes(model, arrays, str(path))
    model.load_arrays(arrays)
    return model, meta


def load_predictor(spec: str) -> Any:
    """The controller's factory: ``"cv"``, ``"cv:WINDOW"``, ``"last"``, ``"kalman"``, ``"esn"`` (the shipped synthetic
    model :data:`DEFAULT_ESN`), ``"esn:PATH.npz"`` or ``"PATH.npz"``. Unknown specs and bad files are an :class:`InputError`."""
    spec = str(spec).strip()
    name, _, arg = spec.partition(":")
    if name == "cv":
        try:
            return BASELINES["cv"](window_steps=int(arg) if arg else 10)
        except ValueError as err:
            raise InputError(f"predictor spec {spec!r}: window must be an integer number of steps") from err
    if name in ("last", "kalman") and not arg:
        return BASELINES[name]()
    if name == "esn":
        return load_model(arg or DEFAULT_ESN, expect_kind="esn")[0]
    if spec.endswith(".npz"):
        return load_model(spec)[0]
    raise InputError(
        f"unknown predictor spec {spec!r} (use cv, cv:WINDOW, last, kalman, esn, esn:PATH.npz or PATH.npz)"
    )
