"""Causal, rotation- and speed-normalised encoding of a position stream (shared by the ESN and its streaming form).

Why: GeoLife users walk, cycle and drive; a model that sees raw metres meets
speeds it never trained on. Each displacement is expressed in the frame of the
UE's smoothed heading and divided by its smoothed step length, so a fast trip
looks like a scaled slow one and every direction looks like "east". Everything
here is causal (uses only past fixes), so a streaming UE and a batch window
produce identical inputs.

Per UE the state is ``v`` (EMA velocity, metres/step), ``s`` (EMA step length,
metres/step) and ``n`` (displacements seen). For displacement ``d`` the input is

    u = [clip(d . h / S), clip(d . h_perp / S), 0.5 * log(S / step_s / 1 m/s), |v| / S]

with ``h`` the unit heading of ``v``, ``h_perp`` it rotated +90 degrees and
``S = max(s, floor)``; then ``v <- (1-beta) v + beta d`` and ``s <- (1-beta) s + beta |d|``
(the first displacement initialises both).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

N_INPUTS = 4
CLIP = 5.0
SCALE_FLOOR_M = 0.05  # metres/step: below GPS resolution; keeps S > 0 for a UE that has not moved
FIXED_SCALE_M = 3.0  # metres: the constant scale of the un-normalised ablation (normalise=False)


@dataclass
class KinState:
    """Per-UE encoder state (rows are UEs)."""

    v: NDArray[np.float64]
    s: NDArray[np.float64]
    n: NDArray[np.int64]
    normalise: bool = True  # False: world frame and a fixed scale (the ablation without normalisation)

    @classmethod
    def zeros(cls, n: int, normalise: bool = True) -> KinState:
        return cls(np.zeros((n, 2)), np.zeros(n), np.zeros(n, dtype=np.int64), normalise)

    def take(self, idx: NDArray[np.int64]) -> KinState:
        return KinState(self.v[idx].copy(), self.s[idx].copy(), self.n[idx].copy(), self.normalise)

    def put(self, idx: NDArray[np.int64], other: KinState) -> None:
        self.v[idx], self.s[idx], self.n[idx] = other.v, other.s, other.n


def heading_frame(v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit heading ``h`` of each velocity (east if the UE has not moved) and ``h_perp`` (+90 degrees)."""
    speed = np.hypot(v[:, 0], v[:, 1])
    ok = speed > 1e-9
    h = np.where(ok[:, None], v / np.where(ok, speed, 1.0)[:, None], np.array([1.0, 0.0]))
    return h, np.column_stack([-h[:, 1], h[:, 0]])


def scale_m(kin: KinState) -> NDArray[np.float64]:
    """The smoothed step length ``S = max(s, floor)`` (metres/step) of each UE."""
    return np.maximum(kin.s, SCALE_FLOOR_M)


def frame(kin: KinState) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(h, h_perp, scale)`` that inputs and targets are expressed in: heading and ``S``, or east/north and 3 m."""
    if kin.normalise:
        h, hp = heading_frame(kin.v)
        return h, hp, scale_m(kin)
    n = kin.v.shape[0]
    return np.tile([1.0, 0.0], (n, 1)), np.tile([0.0, 1.0], (n, 1)), np.full(n, FIXED_SCALE_M)


def encode(kin: KinState, d: NDArray[np.float64], step_s: float, beta: float) -> NDArray[np.float64]:
    """Input vectors ``u`` (N, 4) for displacements ``d`` (N, 2) and advance ``kin`` in place."""
    first = kin.n == 0
    kin.v[first] = d[first]
    kin.s[first] = np.hypot(d[first, 0], d[first, 1])
    h, hp, fs = frame(kin)
    sc = scale_m(kin)
    u = np.empty((d.shape[0], N_INPUTS))
    u[:, 0] = np.clip((d * h).sum(axis=1) / fs, -CLIP, CLIP)
    u[:, 1] = np.clip((d * hp).sum(axis=1) / fs, -CLIP, CLIP)
    u[:, 2] = 0.5 * np.log(sc / step_s)
    u[:, 3] = np.hypot(kin.v[:, 0], kin.v[:, 1]) / sc
    kin.v[:] = (1.0 - beta) * kin.v + beta * d
    kin.s[:] = (1.0 - beta) * kin.s + beta * np.hypot(d[:, 0], d[:, 1])
    kin.n += 1
    return u


def encode_sequence(
    D: NDArray[np.float64], step_s: float, beta: float, normalise: bool = True
) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any], KinState]:
    """:func:`encode` over whole sequences at once (the EMAs as IIR filters along time).

    ``D`` (n, T, 2) displacements from a fresh state. Returns ``U`` (n, T, 4) inputs,
    ``V`` (n, T, 2) and ``S`` (n, T) encoder state after each step, and the final :class:`KinState`.
    """
    from scipy.signal import lfilter

    n, T, _ = D.shape
    step_len = np.hypot(D[..., 0], D[..., 1])
    b, a = [beta], [1.0, beta - 1.0]
    V = lfilter(b, a, D, axis=1, zi=((1.0 - beta) * D[:, :1, :]))[0]
    S = lfilter(b, a, step_len, axis=1, zi=((1.0 - beta) * step_len[:, :1]))[0]
    Vp = np.concatenate([D[:, :1], V[:, :-1]], axis=1)  # state before each step (first step: initialised to d_0)
    Sp = np.concatenate([step_len[:, :1], S[:, :-1]], axis=1)
    sp_ = np.maximum(Sp, SCALE_FLOOR_M)
    spd = np.hypot(Vp[..., 0], Vp[..., 1])
    ok = spd > 1e-9
    if normalise:
        hx = np.where(ok, Vp[..., 0] / np.where(ok, spd, 1.0), 1.0)
        hy = np.where(ok, Vp[..., 1] / np.where(ok, spd, 1.0), 0.0)
        fs = sp_
    else:
        hx, hy, fs = np.ones_like(spd), np.zeros_like(spd), FIXED_SCALE_M
    U = np.empty((n, T, N_INPUTS))
    U[..., 0] = np.clip((D[..., 0] * hx + D[..., 1] * hy) / fs, -CLIP, CLIP)
    U[..., 1] = np.clip((-D[..., 0] * hy + D[..., 1] * hx) / fs, -CLIP, CLIP)
    U[..., 2] = 0.5 * np.log(sp_ / step_s)
    U[..., 3] = spd / sp_
    kin = KinState(V[:, -1].copy(), S[:, -1].copy(), np.full(n, T, dtype=np.int64), normalise)
    return U, V, S, kin


def to_body(kin: KinState, rel_xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame relative positions (N, K, 2) -> heading frame divided by ``S``."""
    h, hp, sc = frame(kin)
    sc = sc[:, None]
    return np.stack([(rel_xy_m * h[:, None, :]).sum(-1) / sc, (rel_xy_m * hp[:, None, :]).sum(-1) / sc], axis=-1)


def from_body(kin: KinState, body: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of :func:`to_body`."""
    h, hp, sc = frame(kin)
    sc = sc[:, None, None]
    return sc * (body[..., 0:1] * h[:, None, :] + body[..., 1:2] * hp[:, None, :])


def cv_body(kin: KinState, horizon_steps: int) -> NDArray[np.float64]:
    """Constant-(EMA)-velocity extrapolation in the body frame: ``k v`` in that frame (``(k |v| / S, 0)`` normalised)."""
    vb = to_body(kin, kin.v[:, None, :])[:, 0]
    k = np.arange(1, horizon_steps + 1, dtype=float)
    return k[None, :, None] * vb[:, None, :]
