"""Windows as in the paper: 15 min of history (300 steps of 3 s) -> the next 5 min (100 steps).

All windows of a data set share one :class:`gcs.geo.LocalFrame` (aeqd around the
data), and each window is expressed relative to its last history point, so a
predictor sees translation-free metres. ``origin_xy_m`` and the frame turn
predictions back into latitude/longitude for the degree RMSE.

Splits never leak: :func:`split_users` puts each user entirely on one side;
:func:`chronological_split` cuts at one instant and drops windows that straddle it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.data.resample import Track
from gcs.errors import InputError
from gcs.geo import LocalFrame


@dataclass(frozen=True)
class Windows:
    """``X_m[i]`` (history, metres relative to its last point) and ``Y_m[i]`` (future, same origin)."""

    X_m: NDArray[np.float64]
    Y_m: NDArray[np.float64]
    origin_xy_m: NDArray[np.float64]
    ue_id: NDArray[np.str_]
    t_end_s: NDArray[np.float64]
    step_s: float
    frame: LocalFrame

    def __len__(self) -> int:
        return int(self.X_m.shape[0])

    def subset(self, mask: NDArray[np.bool_] | NDArray[np.int64]) -> Windows:
        return Windows(
            self.X_m[mask],
            self.Y_m[mask],
            self.origin_xy_m[mask],
            self.ue_id[mask],
            self.t_end_s[mask],
            self.step_s,
            self.frame,
        )

    def to_latlon(self, rel_xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, steps, 2) window-relative metres -> (n, steps, 2) ``(lat, lon)`` degrees."""
        absolute = rel_xy_m + self.origin_xy_m[:, None, :]
        return self.frame.points_latlon(absolute.reshape(-1, 2)).reshape(absolute.shape)


def make_windows(
    tracks: list[Track],
    history_steps: int = 300,
    horizon_steps: int = 100,
    stride: int = 10,
    frame: LocalFrame | None = None,
) -> Windows:
    """Every ``stride``-th (history, future) window that fits inside one track."""
    if history_steps < 2 or horizon_steps < 1 or stride < 1:
        raise ValueError(
            f"need history_steps >= 2, horizon_steps >= 1, stride >= 1; got {history_steps}, {horizon_steps}, {stride}"
        )
    total = history_steps + horizon_steps
    usable = [tk for tk in tracks if len(tk) >= total]
    if not usable:
        raise InputError(
            f"no track is long enough for a {history_steps}+{horizon_steps} step window "
            f"({len(tracks)} tracks, longest {max((len(t) for t in tracks), default=0)} steps)"
        )
    if frame is None:
        frame = LocalFrame.around(
            np.concatenate([t.lat_deg for t in usable]), np.concatenate([t.lon_deg for t in usable])
        )
    xs, ys, org, ues, tend = [], [], [], [], []
    for tk in usable:
        xy = frame.points_xy(tk.lat_deg, tk.lon_deg)
        starts = np.arange(0, len(tk) - total + 1, stride)
        idx = starts[:, None] + np.arange(total)[None, :]
        win = xy[idx]  # (k, total, 2)
        o = win[:, history_steps - 1, :]
        rel = win - o[:, None, :]
        xs.append(rel[:, :history_steps])
        ys.append(rel[:, history_steps:])
        org.append(o)
        ues.append(np.full(starts.size, tk.ue_id))
        tend.append(tk.t0_s + tk.step_s * (starts + history_steps - 1))
    return Windows(
        np.concatenate(xs),
        np.concatenate(ys),
        np.concatenate(org),
        np.concatenate(ues).astype(str),
        np.concatenate(tend),
        float(usable[0].step_s),
        frame,
    )


def split_users(users: list[str], test_fraction: float = 0.25, seed: int = 0) -> tuple[list[str], list[str]]:
    """Users shuffled with ``seed`` and split so that ``round(test_fraction * n)`` (at least 1) are test users."""
    users = sorted(set(users))
    if len(users) < 2:
        raise InputError(f"a user split needs at least 2 users, got {len(users)}")
    rng = np.random.default_rng(seed)
    perm = [users[i] for i in rng.permutation(len(users))]
    n_test = min(len(users) - 1, max(1, int(round(test_fraction * len(users)))))
    return sorted(perm[n_test:]), sorted(perm[:n_test])


def chronological_split(
    w: Windows, test_fraction: float = 0.25, history_steps: int | None = None
) -> tuple[Windows, Windows]:
    """Train on windows whose future ends before a cut instant, test on windows whose history starts after it."""
    hist = w.X_m.shape[1] if history_steps is None else history_steps
    fut = w.Y_m.shape[1]
    cut = float(np.quantile(w.t_end_s, 1.0 - test_fraction))
    train = w.t_end_s + fut * w.step_s <= cut
    test = w.t_end_s - (hist - 1) * w.step_s >= cut
    return w.subset(train), w.subset(test)
