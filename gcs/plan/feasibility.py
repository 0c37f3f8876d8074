"""Battery feasibility of UAV -> target pairs (pure).

A UAV-BS may take a target only if it can fly there, hover through one period
serving, fly home, and still hold the reserve:

.. math:: E(d_{cur \\to tgt}) + P_{hover} T + E(d_{tgt \\to home}) + r_{res} C \\le b\\,C

with ``E`` the level-flight energy at cruise speed (:func:`gcs.energy.flight_energy_j`),
``T`` the period, ``C`` the battery capacity, ``b`` the remaining fraction and
``r_res = battery.reserve_pct / 100``. Hovering the whole period (not period
minus transit) is deliberately conservative.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.config import Airframe
from gcs.energy import battery_energy_j, flight_energy_j, hover_power_w


@dataclass(frozen=True)
class BatteryCheck:
    """``allowed[i, j]``: UAV i may take target j. ``need_j``/``have_j`` give the numbers behind it."""

    allowed: NDArray[np.bool_]
    need_j: NDArray[np.float64]
    have_j: NDArray[np.float64]

    def reason(self, i: int, j: int) -> str:
        return f"needs {self.need_j[i, j] / 3600.0:.1f} Wh incl. reserve, has {self.have_j[i] / 3600.0:.1f} Wh"


def battery_check(
    battery_pct: ArrayLike,
    to_target_m: ArrayLike,
    target_to_home_m: ArrayLike,
    airframes: Sequence[Airframe],
    period_s: float,
    reserve_pct: float,
) -> BatteryCheck:
    """Allowed mask for UAVs (rows) x targets (columns).

    ``to_target_m`` and ``target_to_home_m`` are (n_uav, n_target) distances in metres,
    ``battery_pct`` the remaining charge of each UAV (0-100).
    """
    pct = np.asarray(battery_pct, dtype=float).reshape(-1)
    out = np.asarray(to_target_m, dtype=float)
    back = np.asarray(target_to_home_m, dtype=float)
    n = len(pct)
    if out.shape != back.shape or (out.ndim != 2) or out.shape[0] != n or len(airframes) != n:
        raise ValueError(
            f"shapes disagree: battery {pct.shape}, to_target {out.shape}, to_home {back.shape}, {len(airframes)} airframes"
        )
    cap = np.array([battery_energy_j(a) for a in airframes])
    hover = np.array([hover_power_w(a) * period_s for a in airframes])
    fly = (
        np.vstack([flight_energy_j(out[i], airframes[i]) + flight_energy_j(back[i], airframes[i]) for i in range(n)])
        if n
        else np.zeros(out.shape)
    )
    need = fly + hover[:, None] + (reserve_pct / 100.0 * cap)[:, None]
    have = pct / 100.0 * cap
    return BatteryCheck(need <= have[:, None], need, have)
