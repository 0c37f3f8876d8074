"""Kinematic multicopter: a point mass that flies toward a setpoint within PX4-like limits.

No aerodynamics beyond what the controller can observe: horizontal speed is
limited to the commanded cruise speed and accelerates/decelerates at
``MPC_ACC_HOR`` (with a braking profile so it stops on the target instead of
overshooting), vertical speed to the climb/descent limits. Positions are local
east/north/up metres from home; the vehicle converts to WGS84 through
:class:`gcs.geo.LocalFrame` only when it reports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Kinematics:
    """State in metres (x east, y north, z up above home) and m/s."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    yaw_rad: float = 0.0
    odometer_m: float = 0.0  # horizontal distance flown, for tests and the log

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vx_m_s, self.vy_m_s)

    def horizontal_distance_to(self, x_m: float, y_m: float) -> float:
        return math.hypot(x_m - self.x_m, y_m - self.y_m)

    def stop(self) -> None:
        self.vx_m_s = self.vy_m_s = self.vz_m_s = 0.0

    def step(
        self,
        dt_s: float,
        target_x_m: float,
        target_y_m: float,
        target_z_m: float,
        speed_m_s: float,
        climb_m_s: float,
        descent_m_s: float,
        accel_m_s2: float,
    ) -> None:
        """Advance ``dt_s`` toward the target: trapezoidal speed profile per axis group."""
        if dt_s <= 0:
            return
        # Horizontal: desired velocity points at the target, capped by the braking distance.
        dx, dy = target_x_m - self.x_m, target_y_m - self.y_m
        dist = math.hypot(dx, dy)
        if dist > 1e-3:
            # Discrete-time braking curve: from v_des the vehicle can still stop within ``dist``.
            # (positions integrate the new velocity: stop distance v^2/2a + 1.5 v dt must fit in dist)
            h = 1.5 * accel_m_s2 * dt_s
            v_des = min(speed_m_s, -h + math.sqrt(h * h + 2.0 * accel_m_s2 * dist), dist / dt_s)
            vxd, vyd = dx / dist * v_des, dy / dist * v_des
        else:
            vxd = vyd = 0.0
        ex, ey = vxd - self.vx_m_s, vyd - self.vy_m_s
        dv = math.hypot(ex, ey)
        dv_max = accel_m_s2 * dt_s
        if dv > dv_max:
            ex, ey = ex / dv * dv_max, ey / dv * dv_max
        self.vx_m_s += ex
        self.vy_m_s += ey
        sx = self.vx_m_s * dt_s
        sy = self.vy_m_s * dt_s
        if dist > 1e-3 and math.hypot(sx, sy) >= dist and v_des == dist / dt_s:
            sx, sy = dx, dy  # land exactly on the target instead of dithering around it
        self.x_m += sx
        self.y_m += sy
        self.odometer_m += math.hypot(sx, sy)
        if self.ground_speed_m_s > 0.3:
            self.yaw_rad = math.atan2(self.vx_m_s, self.vy_m_s)  # heading from north, clockwise
        # Vertical: first-order approach capped by the rate limits (no overshoot).
        dz = target_z_m - self.z_m
        if dz > 0:
            vz_des = min(climb_m_s, dz / dt_s, max(0.3, 1.5 * dz))
        elif dz < 0:
            vz_des = max(-descent_m_s, dz / dt_s, min(-0.3, 1.5 * dz))
        else:
            vz_des = 0.0
        self.vz_m_s = vz_des
        self.z_m += vz_des * dt_s
