"""From a collected window of UE fixes to the positions the placement plans for (pure).

Which predicted positions feed the placement: **each UE's predicted position at
mid-period** (``lead_s = T/2`` after the decision). The UAV-BSs arrive early in
the period and serve until the next decision; for a UE moving steadily, the
mid-period point minimises the largest miss over the period, and it keeps one
point per UE, so the placement's capacity (users per UAV-BS) still counts
users rather than trajectory samples. Feeding *all* predicted points of the
period would weight fast UEs by their path length and break that count.

The window is sampled every ``sample_interval_s`` (lambda); the predictor runs
on its own clock ``prediction.step_s``, which must be a whole multiple of
lambda. A window shorter than ``prediction.history_s`` is padded at the start
with the first sample (standing still), the least-surprise guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import Fleet
from ..errors import InputError
from ..feed.base import Window
from ..geo import LocalFrame
from ..predict.protocol import Predictor


@dataclass(frozen=True)
class Prediction:
    ue_ids: tuple[str, ...]
    current_latlon: NDArray[np.float64]  # (N, 2) at the decision time
    predicted_latlon: NDArray[np.float64]  # (N, 2) at decision + lead_s
    lead_s: float
    mean_shift_m: float  # mean distance current -> predicted

    def summary(self) -> dict[str, Any]:
        return {"n_ues": len(self.ue_ids), "lead_s": self.lead_s, "mean_shift_m": round(self.mean_shift_m, 2)}


def step_ratio(fleet: Fleet) -> int:
    """How many lambda samples make one predictor step; an :class:`InputError` if not a whole number."""
    r = fleet.prediction.step_s / fleet.sample_interval_s
    k = int(round(r))
    if k < 1 or abs(r - k) > 1e-6:
        raise InputError(
            f"prediction.step_s ({fleet.prediction.step_s:g}) must be a whole multiple of sample_interval_s ({fleet.sample_interval_s:g})"
        )
    return k


def lead_s(fleet: Fleet) -> float:
    return fleet.period_s / 2.0


def prepare_model(model: Predictor, fleet: Fleet) -> Predictor:
    """Give an extrapolating model enough horizon for the lead (a fixed-horizon model keeps its own)."""
    model.ensure_horizon(max(1, int(math.ceil(lead_s(fleet) / fleet.prediction.step_s))))
    return model


def predict_window(model: Predictor, window: Window, fleet: Fleet, frame: LocalFrame) -> Prediction:
    """Predicted mid-period position of every present UE of ``window``."""
    w = window.filled()
    n = w.n_ues
    cur = np.column_stack([w.lat[:, -1], w.lon[:, -1]]) if n else np.zeros((0, 2))
    lead = lead_s(fleet)
    if n == 0 or w.n_steps == 0:
        return Prediction(w.ue_ids, cur, cur.copy(), lead, 0.0)
    k = step_ratio(fleet)
    idx = np.arange(w.n_steps - 1, -1, -k)[::-1]  # subsample on the predictor clock, ending at the last sample
    x, y = frame.to_xy(w.lat[:, idx], w.lon[:, idx])
    X = np.stack([x, y], axis=-1)  # (n, steps, 2) metres
    hist = max(2, int(round(fleet.prediction.history_s / fleet.prediction.step_s)))
    if X.shape[1] < hist:
        X = np.concatenate([np.repeat(X[:, :1], hist - X.shape[1], axis=1), X], axis=1)
    X = X[:, -hist:]
    last = X[:, -1:, :]
    rel = np.asarray(model.predict(X - last), dtype=float)
    step = int(np.clip(round(lead / fleet.prediction.step_s) - 1, 0, rel.shape[1] - 1))
    p = rel[:, step, :] + last[:, 0, :]
    plat, plon = frame.to_latlon(p[:, 0], p[:, 1])
    pred = np.column_stack([np.ravel(plat), np.ravel(plon)])
    shift = float(np.mean(np.hypot(rel[:, step, 0], rel[:, step, 1])))
    return Prediction(w.ue_ids, cur, pred, (step + 1) * fleet.prediction.step_s, shift)
