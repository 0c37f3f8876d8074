"""Streaming prediction for the controller: each UE's state advances as its fixes arrive.

For the ESN the per-UE state is the reservoir vector plus the kinematic encoder,
so a prediction costs only the readout (direct mode). Baselines keep a ring
buffer of the last ``history_steps`` positions and predict from it. UEs are
held as rows of one state matrix (for the ESN, columns of its
:class:`~gcs.predict.esn.ReservoirColumns`); ``update`` and ``predict`` gather/scatter
by id, never loop over UEs in Python, and when the call lists every known UE in row
order (every UE reported this step) they work on the state in place, with no gather.

Fixes must arrive on the model's clock (``step_s``, 3 s by default): one
``update`` call per step with the UEs' current positions in one local metric frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.predict.kinematics import N_INPUTS, KinState
from gcs.predict.protocol import ColumnStreamable, Predictor, StatefulPredictor
from gcs.predict.rows import drop_rows


class StreamingPredictor:
    """Wraps a fitted predictor; ``update(ue_ids, xy_m)`` per step, ``predict(ue_ids)`` any time.

    >>> from gcs.predict.baselines import ConstantVelocity
    >>> sp = StreamingPredictor(ConstantVelocity(horizon_steps=2, window_steps=1), history_steps=5)
    >>> for k in range(3):
    ...     sp.update(["a"], np.array([[10.0 * k, 0.0]]))
    >>> sp.predict(["a"])[0].tolist()
    [[30.0, 0.0], [40.0, 0.0]]
    """

    def __init__(self, model: Predictor, history_steps: int | None = None, use_columns: bool = True) -> None:
        """``use_columns=False`` keeps an ESN's state as rows advanced by its ``step`` / ``predict_from_state``
        (slower; the reference the column layout is checked against)."""
        self.model = model
        #: the model advances its own per-UE state (the ESN); otherwise a ring buffer of positions is re-predicted
        self.stateful: StatefulPredictor | None = model if isinstance(model, StatefulPredictor) else None
        self.history_steps = int(history_steps) if history_steps else int(getattr(model, "history_steps_", 300))
        self._index: dict[str, int] = {}
        self._last_ids: list[str] = []  # the ids of the last look-up and their rows (the index has not changed since)
        self._last_rows = np.zeros(0, dtype=np.int64)
        self._last = np.zeros((0, 2))
        self._count = np.zeros(0, dtype=np.int64)
        self._buf = np.zeros((0, self.history_steps, 2))
        #: the model's own column layout of the per-UE state (the ESN), used instead of ``_x`` / ``_u``
        self.columns = model.stream_columns() if use_columns and isinstance(model, ColumnStreamable) else None
        if self.stateful is not None:
            x, self._kin, self._u = self.stateful.init_state(0)
            self._x = np.zeros((0, 0 if self.columns is not None else x.shape[1]))

    def __len__(self) -> int:
        return len(self._index)

    def known(self, ue_ids: Sequence[str]) -> NDArray[np.bool_]:
        """Which of ``ue_ids`` have had at least one fix."""
        return np.fromiter((u in self._index for u in ue_ids), dtype=bool, count=len(ue_ids))

    def ids(self) -> list[str]:
        return list(self._index)

    def last_xy(self, ue_ids: Sequence[str]) -> NDArray[np.float64]:
        """The last fix (N, 2) given to :meth:`update` for each listed (known) UE."""
        out: NDArray[np.float64] = self._last[self._rows(list(ue_ids), create=False)]
        return out

    def _rows(self, ue_ids: list[str], create: bool) -> NDArray[np.int64]:
        # the ids of the last call again (an update and then a predict of the same UEs, or the next step of a
        # steady crowd): one list comparison (identical strings compare by pointer) instead of 2 x N dict look-ups
        if ue_ids == self._last_ids:
            return self._last_rows
        rows = self._lookup(ue_ids, create)
        self._last_ids, self._last_rows = ue_ids, rows
        return rows

    def _lookup(self, ue_ids: Sequence[str], create: bool) -> NDArray[np.int64]:
        new = [u for u in dict.fromkeys(ue_ids) if u not in self._index]
        if new and not create:
            raise KeyError(f"unknown UE id(s): {', '.join(map(str, new[:5]))}")
        if new:
            n0, k = len(self._index), len(new)
            for i, u in enumerate(new):
                self._index[u] = n0 + i
            self._last = np.vstack([self._last, np.zeros((k, 2))])
            self._count = np.concatenate([self._count, np.zeros(k, dtype=np.int64)])
            if self.columns is not None:
                self.columns.add(k)
            if self.stateful is not None and self.columns is None:
                self._x = np.vstack([self._x, np.zeros((k, self._x.shape[1]))])
                self._u = np.vstack([self._u, np.zeros((k, N_INPUTS))])
            if self.stateful is not None:
                z = KinState.zeros(k, self._kin.normalise)
                self._kin = KinState(
                    np.vstack([self._kin.v, z.v]),
                    np.concatenate([self._kin.s, z.s]),
                    np.concatenate([self._kin.n, z.n]),
                    self._kin.normalise,
                )
            else:
                self._buf = np.concatenate([self._buf, np.zeros((k, self.history_steps, 2))])
        return np.fromiter((self._index[u] for u in ue_ids), dtype=np.int64, count=len(ue_ids))

    def _all(self, rows: NDArray[np.int64]) -> bool:
        """Whether ``rows`` is every known UE in row order (the state can then be used in place)."""
        return rows.size == len(self._index) and bool((rows == np.arange(rows.size)).all())

    def update(self, ue_ids: Sequence[str], xy_m: NDArray[np.float64]) -> None:
        """One new fix per listed UE (ids must be distinct), positions (N, 2) in local metres."""
        xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        if xy.shape[0] != len(ue_ids):
            raise ValueError(f"{len(ue_ids)} ids but {xy.shape[0]} positions")
        rows = self._rows(list(ue_ids), create=True)
        if self.columns is not None:
            seen = self._count[rows] > 0
            if seen.all() and self._all(rows):
                self.columns.step(None, self._kin, xy - self._last)
            elif seen.any():
                r = rows[seen]
                kin = self._kin.take(r)
                self.columns.step(r, kin, xy[seen] - self._last[r])
                self._kin.put(r, kin)
        elif self.stateful is not None:
            seen = self._count[rows] > 0
            r = rows[seen]
            if r.size:
                kin = self._kin.take(r)
                x, u = self.stateful.step(self._x[r], kin, xy[seen] - self._last[r])
                self._x[r], self._u[r] = x, u
                self._kin.put(r, kin)
        else:
            b = self._buf[rows]
            fresh = self._count[rows] == 0
            b[fresh] = xy[fresh][:, None, :]  # a new UE's buffer starts filled with its first fix
            b = np.concatenate([b[:, 1:], xy[:, None, :]], axis=1)
            self._buf[rows] = b
        self._last[rows] = xy
        self._count[rows] += 1

    def predict(self, ue_ids: Sequence[str]) -> NDArray[np.float64]:
        """Predicted ABSOLUTE positions (N, horizon, 2) in the frame of the positions given to ``update``."""
        rows = self._rows(list(ue_ids), create=False)
        if self.columns is not None:
            if self._all(rows):
                return self.columns.predict(None, self._kin, self._last)
            return self.columns.predict(rows, self._kin.take(rows), self._last[rows])
        if self.stateful is not None:
            rel = self.stateful.predict_from_state(self._x[rows], self._kin.take(rows), self._u[rows])
        else:
            b = self._buf[rows]
            rel = self.model.predict(b - b[:, -1:, :])
        return rel + self._last[rows][:, None, :]

    def forget(self, ue_ids: Sequence[str]) -> None:
        """Drop UEs that left (rows are compacted)."""
        dropped = drop_rows(self._index, ue_ids)
        if dropped is None:
            return
        self._index, keep = dropped
        self._last_ids = []
        self._last, self._count = self._last[keep], self._count[keep]
        if self.columns is not None:
            self.columns.keep(keep)
            self._kin = self._kin.take(keep)
        elif self.stateful is not None:
            self._x, self._u, self._kin = self._x[keep], self._u[keep], self._kin.take(keep)
        else:
            self._buf = self._buf[keep]
