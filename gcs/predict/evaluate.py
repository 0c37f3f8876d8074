"""Side-by-side evaluation of predictors on windows, including leave-users-out cross-validation.

The JSON shape (``gcs predict eval --json``)::

    {"windows": int, "models": {NAME: {"ade_m", "fde_m", "rmse_deg", "rmse_m",
        "by_horizon": {"1min": {...}, "2.5min": {...}, "5min": {...}},
        "by_speed": {"slow": {...}, "fast": {...}}, "by_user": {USER: {...}}}}}

``rmse_*`` is the paper's weighted eq. 3 (:func:`gcs.predict.metrics.turn_weights`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.data.windows import Windows
from gcs.predict import registry
from gcs.predict.metrics import ade_m, fde_m, speed_class, turn_weights, weighted_rmse
from gcs.predict.protocol import Predictor

HORIZONS_MIN = (1.0, 2.5, 5.0)


def default_baselines(horizon_steps: int = 100) -> dict[str, Predictor]:
    """The baselines every evaluation includes: each registered kind's ``baselines`` (:mod:`gcs.predict.registry`)."""
    return registry.baselines(horizon_steps)


def _hkey(minutes: float) -> str:
    return f"{minutes:g}min"


def _block(
    pred: NDArray[Any],
    w: Windows,
    wts: NDArray[Any],
    pred_deg: NDArray[Any],
    true_deg: NDArray[Any],
    horizons: dict[str, int],
) -> dict[str, Any]:
    true = w.Y_m
    out: dict[str, Any] = {
        "windows": int(len(w)),
        "ade_m": ade_m(pred, true),
        "fde_m": fde_m(pred, true),
        "rmse_m": weighted_rmse(pred, true, wts),
        "rmse_deg": weighted_rmse(pred_deg, true_deg, wts),
    }
    out["by_horizon"] = {
        k: {
            "ade_m": ade_m(pred, true, h),
            "fde_m": fde_m(pred, true, h),
            "rmse_m": weighted_rmse(pred[:, :h], true[:, :h], wts[:, :h]),
            "rmse_deg": weighted_rmse(pred_deg[:, :h], true_deg[:, :h], wts[:, :h]),
        }
        for k, h in horizons.items()
    }
    return out


def evaluate_predictions(preds: dict[str, NDArray[Any]], w: Windows, per_user: bool = True) -> dict[str, Any]:
    """Metrics of precomputed predictions ``preds[name]`` (n, horizon, 2) against ``w.Y_m``."""
    F = w.Y_m.shape[1]
    horizons = {_hkey(m): min(F, int(round(m * 60.0 / w.step_s))) for m in HORIZONS_MIN}
    wts = turn_weights(w.X_m, w.Y_m)
    true_deg = w.to_latlon(w.Y_m)
    classes = speed_class(w.X_m, w.step_s)
    result: dict[str, Any] = {
        "windows": int(len(w)),
        "slow_fraction": float(np.mean(classes == "slow")) if len(w) else 0.0,
        "models": {},
    }
    for name, pred in preds.items():
        pred_deg = w.to_latlon(pred)
        m = _block(pred, w, wts, pred_deg, true_deg, horizons)
        m["by_speed"] = {}
        for cls in ("slow", "fast"):
            sel = classes == cls
            if sel.any():
                b = _block(pred[sel], w.subset(sel), wts[sel], pred_deg[sel], true_deg[sel], horizons)
                m["by_speed"][cls] = b
        if per_user:
            m["by_user"] = {}
            for u in sorted(set(w.ue_id.tolist())):
                sel = w.ue_id == u
                e = np.linalg.norm(pred[sel] - w.Y_m[sel], axis=-1)
                m["by_user"][u] = {"windows": int(sel.sum()), "ade_m": float(e.mean()), "fde_m": float(e[:, -1].mean())}
        result["models"][name] = m
    return result


def evaluate(models: dict[str, Any], w: Windows, progress: bool = False) -> dict[str, Any]:
    """Predict with each (fitted) model on ``w`` and score them side by side."""
    return evaluate_predictions({k: m.predict(w.X_m, progress=progress) for k, m in models.items()}, w)


def user_folds(users: list[str], n_folds: int | None = None) -> list[list[str]]:
    """Leave-one-user-out (``n_folds=None``) or ``n_folds`` interleaved groups of sorted users."""
    users = sorted(set(users))
    k = len(users) if n_folds is None else max(2, min(n_folds, len(users)))
    return [users[i::k] for i in range(k)]


def leave_users_out(
    make_models: Callable[[], dict[str, Any]], w: Windows, folds: list[list[str]], progress: bool = False
) -> dict[str, Any]:
    """Fit fresh models on all users but a fold, predict that fold; score the pooled held-out predictions.

    Every window is predicted by a model that never saw its user. The result has
    the :func:`evaluate_predictions` shape plus ``folds`` (the held-out users of each fold).
    """
    from tqdm import tqdm

    preds: dict[str, NDArray[Any]] = {}
    for fold in tqdm(folds, desc="leave-users-out", unit="fold", disable=not progress, file=sys.stderr):
        test = np.isin(w.ue_id, fold)
        if not test.any() or test.all():
            continue
        train = w.subset(~test)
        for name, model in make_models().items():
            model.fit(train.X_m, train.Y_m, progress=progress)
            p = model.predict(w.X_m[test], progress=progress)
            preds.setdefault(name, np.zeros_like(w.Y_m))[test] = p
    covered = np.isin(w.ue_id, [u for f in folds for u in f])
    res = evaluate_predictions({k: v[covered] for k, v in preds.items()}, w.subset(covered))
    res["folds"] = folds
    return res
