"""Air-to-ground path loss (Al-Hourani, Kandeepan, Lardner, IEEE WCL 2014) and the coverage radius.

A UAV-BS at altitude ``h`` reaches a ground user at horizontal distance ``r``
with elevation angle ``theta = atan(h / r)`` (degrees). The probability of a
line-of-sight link is the sigmoid

.. math:: P_{LoS}(\\theta) = \\frac{1}{1 + a \\exp(-b(\\theta - a))}

and the mean path loss is free-space loss plus the environment's excess loss

.. math:: PL = 20\\log_{10}\\frac{4\\pi f d}{c} + P_{LoS}\\,\\eta_{LoS} + (1 - P_{LoS})\\,\\eta_{NLoS},
          \\quad d = \\sqrt{h^2 + r^2}.

PL grows with ``r`` (longer path, lower elevation, less LoS), so the coverage
radius is the unique ``r`` where PL reaches the link budget
``placement.max_path_loss_db``; it is solved with :func:`scipy.optimize.brentq`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from gcs.config import Placement
from gcs.errors import InputError

SPEED_OF_LIGHT_M_S = 299_792_458.0


class Environment(NamedTuple):
    """Sigmoid parameters ``a``, ``b`` and mean excess losses (dB) for LoS and NLoS links."""

    a: float
    b: float
    eta_los_db: float
    eta_nlos_db: float


#: Al-Hourani et al. 2014, Table I / Fig. 3 (S-curve fit at 2 GHz).
ENVIRONMENTS: dict[str, Environment] = {
    "suburban": Environment(4.88, 0.43, 0.1, 21.0),
    "urban": Environment(9.61, 0.16, 1.0, 20.0),
    "dense_urban": Environment(12.08, 0.11, 1.6, 23.0),
    "high_rise_urban": Environment(27.23, 0.08, 2.3, 34.0),
}


def environment(name: str) -> Environment:
    try:
        return ENVIRONMENTS[name]
    except KeyError:
        raise InputError(f"unknown radio environment {name!r}; expected one of {', '.join(ENVIRONMENTS)}") from None


def free_space_path_loss_db(distance_m: ArrayLike, carrier_hz: float) -> NDArray[np.float64]:
    """FSPL = 20 log10(4 pi f d / c)."""
    d = np.asarray(distance_m, dtype=float)
    return np.asarray(20.0 * np.log10(4.0 * np.pi * carrier_hz * d / SPEED_OF_LIGHT_M_S), dtype=float)


def los_probability(elevation_deg: ArrayLike, env: Environment) -> NDArray[np.float64]:
    """P_LoS(theta) = 1 / (1 + a exp(-b (theta - a))), theta in degrees."""
    theta = np.asarray(elevation_deg, dtype=float)
    return np.asarray(1.0 / (1.0 + env.a * np.exp(-env.b * (theta - env.a))), dtype=float)


def mean_path_loss_db(
    altitude_m: float, ground_distance_m: ArrayLike, carrier_hz: float, env: Environment
) -> NDArray[np.float64]:
    """Mean air-to-ground path loss (dB) at horizontal distance ``ground_distance_m`` from the UAV's nadir."""
    r = np.asarray(ground_distance_m, dtype=float)
    d = np.hypot(altitude_m, r)
    theta = np.degrees(np.arctan2(altitude_m, r))
    p = los_probability(theta, env)
    return np.asarray(
        free_space_path_loss_db(d, carrier_hz) + p * env.eta_los_db + (1.0 - p) * env.eta_nlos_db, dtype=float
    )


def coverage_radius_m(altitude_m: float, placement: Placement) -> float:
    """Ground radius where the mean path loss reaches ``placement.max_path_loss_db``.

    ``placement.coverage_radius_m``, when given, wins (a measured or contracted
    radius beats a model). An altitude so high that even the nadir exceeds the
    link budget is a configuration error, not a zero radius.
    """
    if placement.coverage_radius_m is not None:
        return float(placement.coverage_radius_m)
    env = environment(placement.environment)
    budget = placement.max_path_loss_db

    def excess(r: float) -> float:
        return float(mean_path_loss_db(altitude_m, r, placement.carrier_hz, env)) - budget

    if excess(0.0) >= 0.0:
        raise InputError(
            f"placement.max_path_loss_db: {budget} dB is not reached even straight below a UAV-BS at {altitude_m} m "
            f"(path loss there is {excess(0.0) + budget:.1f} dB); raise the budget or lower altitude_m"
        )
    hi = max(10.0, altitude_m)
    while excess(hi) < 0.0:
        hi *= 2.0
        if hi > 1e7:
            raise InputError(f"placement.max_path_loss_db: {budget} dB gives no finite coverage radius")
    return float(brentq(excess, 0.0, hi, xtol=1e-6))
