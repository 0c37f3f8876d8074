"""Rotary-wing propulsion power and reposition energy (Zeng, Xu, Zhang, IEEE TWC 2019, eq. 12).

One model serves the planner (assignment cost, battery feasibility) and the
built-in simulator (battery drain), so what the planner expects a flight to
cost is what the simulated battery pays.

.. math::

    P(V) = P_0\\left(1 + \\frac{3V^2}{U_{tip}^2}\\right)
         + P_i\\left(\\sqrt{1 + \\frac{V^4}{4v_0^4}} - \\frac{V^2}{2v_0^2}\\right)^{1/2}
         + \\tfrac12 d_0 \\rho s A V^3

with blade-profile power :math:`P_0 = \\frac{\\delta}{8}\\rho s A \\Omega^3 R^3` and induced
power :math:`P_i = (1+k)\\frac{W^{3/2}}{\\sqrt{2\\rho A}}`. With the paper's Table I
parameters (the :class:`gcs.config.Airframe` defaults) ``P0 = 79.86 W`` and
``Pi = 88.63 W``, so hovering costs ``P(0) = 168.5 W``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import Airframe


def blade_profile_power_w(a: Airframe) -> float:
    """P0 = delta/8 * rho * s * A * Omega^3 * R^3."""
    return (
        a.profile_drag_coefficient
        / 8.0
        * a.air_density_kg_m3
        * a.rotor_solidity
        * a.rotor_disc_area_m2
        * a.blade_angular_velocity_rad_s**3
        * a.rotor_radius_m**3
    )


def induced_power_w(a: Airframe) -> float:
    """Pi = (1 + k) * W^1.5 / sqrt(2 * rho * A)."""
    return (
        (1.0 + a.induced_power_correction) * a.weight_n**1.5 / np.sqrt(2.0 * a.air_density_kg_m3 * a.rotor_disc_area_m2)
    )


def propulsion_power_w(speed_m_s: ArrayLike, a: Airframe) -> NDArray[np.float64]:
    """Propulsion power in watts for straight level flight at ``speed_m_s`` (0 = hover)."""
    v = np.asarray(speed_m_s, dtype=float)
    p0 = blade_profile_power_w(a)
    pi = induced_power_w(a)
    v0 = a.mean_hover_induced_velocity_m_s
    blade = p0 * (1.0 + 3.0 * v**2 / a.tip_speed_m_s**2)
    induced = pi * np.sqrt(np.sqrt(1.0 + v**4 / (4.0 * v0**4)) - v**2 / (2.0 * v0**2))
    parasite = 0.5 * a.fuselage_drag_ratio * a.air_density_kg_m3 * a.rotor_solidity * a.rotor_disc_area_m2 * v**3
    return np.asarray(blade + induced + parasite, dtype=float)


def hover_power_w(a: Airframe) -> float:
    """P(0) = P0 + Pi."""
    return float(propulsion_power_w(0.0, a))


def flight_energy_j(distance_m: ArrayLike, a: Airframe, speed_m_s: float | None = None) -> NDArray[np.float64]:
    """Energy in joules to fly ``distance_m`` level at ``speed_m_s`` (default: the airframe's cruise speed).

    ``E = P(V) * d / V``; acceleration phases are ignored (a few seconds on a
    multi-minute reposition).
    """
    v = a.cruise_speed_m_s if speed_m_s is None else float(speed_m_s)
    if v <= 0:
        raise ValueError(f"cruise speed must be positive, got {v}")
    d = np.asarray(distance_m, dtype=float)
    return np.asarray(propulsion_power_w(v, a) * d / v, dtype=float)


def battery_energy_j(a: Airframe) -> float:
    """Usable battery energy in joules (Wh * 3600)."""
    return a.battery_wh * 3600.0


def period_drain_pct(distance_m: float, a: Airframe, period_s: float) -> float:
    """Battery percent one dry-run period costs: the reposition leg plus hovering for the period.

    The one battery model of a planned (not flown) period: the dry-run executor drains its
    vehicles with it and the report's reactive baseline drains its own, so both arms of a
    comparison run out of charge the same way.
    """
    used_j = float(flight_energy_j(distance_m, a)) + hover_power_w(a) * period_s
    return 100.0 * used_j / battery_energy_j(a)
