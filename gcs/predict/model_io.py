"""Model files (``.npz``, never pickle) and the one factory the controller calls, :func:`load_predictor`.

A file holds ``kind`` (a registered kind: :mod:`gcs.predict.registry`), ``format``,
``params`` (JSON of the constructor arguments), ``meta`` (JSON: training users,
data summary) and the learned arrays. A wrong kind, missing arrays, shapes that
do not match the parameters, non-finite weights, or members that would
decompress to more than :data:`MAX_UNCOMPRESSED_BYTES` are an :class:`InputError`
naming the file; nothing is decompressed before the sizes are checked.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.errors import InputError
from gcs.predict import registry
from gcs.predict.protocol import Predictor

FORMAT = "uavbs-gcs-predictor/1"
#: Small ESN (N_x=200, 0.7 MB) trained on SYNTHETIC mobility only (``gcs.data.synthetic``), for demos and the
#: controller's default; retrain on real traces for real use (docs/prediction.md).
DEFAULT_ESN = Path(__file__).resolve().parent / "models" / "esn-synthetic.npz"
#: Largest total a model file may decompress to. An N_x = 5000 ESN with three speed bins is ~25 MB.
MAX_UNCOMPRESSED_BYTES = 512 * 2**20


def save_model(model: Predictor, path: str | Path, meta: dict[str, Any] | None = None) -> None:
    """Write a fitted predictor to ``path`` (.npz)."""
    arrays: dict[str, NDArray[Any]] = {f"a_{k}": np.asarray(v) for k, v in model.state_arrays().items()}
    arrays["kind"] = np.array(model.kind)
    arrays["format"] = np.array(FORMAT)
    arrays["params"] = np.array(json.dumps(model.get_params()))
    arrays["meta"] = np.array(json.dumps(meta or {}))
    np.savez_compressed(Path(path), **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle


def _check_sizes(path: Path) -> None:
    """Refuse a zip bomb from the member headers alone (zipfile never inflates past the declared size)."""
    try:
        with zipfile.ZipFile(path) as zf:
            total = sum(info.file_size for info in zf.infolist())
    except FileNotFoundError as err:
        raise InputError(f"{path}: no such model file") from err
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as err:
        raise InputError(f"{path}: not a model file (.npz): {err}") from err
    if total > MAX_UNCOMPRESSED_BYTES:
        raise InputError(
            f"{path}: members decompress to {total / 2**20:.0f} MiB, more than the "
            f"{MAX_UNCOMPRESSED_BYTES / 2**20:.0f} MiB a model may hold: refused"
        )


def _read(path: Path) -> dict[str, NDArray[Any]]:
    _check_sizes(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise InputError(f"{path}: not a model file (.npz): {err}") from err


def load_model(path: str | Path, expect_kind: str | None = None) -> tuple[Predictor, dict[str, Any]]:
    """Read a predictor and its ``meta`` from ``path``; clear :class:`InputError` on any problem."""
    path = Path(path)
    data = _read(path)
    for key in ("kind", "format", "params"):
        if key not in data:
            raise InputError(f"{path}: not a uavbs-gcs model file (missing '{key}')")
    kind, fmt = str(data["kind"]), str(data["format"])
    if fmt != FORMAT:
        raise InputError(f"{path}: unsupported model format {fmt!r} (expected {FORMAT!r})")
    entry = registry.get(kind)
    if entry is None:
        raise InputError(f"{path}: unknown model kind {kind!r} (known: {', '.join(registry.names())})")
    if expect_kind and kind != expect_kind:
        raise InputError(f"{path}: model kind is {kind!r}, expected {expect_kind!r}")
    try:
        params = json.loads(str(data["params"]))
        meta = json.loads(str(data.get("meta", "{}")))
        model = entry.cls(**params)
    except (json.JSONDecodeError, TypeError, ValueError) as err:
        raise InputError(f"{path}: bad model parameters: {err}") from err
    arrays = {k[2:]: v for k, v in data.items() if k.startswith("a_")}
    for name, a in arrays.items():
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise InputError(f"{path}: array {name!r} holds {int((~np.isfinite(a)).sum())} NaN/infinite value(s)")
    try:
        model.load_arrays(arrays)
    except (ValueError, KeyError) as err:
        raise InputError(f"{path}: {err}") from err
    return model, meta


def load_predictor(spec: str, horizon_steps: int = 100) -> Predictor:
    """The one factory: a registered spec (``registry.spec_help()``: ``cv``, ``cv:WINDOW``, ``last``, ``kalman``,
    ``esn`` = the shipped synthetic model :data:`DEFAULT_ESN`, ``esn:PATH.npz``, ...) or ``PATH.npz``.

    ``horizon_steps`` is what an extrapolating baseline predicts; a file model keeps its own.
    Unknown specs and bad files are an :class:`InputError`."""
    spec = str(spec).strip()
    name, _, arg = spec.partition(":")
    entry = registry.get(name)
    if entry is not None:
        try:
            return entry.from_spec(arg, horizon_steps)
        except ValueError as err:
            raise InputError(f"predictor spec {spec!r}: {err}") from err
    if spec.endswith(".npz"):
        return load_model(spec)[0]
    raise InputError(f"unknown predictor spec {spec!r} (use {registry.spec_help()} or PATH.npz)")
