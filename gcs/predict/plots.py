"""Figures (matplotlib, imported lazily: the optional ``plot`` extra).

* :func:`plot_lonlat` - predicted vs actual longitude and latitude over the horizon (paper Figs. 5-6);
* :func:`plot_track` - a map-style track: history, actual future, predictions (local metres);
* :func:`plot_error_curves` - mean error vs look-ahead for every model;
* :func:`plot_size_study` - error vs reservoir size N_x (paper Figs. 7-8).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.data.windows import Windows
from gcs.errors import InputError
from gcs.predict import registry


def _style(name: str) -> dict[str, str]:
    """The registered line style of a predictor (:attr:`PredictorKind.styles`); matplotlib's default otherwise."""
    styles = registry.styles()
    return styles.get(name, styles.get(name.split("-")[0], {}))


def _plt() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise InputError("plotting needs matplotlib: pip install 'uavbs-gcs[plot]'") from err
    return plt


def plot_lonlat(w: Windows, preds: dict[str, NDArray[Any]], index: int, path: str | Path) -> None:
    """Two panels (longitude, latitude) vs prediction step for window ``index``."""
    plt = _plt()
    true = w.to_latlon(w.Y_m[index : index + 1])[0]
    steps = np.arange(1, true.shape[0] + 1)
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    for ax, col, label in ((axes[0], 1, "longitude (deg)"), (axes[1], 0, "latitude (deg)")):
        ax.plot(steps, true[:, col], color="tab:red", lw=2, label="actual")
        for name, p in preds.items():
            ax.plot(steps, w.to_latlon(p[index : index + 1])[0][:, col], label=name, **_style(name))
        ax.set_ylabel(label)
        ax.ticklabel_format(useOffset=False)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel(f"prediction step ({w.step_s:g} s)")
    axes[0].set_title(f"UE {w.ue_id[index]}: next {true.shape[0]} steps")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_track(w: Windows, preds: dict[str, NDArray[Any]], index: int, path: str | Path) -> None:
    """Map-style plot in local metres (east/north) of one window."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    X, Y = w.X_m[index], w.Y_m[index]
    ax.plot(X[:, 0], X[:, 1], color="black", lw=1, label="history (15 min)")
    ax.plot(Y[:, 0], Y[:, 1], color="tab:red", ls=":", lw=2, label="actual (5 min)")
    for name, p in preds.items():
        ax.plot(p[index, :, 0], p[index, :, 1], label=name, **_style(name))
    ax.plot([0], [0], "ko", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_error_curves(w: Windows, preds: dict[str, NDArray[Any]], path: str | Path, title: str = "") -> None:
    """Mean Euclidean error (m) vs look-ahead time for every model."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    t_min = np.arange(1, w.Y_m.shape[1] + 1) * w.step_s / 60.0
    for name, p in preds.items():
        ax.plot(t_min, np.linalg.norm(p - w.Y_m, axis=-1).mean(axis=0), label=name, **_style(name))
    ax.set_xlabel("look-ahead (min)")
    ax.set_ylabel("mean error (m)")
    ax.set_title(title or f"{len(w)} windows")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_size_study(study: dict[str, Any], path: str | Path) -> None:
    """ADE (m) and eq. 3 RMSE (deg) vs N_x from a ``gcs predict study --json`` result; baselines as lines."""
    plt = _plt()
    sizes = [int(s) for s in study["sizes"]]
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, key, label in ((axes[0], "ade_m", "ADE over 5 min (m)"), (axes[1], "rmse_deg", "weighted RMSE (deg)")):
        ax.plot(sizes, [study["esn"][str(s)][key] for s in sizes], "o-", color="tab:blue", label="esn")
        for name, m in study.get("baselines", {}).items():
            ax.axhline(m[key], label=name, **_style(name))
        ax.set_xlabel("reservoir size N_x")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
