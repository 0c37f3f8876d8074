"""One simulated PX4-like multicopter: flight modes, commands, telemetry streams.

What a ground station sees is modelled on PX4 (commander, navigator and the
mavlink module) as MAVSDK 4.x talks to it:

* HEARTBEAT from component 1: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4,
  base_mode CUSTOM_MODE_ENABLED (+SAFETY_ARMED), PX4 custom_mode
  ``main << 16 | sub << 24``. The first one comes :data:`FIRST_HEARTBEAT_S`
  after the telemetry streams start, as on PX4, whose streams run before and
  between heartbeats: a ground station must not take the first message of a
  system for its identity.
* Streams at PX4's "normal" mavlink-mode default rates (changeable with
  SET_MESSAGE_INTERVAL), and any of them once on MAV_CMD_REQUEST_MESSAGE.
* Commands are always answered with a COMMAND_ACK; COMMAND_INT must use frame
  MAV_FRAME_GLOBAL_INT (5), otherwise MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
  (9), as PX4 main's mavlink_receiver does since Feb 2026.
* DO_REPOSITION outside the uploaded geofence is acknowledged, then refused by
  the "navigator" with STATUSTEXT "Reposition is outside geofence" while the
  vehicle keeps holding, exactly as PX4.

Time: physics and timers run on simulated seconds (``time_scale`` times wall
time, for fast tests); the link (rates, link-loss fault) on wall seconds.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from gcs.config import Airframe
from gcs.geo import LocalFrame

from .battery import Battery
from .geofence import VehicleFence
from .mission import MissionServer
from .params import ParamStore, decode_value
from .physics import Kinematics

# PX4 custom modes (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

MAV_RESULT_UNSUPPORTED_MAV_FRAME = 9  # MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
INT32_MAX = 0x7FFFFFFF
FORCE_MAGIC = 21196
#: Commands PX4 accepts with target_system 0 (mavlink_receiver.cpp evaluate_target_ok)
BROADCAST_COMMANDS = (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION)
FENCE_CHECK_S = 0.2  # breach check period, simulated seconds

#: MAV_RESULT shorthands of the command handlers
A, D, T = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
#: a command's seven parameters (COMMAND_INT: x, y as the int32 1e7 degrees)
Params = tuple[float, float, float, float, float, float, float]
#: what a command handler returns: the MAV_RESULT and what to do after the ACK went out
Outcome = tuple[int, "Callable[[], None] | None"]

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)

#: Wall seconds from a vehicle's first telemetry to its first HEARTBEAT (PX4 SITL: MAVSDK saw the autopilot
#: component about half a second before it could read its type).
FIRST_HEARTBEAT_S = 0.5

#: PX4 MAVLINK_MODE_NORMAL default stream rates (mavlink_main.cpp), Hz.
DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,
}
#: PX4 MAVLINK_MODE_ONBOARD defaults (what PX4 SITL runs on its 14540 API link); "unlimited"
#: GPS_RAW_INT is sent at the 10 Hz a simulated GPS updates.
ONBOARD_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 10.0,
}
RATE_PROFILES = {"normal": DEFAULT_RATES_HZ, "onboard": ONBOARD_RATES_HZ}
#: Messages that exist only on request (not streamed by default).
ON_REQUEST = (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)


class Nav(Enum):
    """What the vehicle is doing (PX4 nav_state, reduced to what a multicopter GCS uses)."""

    HOLD = "hold"  # AUTO_LOITER
    TAKEOFF = "takeoff"
    RTL = "rtl"
    LAND = "land"
    POSCTL = "posctl"


MODE_OF_NAV = {
    Nav.HOLD: (MAIN_AUTO, SUB_LOITER),
    Nav.TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    Nav.RTL: (MAIN_AUTO, SUB_RTL),
    Nav.LAND: (MAIN_AUTO, SUB_LAND),
    Nav.POSCTL: (MAIN_POSCTL, 0),
}


@dataclass
class VehicleConfig:
    system_id: int
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    port: int  # ground-side UDP port the vehicle sends to
    airframe: Airframe = field(default_factory=Airframe)
    params: dict[str, float | int] = field(default_factory=dict)
    component_id: int = 1
    log_commands: bool = False
    rates: str = "normal"  # PX4 mavlink mode whose default stream rates to use: normal | onboard
    #: HEARTBEAT autopilot field. Only the identity changes (MAVSDK then talks ArduPilot to it); the
    #: behaviour stays PX4's, so tests can check what the ground side *sends* to an ArduPilot vehicle.
    autopilot: int = mavlink.MAV_AUTOPILOT_PX4


@dataclass
class Received:
    """A command as it arrived (kept for tests and for the README's observations)."""

    t_wall_s: float
    msg_type: str
    command: int
    frame: int | None
    result: int
    params: tuple


class SimVehicle:
    """State machine + message handling of one vehicle. The fleet runner drives :meth:`tick`."""

    def __init__(
        self,
        cfg: VehicleConfig,
        send: Callable[[mavlink.MAVLink_message], None] | None = None,
        mav: mavlink.MAVLink | None = None,
    ) -> None:
        self.cfg = cfg
        self.system_id = cfg.system_id
        self.frame = LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg)
        self.home = (cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_amsl_m)
        a = cfg.airframe
        defaults = {
            "MPC_XY_CRUISE": a.cruise_speed_m_s,
            "MPC_XY_VEL_MAX": a.max_speed_m_s,
            "MPC_Z_VEL_MAX_UP": a.climb_rate_m_s,
            "MPC_Z_VEL_MAX_DN": a.descent_rate_m_s,
        }
        self.params = ParamStore({**defaults, **cfg.params})
        self.params.on_change(self._param_changed)
        self.kin = Kinematics()
        self.battery = Battery(a)
        self._sync_battery_params()
        self.fence = VehicleFence()
        self.mav = mav or mavlink.MAVLink(None, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        self._send = send or (lambda m: None)
        self.mission = MissionServer(self.fence, self.send, self.mav)
        self._init_flight_state()
        self._init_link_state()
        self._apply_start_faults()

    def _init_flight_state(self) -> None:
        """Flight, failsafe and clock state of a vehicle just booted on the ground, disarmed, holding."""
        self.armed = False
        self.nav = Nav.HOLD
        self.landed = True
        self.target = (0.0, 0.0, 0.0)  # hold/reposition setpoint, local metres
        self.speed_override_m_s: float | None = None
        self.rtl_phase = ""
        self.rtl_phase_t_s = 0.0
        self.rtl_alt_m = 0.0  # RTL climb-to height, set when RTL starts
        self.t_sim_s = 0.0
        self.boot_wall_s = time.monotonic()
        self.armed_at_s = 0.0
        self.landed_at_s = 0.0
        self.link_down_until_wall_s = 0.0
        self.gcs_heartbeat_wall_s = 0.0  # last HEARTBEAT from a ground station (0: never seen)
        self.gcs_link_lost = False
        self.fence_breached = False
        self._fence_checked_s = 0.0
        self.bat_warned = 0  # 0 none, 1 low, 2 critical, 3 emergency
        self.failsafe = ""

    def _init_link_state(self) -> None:
        """Stream rates, records of what the ground sent, and the message/command dispatch tables."""
        self.default_rates_hz = RATE_PROFILES[self.cfg.rates]
        self.intervals_s: dict[int, float] = {mid: 1.0 / hz for mid, hz in self.default_rates_hz.items()}
        self.next_due_s: dict[int, float] = {mid: 0.0 for mid in self.intervals_s}
        self.next_due_s[mavlink.MAVLINK_MSG_ID_HEARTBEAT] = time.monotonic() + FIRST_HEARTBEAT_S
        self.commands: deque[Received] = deque(maxlen=2000)  # recent commands, for tests and logs
        self.statustexts: deque[str] = deque(maxlen=500)
        self.rx_counts: Counter[str] = Counter()  # message types received (what the ground sends)
        #: commands heard but not for this vehicle, by target system id (shared links, radio meshes)
        self.ignored_commands: Counter[int] = Counter()
        self.param_reads: deque[str] = deque(maxlen=500)  # names asked with PARAM_REQUEST_READ
        self.link_lost_hook: Callable[[bool], None] | None = None
        self._pending_after_param: list[Callable[[], None]] | None = None  # effects to run after a PARAM_VALUE echo
        self._builders = self._message_builders()
        self._handlers = self._command_handlers()
        self._latlon_cache: tuple[float, float, float, float] | None = None  # (t, lat, lon)

    def _apply_start_faults(self) -> None:
        """Faults set to act from boot (SIM_LINK_LOSS_S, SIM_BAT_STEP)."""
        lls = float(self.params["SIM_LINK_LOSS_S"])
        if lls > 0:
            self._start_link_loss(lls)
        if float(self.params["SIM_BAT_STEP"]) > 0:
            self.battery.step_pct(float(self.params["SIM_BAT_STEP"]))
            self.params.set("SIM_BAT_STEP", 0.0, notify=False)

    def _message_builders(self) -> dict[int, Callable[[], mavlink.MAVLink_message | None]]:
        """Message id -> the method that encodes its current value (the dispatch table of :meth:`build`)."""
        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._msg_heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._msg_sys_status,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._msg_global_position,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._msg_gps_raw,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._msg_attitude,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._msg_extended_sys_state,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._msg_battery,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._msg_home,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._msg_local_position,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self._msg_vfr_hud,
            mavlink.MAVLINK_MSG_ID_ALTITUDE: self._msg_altitude,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._msg_autopilot_version,
        }

    def _command_handlers(self) -> dict[int, Callable[[int | None, Params], Outcome]]:
        """MAV_CMD -> handler (the dispatch table of :meth:`_execute`); a command not here is UNSUPPORTED."""
        return {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_send_after(
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_send_after(mavlink.MAVLINK_MSG_ID_HOME_POSITION),
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            mavlink.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
        }

    # ------------------------------------------------------------------ state, for tests and the runner
    @property
    def lat_lon(self) -> tuple[float, float]:
        c = self._latlon_cache
        if c is not None and c[0] == self.kin.x_m and c[1] == self.kin.y_m:
            return c[2], c[3]
        lat, lon = self.frame.to_latlon(self.kin.x_m, self.kin.y_m)
        self._latlon_cache = (self.kin.x_m, self.kin.y_m, float(lat), float(lon))
        return float(lat), float(lon)

    @property
    def alt_rel_m(self) -> float:
        return self.kin.z_m

    @property
    def alt_amsl_m(self) -> float:
        return self.home[2] + self.kin.z_m

    @property
    def gps_ok(self) -> bool:
        return not int(self.params["SIM_GPS_LOSS"]) and int(self.params["SIM_GPS_USED"]) > 0

    @property
    def link_up(self) -> bool:
        return time.monotonic() >= self.link_down_until_wall_s

    def armable(self) -> tuple[bool, str]:
        """PX4 pre-arm checks that matter here (the PREARM_CHECK health bit)."""
        if int(self.params["SIM_NO_ARM"]):
            return False, "Preflight Fail: simulated pre-arm failure"
        if not self.gps_ok:
            return False, "Preflight Fail: GPS fix lost"
        if self.battery.remaining_frac <= float(self.params["BAT_CRIT_THR"]):
            return False, "Preflight Fail: low battery"
        if self.fence.active and int(self.params["GF_ACTION"]) > 0 and not self.fence.contains(*self.lat_lon):
            return False, "Preflight Fail: vehicle outside geofence"
        return True, ""

    @property
    def custom_mode(self) -> int:
        main, sub = MODE_OF_NAV[self.nav]
        return (main << 16) | (sub << 24)

    @property
    def landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.nav == Nav.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.nav == Nav.LAND or (self.nav == Nav.RTL and self.rtl_phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ outgoing
    def send(self, msg: mavlink.MAVLink_message) -> None:
        if self.link_up:
            self._send(msg)

    def statustext(self, severity: int, text: str) -> None:
        self.statustexts.append(text)
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_wall_s) * 1000) & 0xFFFFFFFF

    def build(self, msg_id: int) -> mavlink.MAVLink_message | None:
        """The current value of one telemetry message (None: not available now, or not simulated)."""
        builder = self._builders.get(msg_id)
        return builder() if builder is not None else None

    def _msg_heartbeat(self) -> mavlink.MAVLink_message:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if MODE_OF_NAV[self.nav][0] == MAIN_AUTO:
            base |= (
                mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        else:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.failsafe:
            state = mavlink.MAV_STATE_CRITICAL
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, self.cfg.autopilot, base, self.custom_mode, state, 3
        )

    def _msg_sys_status(self) -> mavlink.MAVLink_message:
        health = SENSORS
        if not self.gps_ok:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if not self.armable()[0]:
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        b = self.battery
        v_mv, i_ca, pct = int(b.voltage_v * 1000), int(b.current_a * 100), int(round(b.remaining_pct))
        return self.mav.sys_status_encode(SENSORS, SENSORS, health, 100, v_mv, i_ca, pct, 0, 0, 0, 0, 0, 0)

    def _msg_global_position(self) -> mavlink.MAVLink_message | None:
        if not self.gps_ok:
            return None  # PX4 stops publishing an invalid global position
        k = self.kin
        lat, lon = self.lat_lon
        hdg = int(math.degrees(k.yaw_rad) % 360 * 100)
        return self.mav.global_position_int_encode(
            self._boot_ms(),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(self.alt_amsl_m * 1000),
            int(k.z_m * 1000),
            int(k.vy_m_s * 100),
            int(k.vx_m_s * 100),
            int(-k.vz_m_s * 100),
            hdg,
        )

    def _msg_gps_raw(self) -> mavlink.MAVLink_message:
        k, now_us = self.kin, int(time.time() * 1e6)
        if not self.gps_ok:
            return self.mav.gps_raw_int_encode(now_us, mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 9999, 9999, 0, 0, 0)
        lat, lon = self.lat_lon
        return self.mav.gps_raw_int_encode(
            now_us,
            mavlink.GPS_FIX_TYPE_3D_FIX,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(self.alt_amsl_m * 1000),
            80,
            120,
            int(k.ground_speed_m_s * 100),
            int(math.degrees(k.yaw_rad) % 360 * 100),
            int(self.params["SIM_GPS_USED"]),
        )

    def _msg_attitude(self) -> mavlink.MAVLink_message:
        k = self.kin
        pitch = -math.radians(min(25.0, 2.0 * k.ground_speed_m_s))  # tilt into the travel, cosmetic
        yaw = (k.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        return self.mav.attitude_encode(self._boot_ms(), 0.0, pitch, yaw, 0.0, 0.0, 0.0)

    def _msg_extended_sys_state(self) -> mavlink.MAVLink_message:
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state)

    def _msg_battery(self) -> mavlink.MAVLink_message:
        b = self.battery
        cells = [min(65534, int(b.voltage_v * 1000))] + [65535] * 9
        return self.mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            2500,
            cells,
            int(b.current_a * 100),
            int(b.consumed_mah),
            int(b.used_j / 100),
            int(round(b.remaining_pct)),
        )

    def _msg_home(self) -> mavlink.MAVLink_message:
        lat, lon, alt = self.home
        q = [1.0, 0.0, 0.0, 0.0]
        return self.mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(alt * 1000),
            0.0,
            0.0,
            0.0,
            q,
            0.0,
            0.0,
            0.0,
            int(time.time() * 1e6),
        )

    def _msg_local_position(self) -> mavlink.MAVLink_message:
        k = self.kin
        return self.mav.local_position_ned_encode(self._boot_ms(), k.y_m, k.x_m, -k.z_m, k.vy_m_s, k.vx_m_s, -k.vz_m_s)

    def _msg_vfr_hud(self) -> mavlink.MAVLink_message:
        k = self.kin
        hdg = int(math.degrees(k.yaw_rad) % 360)
        throttle = 50 if self.armed else 0
        return self.mav.vfr_hud_encode(k.ground_speed_m_s, k.ground_speed_m_s, hdg, throttle, self.alt_amsl_m, k.vz_m_s)

    def _msg_altitude(self) -> mavlink.MAVLink_message:
        a, z = self.alt_amsl_m, self.kin.z_m
        return self.mav.altitude_encode(int(time.time() * 1e6), a, a, z, z, z, float("nan"))

    def _msg_autopilot_version(self) -> mavlink.MAVLink_message:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        )
        # flight_sw_version 1.16.0 release (major<<24 | minor<<16 | patch<<8 | type 255)
        uid = 0x5349_544C_0000_0000 | self.system_id
        sw = (1 << 24) | (16 << 16) | (0 << 8) | 255
        return self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)

    def emit_due(self, now_wall_s: float) -> None:
        """Send every stream whose interval has elapsed."""
        if not self.link_up:
            return
        for mid, due in self.next_due_s.items():
            if now_wall_s >= due:
                iv = self.intervals_s[mid]
                # Catch up without bursts: next slot after now.
                self.next_due_s[mid] = due + iv if now_wall_s - due < iv else now_wall_s + iv
                msg = self.build(mid)
                if msg is not None:
                    self._send(msg)

    # ------------------------------------------------------------------ incoming
    def handle(self, m: mavlink.MAVLink_message) -> None:
        if not self.link_up:
            return
        ts = getattr(m, "target_system", 0)
        if ts not in (0, self.system_id):
            self.ignored_commands[int(ts)] += m.get_type() in ("COMMAND_LONG", "COMMAND_INT")
            return
        t = m.get_type()
        self.rx_counts[t] += 1
        if t == "HEARTBEAT":
            if m.type == mavlink.MAV_TYPE_GCS:
                self.gcs_heartbeat_wall_s = time.monotonic()
                self.gcs_link_lost = False
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._command_for_me(int(m.command), ts, int(m.target_component)):
                self.ignored_commands[int(ts)] += 1  # PX4: silently ignored, no ACK
            elif t == "COMMAND_LONG":
                self._command(
                    m, int(m.command), None, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
                )
            else:
                self._command(m, int(m.command), int(m.frame), (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z))
        elif t.startswith("PARAM_"):
            self._param_message(m)
        elif t.startswith("MISSION_"):
            drop = int(self.params["SIM_MIS_DROP"])
            if drop > 0:  # fault: lost on the way, as on a busy shared port
                self.params.set("SIM_MIS_DROP", drop - 1, notify=False)
            else:
                self.mission.handle(m, time.monotonic())
        elif t == "PING":
            if m.target_system == 0 and m.target_component == 0:  # a request: answer it, as PX4 does
                self.send(self.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()))
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.send(self.mav.timesync_encode(time.monotonic_ns(), m.ts1))

    def _command_for_me(self, cmd: int, target_system: int, target_component: int) -> bool:
        """PX4 ``MavlinkReceiver::evaluate_target_ok``: capability queries may be broadcast (system 0);
        every other command must name this system, and this component or all components (0)."""
        if cmd in BROADCAST_COMMANDS:
            return target_system in (0, self.system_id)
        return target_system == self.system_id and target_component in (0, self.cfg.component_id)

    def _ack(self, m: mavlink.MAVLink_message, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _command(self, m: mavlink.MAVLink_message, cmd: int, frame: int | None, p: tuple) -> None:
        reject = int(self.params["SIM_CMD_REJECT"])
        after: Callable[[], None] | None = None
        if frame is not None and frame != mavlink.MAV_FRAME_GLOBAL_INT:
            result = MAV_RESULT_UNSUPPORTED_MAV_FRAME
        elif reject == -1 or (reject > 0 and reject == cmd):
            result = mavlink.MAV_RESULT_DENIED
        else:
            try:
                result, after = self._execute(cmd, frame, p)
            except Exception as err:  # a bad command must never kill the vehicle
                result = mavlink.MAV_RESULT_FAILED
                self.statustext(mavlink.MAV_SEVERITY_ERROR, f"command {cmd} failed: {err}"[:50])
        self.commands.append(Received(time.monotonic(), m.get_type(), cmd, frame, result, tuple(p)))
        if self.cfg.log_commands:
            print(
                f"sitl[{self.system_id}] {m.get_type()} cmd={cmd} frame={frame} params={tuple(p)} -> result {result}",
                flush=True,
            )
        self._ack(m, cmd, result)
        if result == mavlink.MAV_RESULT_ACCEPTED and after is not None:
            after()

    def _execute(self, cmd: int, frame: int | None, p: Params) -> Outcome:
        """Carry out a command; returns the MAV_RESULT and an optional action to run after the ACK."""
        handler = self._handlers.get(cmd)
        return handler(frame, p) if handler is not None else (mavlink.MAV_RESULT_UNSUPPORTED, None)

    def _cmd_arm_disarm(self, _frame: int | None, p: Params) -> Outcome:
        force = _int(p[1]) == FORCE_MAGIC
        if p[0] >= 0.5:
            if self.armed:
                return A, None
            ok, why = self.armable()
            if not ok and not force:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, why)
                return T, None
            self.armed, self.armed_at_s = True, self.t_sim_s
            if self.nav == Nav.TAKEOFF and self.landed:
                self.landed = False  # armed in Takeoff mode: PX4 climbs right away
            else:
                self.target = (self.kin.x_m, self.kin.y_m, self.kin.z_m)
            return A, None
        if not self.armed:
            return A, None
        if not self.landed and not force:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return T, None
        self._disarm()
        return A, None

    def _cmd_takeoff(self, _frame: int | None, p: Params) -> Outcome:
        # PX4 commander only switches to AUTO_TAKEOFF (accepted even disarmed: the climb starts
        # when the vehicle is armed in that mode); it needs a valid global position.
        if not self.gps_ok:
            return T, None
        alt_rel = float(self.params["MIS_TAKEOFF_ALT"]) if not math.isfinite(p[6]) else p[6] - self.home[2]
        self.target = (self.kin.x_m, self.kin.y_m, max(alt_rel, 1.0))
        self.nav = Nav.TAKEOFF
        if self.armed:
            self.landed = False
        return A, None

    def _cmd_land(self, _frame: int | None, _p: Params) -> Outcome:
        self.nav = Nav.LAND
        return A, None

    def _cmd_rtl(self, _frame: int | None, _p: Params) -> Outcome:
        return self._set_nav(Nav.RTL), None

    def _cmd_set_mode(self, _frame: int | None, p: Params) -> Outcome:
        return self._set_mode(_int(p[0]), _int(p[1]), _int(p[2])), None

    def _cmd_change_speed(self, _frame: int | None, p: Params) -> Outcome:
        if p[1] > 0:
            self.speed_override_m_s = min(float(p[1]), float(self.params["MPC_XY_VEL_MAX"]))
        elif p[1] == -2 or p[1] == 0:
            self.speed_override_m_s = None
        return A, None

    def _cmd_request_message(self, _frame: int | None, p: Params) -> Outcome:
        mid = _int(p[0])
        if mid in self.intervals_s or mid in ON_REQUEST:
            return A, (lambda: self._send_now(mid))
        return D, None

    def _cmd_send_after(self, mid: int) -> Callable[[int | None, Params], Outcome]:
        return lambda _frame, _p: (A, lambda: self._send_now(mid))

    def _cmd_set_interval(self, _frame: int | None, p: Params) -> Outcome:
        return self._set_interval(_int(p[0]), float(p[1]) if math.isfinite(p[1]) else 0.0), None

    def _cmd_get_interval(self, _frame: int | None, p: Params) -> Outcome:
        mid = _int(p[0])
        if mid not in self.intervals_s:
            return D, None
        iv = self.intervals_s[mid]
        return A, (lambda: self.send(self.mav.message_interval_encode(mid, -1 if math.isinf(iv) else int(iv * 1e6))))

    def _cmd_set_home(self, frame: int | None, p: Params) -> Outcome:
        if p[0] >= 0.5:
            lat, lon = self.lat_lon
            self._move_home(lat, lon, self.alt_amsl_m)
        else:
            lat, lon = (p[4] * 1e-7, p[5] * 1e-7) if frame is not None else (p[4], p[5])
            self._move_home(float(lat), float(lon), float(p[6]))
        return A, None

    def _send_now(self, mid: int) -> None:
        msg = self.build(mid)
        if msg is not None:
            self.send(msg)

    def _set_interval(self, mid: int, interval_us: float) -> int:
        if mid not in self.default_rates_hz:
            return mavlink.MAV_RESULT_DENIED
        if interval_us < 0:
            self.intervals_s[mid] = math.inf
            self.next_due_s[mid] = math.inf
        else:
            iv = 1.0 / self.default_rates_hz[mid] if interval_us == 0 else max(interval_us * 1e-6, 0.005)
            self.intervals_s[mid] = iv
            self.next_due_s[mid] = time.monotonic()
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_mode(self, base: int, main: int, sub: int) -> int:
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if main == MAIN_AUTO:
            nav = {SUB_LOITER: Nav.HOLD, SUB_RTL: Nav.RTL, SUB_LAND: Nav.LAND, SUB_TAKEOFF: Nav.TAKEOFF}.get(sub)
            if nav is None:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no mission in this simulator; READY etc.
            return self._set_nav(nav)
        if main in (MAIN_POSCTL, MAIN_ALTCTL):
            return self._set_nav(Nav.POSCTL)
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # manual/acro/offboard need inputs we do not simulate

    def _set_nav(self, nav: Nav) -> int:
        """Mode switch with PX4's main preconditions."""
        if nav in (Nav.HOLD, Nav.POSCTL):
            if not self.gps_ok and nav == Nav.HOLD:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.target = (self.kin.x_m, self.kin.y_m, self.kin.z_m)
        elif nav == Nav.RTL:
            if not self.gps_ok:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._start_rtl()
            return mavlink.MAV_RESULT_ACCEPTED
        elif nav == Nav.TAKEOFF:
            if not self.gps_ok:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.target = (self.kin.x_m, self.kin.y_m, max(1.0, float(self.params["MIS_TAKEOFF_ALT"])))
            if self.armed:
                self.landed = False
        self.nav = nav
        return mavlink.MAV_RESULT_ACCEPTED

    def _reposition(self, frame: int | None, p: Params) -> Outcome:
        if frame is not None:
            if int(p[4]) == INT32_MAX or int(p[5]) == INT32_MAX:
                return mavlink.MAV_RESULT_DENIED, None
            lat, lon = p[4] * 1e-7, p[5] * 1e-7
        else:
            if not (math.isfinite(p[4]) and math.isfinite(p[5])):
                return mavlink.MAV_RESULT_DENIED, None
            lat, lon = float(p[4]), float(p[5])
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return mavlink.MAV_RESULT_DENIED, None
        alt_amsl = float(p[6]) if math.isfinite(p[6]) else self.alt_amsl_m
        speed = float(p[0])
        # PX4 commander: param2 must request the mode switch (bit 0) and nothing else, else UNSUPPORTED
        if _int(p[1]) != mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return mavlink.MAV_RESULT_UNSUPPORTED, None
        change_mode = True
        if not self.gps_ok:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None

        def navigator() -> None:  # runs after the ACK, like PX4's navigator after commander accepted
            if change_mode and self.nav != Nav.HOLD:
                self.nav = Nav.HOLD
                self.target = (self.kin.x_m, self.kin.y_m, self.kin.z_m)
            if not self.armed:
                return  # PX4: reposition setpoints are only taken while armed
            alt_rel = alt_amsl - self.home[2]
            max_v = float(self.params["GF_MAX_VER_DIST"])
            if (self.fence.active and not self.fence.contains(lat, lon)) or (max_v > 0 and alt_rel > max_v):
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Reposition is outside geofence")
                return
            if self.landed and alt_rel <= 0.5:
                return
            if speed > 0 and math.isfinite(speed):
                self.speed_override_m_s = min(speed, float(self.params["MPC_XY_VEL_MAX"]))
            x, y = self.frame.to_xy(lat, lon)
            self.target = (float(x), float(y), max(alt_rel, 0.5))
            self.landed = False  # armed on the ground: PX4 takes off toward the target
            self.nav = Nav.HOLD

        return mavlink.MAV_RESULT_ACCEPTED, navigator

    def _move_home(self, lat: float, lon: float, alt_amsl: float) -> None:
        cur_lat, cur_lon = self.lat_lon
        cur_amsl = self.alt_amsl_m
        self.frame = LocalFrame(lat, lon)
        self.home = (lat, lon, alt_amsl)
        x, y = self.frame.to_xy(cur_lat, cur_lon)
        self.kin.x_m, self.kin.y_m, self.kin.z_m = float(x), float(y), cur_amsl - alt_amsl
        self._latlon_cache = None
        self.target = (self.kin.x_m, self.kin.y_m, self.kin.z_m)

    # ------------------------------------------------------------------ parameters
    def _param_message(self, m: mavlink.MAVLink_message) -> None:
        t = m.get_type()
        if t == "PARAM_REQUEST_LIST":
            for p in self.params.items():
                self.send(self.mav.param_value_encode(*self.params.value_fields(p)))
        elif t == "PARAM_REQUEST_READ":
            name = _param_name(m.param_id)
            asked = self.params.by_index(m.param_index) if m.param_index >= 0 else self.params.param(name)
            self.param_reads.append(name if m.param_index < 0 else f"#{m.param_index}")
            if asked is not None:
                self.send(self.mav.param_value_encode(*self.params.value_fields(asked)))
        elif t == "PARAM_SET":
            target = self.params.param(_param_name(m.param_id))
            if target is None:
                return  # PX4 ignores unknown names; the ground times out
            value = decode_value(m.param_value, m.param_type, target.is_int)
            echo = self.mav.param_value_encode
            if isinstance(value, float) and not math.isfinite(value):
                # refused: echo the unchanged value so the ground sees the set did not take
                self.send(echo(*self.params.value_fields(target)))
                return
            self._set_then(target.name, value, lambda: self.send(echo(*self.params.value_fields(target))))

    def set_param(self, name: str, value: float | int) -> None:
        """In-process parameter write (tests, demo): same effects as a PARAM_SET."""
        self._set_then(name, value, lambda: None)

    def _set_then(self, name: str, value: float | int, echo: Callable[[], None]) -> None:
        """Set a parameter, send the echo, then run the effects its change hooks deferred (a link loss
        must start after the PARAM_VALUE that acknowledges it went out)."""
        self._pending_after_param = []
        try:
            self.params.set(name, value)
            echo()
            pending = self._pending_after_param
        finally:
            self._pending_after_param = None
        for f in pending:
            f()

    def _after_param(self, f: Callable[[], None]) -> None:
        if self._pending_after_param is None:
            f()
        else:
            self._pending_after_param.append(f)

    def _param_changed(self, name: str, value: float | int) -> None:
        if name == "SIM_LINK_LOSS_S" and float(value) > 0:
            # The PARAM_VALUE echo goes out first, then the link goes quiet.
            self._after_param(lambda: self._start_link_loss(float(value)))
        elif name == "SIM_BAT_STEP" and float(value) > 0:
            self._after_param(lambda: self._battery_step(float(value)))
        elif name.startswith("BAT1_") or name == "SIM_BAT_MIN_PCT":
            self._sync_battery_params()
        elif name in ("SIM_GPS_LOSS", "SIM_GPS_USED") and not self.gps_ok and not self.landed:
            self._after_param(lambda: self._failsafe("GPS lost: landing", Nav.LAND))

    def _battery_step(self, pct: float) -> None:
        self.battery.step_pct(pct)
        self.params.set("SIM_BAT_STEP", 0.0, notify=False)

    def _sync_battery_params(self) -> None:
        b, p = self.battery, self.params
        b.n_cells, b.v_charged, b.v_empty = int(p["BAT1_N_CELLS"]), float(p["BAT1_V_CHARGED"]), float(p["BAT1_V_EMPTY"])
        b.r_internal_ohm, b.min_pct = float(p["BAT1_R_INTERNAL"]), float(p["SIM_BAT_MIN_PCT"])

    def _start_link_loss(self, duration_s: float) -> None:
        self.link_down_until_wall_s = time.monotonic() + duration_s
        self.params.set("SIM_LINK_LOSS_S", 0.0, notify=False)
        if self.link_lost_hook:
            self.link_lost_hook(True)

    # ------------------------------------------------------------------ flight
    def _disarm(self) -> None:
        self.armed = False
        self.kin.stop()
        self.speed_override_m_s = None
        self.nav = Nav.HOLD if self.nav != Nav.POSCTL else Nav.POSCTL
        self.rtl_phase = ""
        self.failsafe = ""

    def _failsafe(self, text: str, nav: Nav) -> None:
        self.failsafe = text
        self.statustext(mavlink.MAV_SEVERITY_CRITICAL, text)
        if nav == Nav.RTL and self.gps_ok:
            self._start_rtl()
        elif nav == Nav.HOLD:
            self.target = (self.kin.x_m, self.kin.y_m, self.kin.z_m)
            self.nav = Nav.HOLD
        else:
            self.nav = Nav.LAND

    def _start_rtl(self) -> None:
        self.nav = Nav.RTL
        if self.landed:
            self.rtl_phase = "land"
            return
        ret_alt = float(self.params["RTL_RETURN_ALT"])
        near = self.kin.horizontal_distance_to(0.0, 0.0) < float(self.params["RTL_MIN_DIST"])
        self.rtl_alt_m = self.kin.z_m if near else max(self.kin.z_m, ret_alt)
        self.rtl_phase = "climb"

    def _speed(self) -> float:
        cruise = float(self.params["MPC_XY_CRUISE"]) if self.speed_override_m_s is None else self.speed_override_m_s
        return min(cruise, float(self.params["MPC_XY_VEL_MAX"]))

    def _land_rate(self) -> float:
        p = self.params
        return float(p["MPC_LAND_SPEED"]) if self.kin.z_m < float(p["MPC_LAND_ALT1"]) else float(p["MPC_Z_VEL_MAX_DN"])

    def tick(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` simulated seconds."""
        self.t_sim_s += dt_s
        p, k = self.params, self.kin
        self.mission.tick(time.monotonic())
        acc = float(p["MPC_ACC_HOR"])
        climb, descent = float(p["MPC_Z_VEL_MAX_UP"]), float(p["MPC_Z_VEL_MAX_DN"])
        if not self.armed or self.landed:
            k.stop()
            self._auto_disarm()
        elif self.nav == Nav.TAKEOFF:
            tx, ty, tz = self.target
            k.step(dt_s, tx, ty, tz, self._speed(), float(p["MPC_TKO_SPEED"]), descent, acc)
            if abs(k.z_m - tz) < 0.3:
                self.nav = Nav.HOLD  # PX4 switches to Hold (AUTO_LOITER) after takeoff
                self.target = (k.x_m, k.y_m, tz)
        elif self.nav in (Nav.HOLD, Nav.POSCTL):
            tx, ty, tz = self.target
            k.step(dt_s, tx, ty, tz, self._speed(), climb, descent, acc)
        elif self.nav == Nav.LAND:
            k.step(dt_s, k.x_m, k.y_m, -1.0, self._speed(), climb, self._land_rate(), acc)
        elif self.nav == Nav.RTL:
            self._tick_rtl(dt_s, acc, climb, descent)
        self._touchdown()
        airborne = not self.landed
        pw = self.battery.power_w(self.armed, airborne, k.ground_speed_m_s, k.vz_m_s)
        self.battery.drain(dt_s, pw, float(p["SIM_BAT_DRAIN"]))
        self._check_battery()
        if airborne and self.armed:
            self._check_gcs_link()
        if airborne and self.armed and self.t_sim_s - self._fence_checked_s >= FENCE_CHECK_S:
            self._fence_checked_s = self.t_sim_s
            self._check_fence()

    def _auto_disarm(self) -> None:
        """PX4's COM_DISARM_PRFLT (armed, never took off) and COM_DISARM_LAND (landed) disarms."""
        p = self.params
        prflt = float(p["COM_DISARM_PRFLT"])
        if self.armed and prflt > 0 and self.t_sim_s - self.armed_at_s > prflt:
            if self.landed_at_s <= self.armed_at_s:
                self.statustext(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto preflight disarming")
            self._disarm()
        if (
            self.armed
            and self.landed
            and self.landed_at_s > self.armed_at_s
            and self.t_sim_s - self.landed_at_s > float(p["COM_DISARM_LAND"])
        ):
            self._disarm()

    def _touchdown(self) -> None:
        """Reaching the ground while landing (or holding a setpoint at or below it) lands the vehicle."""
        k = self.kin
        descending = self.nav in (Nav.LAND, Nav.RTL, Nav.HOLD, Nav.POSCTL)
        if not self.landed and self.armed and k.z_m <= 0.0 and k.vz_m_s <= 0.0 and descending:
            if self.nav in (Nav.LAND, Nav.RTL) or self.target[2] <= 0:
                k.z_m = 0.0
                k.stop()
                self.landed = True
                self.landed_at_s = self.t_sim_s
                if self.nav == Nav.RTL:
                    self.rtl_phase = ""
        if k.z_m < 0.0:
            k.z_m = 0.0

    def _tick_rtl(self, dt_s: float, acc: float, climb: float, descent: float) -> None:
        k, p = self.kin, self.params
        if self.rtl_phase == "climb":
            k.step(dt_s, k.x_m, k.y_m, self.rtl_alt_m, self._speed(), climb, descent, acc)
            if k.z_m >= self.rtl_alt_m - 0.3:
                self.rtl_phase = "return"
        elif self.rtl_phase == "return":
            k.step(dt_s, 0.0, 0.0, self.rtl_alt_m, self._speed(), climb, descent, acc)
            if k.horizontal_distance_to(0.0, 0.0) < 0.5 and k.ground_speed_m_s < 0.5:
                self.rtl_phase = "descend"
        elif self.rtl_phase == "descend":
            alt = min(self.rtl_alt_m, float(p["RTL_DESCEND_ALT"]))
            k.step(dt_s, 0.0, 0.0, alt, self._speed(), climb, descent, acc)
            if abs(k.z_m - alt) < 0.3:
                self.rtl_phase, self.rtl_phase_t_s = "loiter", self.t_sim_s
        elif self.rtl_phase == "loiter":
            k.step(dt_s, 0.0, 0.0, k.z_m, self._speed(), climb, descent, acc)
            delay = float(p["RTL_LAND_DELAY"])
            if delay >= 0 and self.t_sim_s - self.rtl_phase_t_s >= delay:
                self.rtl_phase = "land"
        elif self.rtl_phase == "land":
            k.step(dt_s, 0.0, 0.0, -1.0, self._speed(), climb, self._land_rate(), acc)

    def _check_battery(self) -> None:
        p, frac = self.params, self.battery.remaining_frac
        act = int(p["COM_LOW_BAT_ACT"])
        if frac <= float(p["BAT_EMERGEN_THR"]) and self.bat_warned < 3:
            self.bat_warned = 3
            if act in (2, 3) and not self.landed and self.armed:
                self._failsafe("Emergency battery level! Landing", Nav.LAND)
            else:
                self.statustext(mavlink.MAV_SEVERITY_EMERGENCY, "Emergency battery level!")
        elif frac <= float(p["BAT_CRIT_THR"]) and self.bat_warned < 2:
            self.bat_warned = 2
            if act == 3 and not self.landed and self.armed:
                self._failsafe("Critical battery level! Returning home", Nav.RTL)
            elif act == 2 and not self.landed and self.armed:
                self._failsafe("Critical battery level! Landing", Nav.LAND)
            else:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Critical battery level!")
        elif frac <= float(p["BAT_LOW_THR"]) and self.bat_warned < 1:
            self.bat_warned = 1
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "Low battery level!")

    def _check_gcs_link(self) -> None:
        """PX4's data link loss failsafe: no GCS heartbeat for COM_DL_LOSS_T -> NAV_DLL_ACT (once)."""
        act = int(self.params["NAV_DLL_ACT"])
        if act <= 0 or self.gcs_link_lost or self.gcs_heartbeat_wall_s == 0.0:
            return
        if time.monotonic() - self.gcs_heartbeat_wall_s < float(self.params["COM_DL_LOSS_T"]):
            return
        self.gcs_link_lost = True
        nav = {1: Nav.HOLD, 2: Nav.RTL, 3: Nav.LAND}.get(act, Nav.LAND)
        self._failsafe("Connection to ground station lost", nav)

    def _check_fence(self) -> None:
        p = self.params
        max_h, max_v = float(p["GF_MAX_HOR_DIST"]), float(p["GF_MAX_VER_DIST"])
        outside = (max_v > 0 and self.kin.z_m > max_v + 0.5) or (
            max_h > 0 and self.kin.horizontal_distance_to(0, 0) > max_h
        )
        if not outside and self.fence.active:
            outside = not self.fence.contains(*self.lat_lon)
        if not outside:
            self.fence_breached = False
            return
        if self.fence_breached:
            return
        self.fence_breached = True
        action = int(p["GF_ACTION"])
        if action == 0:
            return
        if action == 1:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Geofence violation! Warning")
        elif action == 2:
            self._failsafe("Geofence violation! Holding", Nav.HOLD)
        elif action == 3:
            self._failsafe("Geofence violation! Returning", Nav.RTL)
        else:  # 4 terminate and 5 land both end on the ground here
            self._failsafe("Geofence violation! Landing", Nav.LAND)


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def _int(x: float) -> int:
    """A float command parameter as an int (NaN, the MAVLink 'unset', reads as 0)."""
    return int(round(x)) if math.isfinite(x) else 0
