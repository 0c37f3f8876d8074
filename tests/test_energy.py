"""Rotary-wing power against Zeng, Xu, Zhang (IEEE TWC 2019): P0 = 79.86 W, Pi = 88.63 W, by hand."""

import math

import pytest

from gcs.config import Airframe
from gcs.energy import (
    battery_energy_j,
    blade_profile_power_w,
    flight_energy_j,
    hover_power_w,
    induced_power_w,
    propulsion_power_w,
)

A = Airframe()


def test_blade_profile_and_induced_power_match_the_paper():
    # Paper, Table I parameters; the paper states P0 = 79.86 W and Pi = 88.63 W.
    assert blade_profile_power_w(A) == pytest.approx(79.86, abs=0.005)
    assert induced_power_w(A) == pytest.approx(88.63, abs=0.005)
    # by hand: 0.012/8 * 1.225 * 0.05 * 0.503 * 300^3 * 0.4^3 = 79.8563...
    assert blade_profile_power_w(A) == pytest.approx(0.0015 * 1.225 * 0.05 * 0.503 * 2.7e7 * 0.064, rel=1e-12)


def test_hover_power_is_p0_plus_pi():
    assert hover_power_w(A) == pytest.approx(79.86 + 88.63, abs=0.01)


def test_power_at_10_m_s_by_hand():
    # P(10) with P0 = 79.856, Pi = 88.628, U_tip = 120, v0 = 4.03, d0 rho s A = 0.6*1.225*0.05*0.503:
    blade = 79.8563 * (1 + 3 * 100 / 14400)  # 81.520
    induced = 88.6279 * math.sqrt(math.sqrt(1 + 10**4 / (4 * 4.03**4)) - 100 / (2 * 4.03**2))  # 35.27
    parasite = 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * 1000  # 9.243
    assert float(propulsion_power_w(10.0, A)) == pytest.approx(blade + induced + parasite, abs=0.01)


def test_power_curve_shape():
    # The paper's Fig. 2: power falls from hover to a minimum near 10 m/s, then rises with the V^3 parasite term.
    p = [float(propulsion_power_w(v, A)) for v in (0, 5, 10, 15, 20, 30)]
    assert p[0] > p[1] > p[2] and p[2] < p[3] < p[4] < p[5]


def test_flight_energy_is_power_times_time():
    e = float(flight_energy_j(1000.0, A, speed_m_s=10.0))
    assert e == pytest.approx(float(propulsion_power_w(10.0, A)) * 100.0, rel=1e-12)
    assert float(flight_energy_j(1000.0, A)) == pytest.approx(e)  # default is the 10 m/s cruise speed
    with pytest.raises(ValueError):
        flight_energy_j(1.0, A, speed_m_s=0.0)


def test_battery_energy():
    assert battery_energy_j(A) == 150.0 * 3600.0
