"""Hyper-parameter search for the ESN on training users only (inner leave-users-out folds).

Random search over spectral radius, leak rate, input scaling and the EMA rate
of the kinematic encoder; for each draw the reservoir runs once per fold and
every ``ridge`` of a log grid is solved from the same normal equations (ridge
is free). The objective is the held-out ADE over the full horizon (5 min).
Test users must never be passed in: the command splits them off first.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.data.windows import Windows
from gcs.predict.esn import EchoStateNetwork
from gcs.predict.evaluate import user_folds

RIDGES = tuple(10.0 ** np.arange(-4.0, 3.0, 1.0))


def draw(rng: np.random.Generator) -> dict[str, float]:
    """One random point of the search space."""
    return {
        "spectral_radius": float(rng.uniform(0.5, 1.2)),
        "leak_rate": float(10 ** rng.uniform(np.log10(0.05), 0.0)),
        "input_scaling": float(10 ** rng.uniform(np.log10(0.05), np.log10(2.0))),
        "ema_beta": float(10 ** rng.uniform(np.log10(0.02), np.log10(0.3))),
    }


def score_config(
    params: dict[str, Any], w: Windows, folds: list[list[str]], ridges: tuple[float, ...] = RIDGES
) -> NDArray[np.float64]:
    """Held-out ADE (m) for each ridge, pooled over the folds."""
    err_sum = np.zeros(len(ridges))
    count = 0
    for fold in folds:
        test = np.isin(w.ue_id, fold)
        if not test.any() or test.all():
            continue
        m = EchoStateNetwork(**params)
        m.init_reservoir()
        acc = m.accumulate(w.X_m[~test], w.Y_m[~test])
        x, kin, u = m.run(w.X_m[test])
        for i, r in enumerate(ridges):
            m.ridge = r
            m.solve(*acc)
            p = m.predict_from_state(x, kin.take(np.arange(x.shape[0])), u)
            err_sum[i] += np.linalg.norm(p - w.Y_m[test], axis=-1).mean(axis=1).sum()
        count += int(test.sum())
    return err_sum / max(count, 1)


def random_search(
    w: Windows,
    n_trials: int = 20,
    n_reservoir: int = 200,
    n_folds: int = 3,
    seed: int = 0,
    base: dict[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Trials sorted best first: ``{"best": params, "trials": [{**params, "ridge", "ade_m"}], "folds": [...]}``."""
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    folds = user_folds(sorted(set(w.ue_id.tolist())), n_folds)
    base = {"n_reservoir": n_reservoir, "seed": seed, **(base or {})}
    trials = []
    candidates: list[dict[str, float]] = [{}] + [
        draw(rng) for _ in range(max(0, n_trials - 1))
    ]  # trial 0: the current defaults
    for cand in tqdm(candidates, desc="ESN search", unit="trial", disable=not progress, file=sys.stderr):
        params = {**base, **cand}
        ade = score_config(params, w, folds)
        i = int(np.argmin(ade))
        full = EchoStateNetwork(**params).get_params()
        trials.append(
            {
                **{k: full[k] for k in ("spectral_radius", "leak_rate", "input_scaling", "ema_beta")},
                "ridge": float(RIDGES[i]),
                "ade_m": float(ade[i]),
            }
        )
    trials.sort(key=lambda t: t["ade_m"])
    best = {k: v for k, v in trials[0].items() if k != "ade_m"}
    return {"best": best, "trials": trials, "folds": folds, "n_reservoir": n_reservoir, "windows": int(len(w))}
