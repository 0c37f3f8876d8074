"""One UAV-BS: its own MAVSDK ``Mavsdk`` + ``System`` + plugins, every call bounded by a timeout.

Why it is built this way (MAVSDK 4.1.0, native ctypes binding):

* **Isolation.** Each vehicle gets its own ``Mavsdk`` instance (own connection,
  own callback thread) *and its own thread pool* for MAVSDK's blocking calls.
  The ``mavsdk.asyncio`` wrappers (``ActionAsync``, ``GeofenceAsync``,
  ``MavlinkDirectAsync``) run every call with ``run_in_executor(None, ...)`` on
  the event loop's shared default executor (``min(32, cpus + 4)`` threads -- 6
  on this machine): a handful of wedged calls would starve the whole fleet. So
  we drive the same native plugin classes those wrappers wrap
  (``mavsdk.plugins.*``) through a per-vehicle ``ThreadPoolExecutor``. A call
  that outlives its timeout keeps its thread; once all of a vehicle's threads
  are stuck the vehicle is *wedged*: further calls fail at once instead of
  queueing, and the rest of the fleet is untouched (``tests/fly/test_isolation.py``).
* **Reposition.** ``Action.goto_location`` in 4.1.0 sends DO_REPOSITION as
  COMMAND_INT with frame 0; current PX4 answers MAV_RESULT 9 (unsupported frame),
  MAVSDK retries and fires the result callback several times, and the blocking
  wrapper wedges MAVSDK's callback thread. We send the COMMAND_INT ourselves
  through ``MavlinkDirect.send_command``: command 192, frame
  ``MAV_FRAME_GLOBAL_INT`` (5), lat/lon * 1e7, altitude AMSL, param2 =
  ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE`` (ArduPilot needs it to switch to
  GUIDED; PX4 accepts it), and read the MAV_RESULT of the COMMAND_ACK ourselves.
* **Teardown order.** Plugins are destroyed before their ``System`` and the
  ``System`` before its ``Mavsdk``; the other way round libmavsdk aborts.
* **Telemetry** arrives on MAVSDK's callback thread; the callbacks only store
  the latest values with a monotonic timestamp in :class:`Telemetry` (plain
  attribute writes, atomic under the GIL), so the controller reads state
  without any MAVSDK call at all.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

from ..config import Fleet, Vehicle
from ..geo import distance_m

MAV_CMD_DO_REPOSITION = 192
MAV_FRAME_GLOBAL_INT = 5
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "COMMAND_UNSUPPORTED_MAV_FRAME",
}


@dataclass
class CommandResult:
    """Outcome of one vehicle call: never an exception, so a fleet-wide gather cannot lose a vehicle."""

    vehicle: str
    command: str
    ok: bool
    result: str  # "SUCCESS", "TIMEOUT", "WEDGED", an ActionResult/GeofenceResult name, or a MAV_RESULT name
    latency_s: float
    mav_result: int | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Telemetry:
    """Latest telemetry of one vehicle, written by MAVSDK's callback thread; ``*_at`` are ``time.monotonic()``."""

    lat: float = math.nan
    lon: float = math.nan
    alt_amsl_m: float = math.nan
    rel_alt_m: float = math.nan
    position_at: float = -math.inf
    battery_pct: float = math.nan
    voltage_v: float = math.nan
    battery_at: float = -math.inf
    in_air: bool = False
    armed: bool = False
    flight_mode: str = "UNKNOWN"
    landed_state: str = "UNKNOWN"
    health_ok: bool = False  # global position + home position ok
    armable: bool = False
    home_lat: float = math.nan
    home_lon: float = math.nan
    home_amsl_m: float = math.nan
    heartbeat_at: float = -math.inf
    heartbeats: int = 0
    connected: bool = False
    status_texts: deque = field(default_factory=lambda: deque(maxlen=20))

    def link_age_s(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.heartbeat_at

    def snapshot(self) -> dict[str, Any]:
        now = time.monotonic()
        return {
            "lat": self.lat,
            "lon": self.lon,
            "alt_amsl_m": self.alt_amsl_m,
            "rel_alt_m": self.rel_alt_m,
            "battery_pct": self.battery_pct,
            "in_air": self.in_air,
            "armed": self.armed,
            "flight_mode": self.flight_mode,
            "landed_state": self.landed_state,
            "health_ok": self.health_ok,
            "armable": self.armable,
            "link_age_s": round(self.link_age_s(now), 3) if self.heartbeats else None,
            "position_age_s": round(now - self.position_at, 3) if math.isfinite(self.position_at) else None,
        }


class VehicleError(Exception):
    """A vehicle could not be connected or prepared; the message names the vehicle and the reason."""


class UavLink:
    """One UAV-BS as the controller sees it. Create, ``await connect()``, command, ``await close()``."""

    def __init__(self, vehicle: Vehicle, fleet: Fleet, threads: int = 3) -> None:
        self.cfg = vehicle
        self.fleet = fleet
        self.id = vehicle.id
        self.system_id = vehicle.system_id
        self.tel = Telemetry()
        self.threads = threads
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix=f"mavsdk-{vehicle.id}")
        self._busy = 0
        self._busy_lock = threading.Lock()
        self._mavsdk: Any = None
        self._system: Any = None
        self._plugins: dict[str, Any] = {}
        self.autopilot: str = "unknown"

    # ------------------------------------------------------------------ plumbing
    @property
    def wedged(self) -> bool:
        """Every worker thread is stuck in a MAVSDK call that outlived its timeout."""
        return self._busy >= self.threads

    @property
    def busy_threads(self) -> int:
        return self._busy

    def _release(self, _fut: Any) -> None:
        with self._busy_lock:
            self._busy -= 1

    async def _blocking(self, fn: Callable[..., Any], *args: Any, timeout_s: float) -> Any:
        """Run one blocking MAVSDK call on this vehicle's own threads, bounded by ``timeout_s``.

        Raises ``asyncio.TimeoutError`` on timeout (the thread stays busy until
        MAVSDK returns) and :class:`WedgedError` when no thread is free.
        """
        with self._busy_lock:
            if self._busy >= self.threads:
                raise WedgedError(f"{self.id}: all {self.threads} MAVSDK threads are stuck in earlier calls")
            self._busy += 1
        try:
            cf = self._pool.submit(fn, *args)
        except RuntimeError:  # pool shut down
            self._release(None)
            raise WedgedError(f"{self.id}: vehicle closed") from None
        cf.add_done_callback(self._release)
        return await asyncio.wait_for(asyncio.wrap_future(cf), timeout_s)

    async def _command(
        self, name: str, fn: Callable[..., Any], *args: Any, timeout_s: float | None = None
    ) -> CommandResult:
        """A MAVSDK action call as a :class:`CommandResult` (ok when the plugin reports SUCCESS)."""
        timeout_s = self.fleet.timeouts.command_s if timeout_s is None else timeout_s
        t0 = time.monotonic()
        if self._plugins.get("action") is None:
            return CommandResult(self.id, name, False, "NOT_CONNECTED", 0.0)
        try:
            await self._blocking(fn, *args, timeout_s=timeout_s)
            return CommandResult(self.id, name, True, "SUCCESS", time.monotonic() - t0)
        except TimeoutError:
            return CommandResult(
                self.id, name, False, "TIMEOUT", time.monotonic() - t0, detail=f"no answer within {timeout_s:g} s"
            )
        except WedgedError as err:
            return CommandResult(self.id, name, False, "WEDGED", time.monotonic() - t0, detail=str(err))
        except Exception as err:  # MAVSDK's ActionError etc.: the result enum says why
            res = getattr(getattr(err, "result", None), "name", type(err).__name__)
            return CommandResult(self.id, name, False, str(res), time.monotonic() - t0, detail=str(err)[:200])

    # ------------------------------------------------------------------ connect
    async def connect(self, timeout_s: float | None = None) -> None:
        """Open this vehicle's own MAVSDK instance, wait for its autopilot, check the system id, subscribe.

        Raises :class:`VehicleError` on timeout, a wrong system id, or an
        autopilot other than the configured one.
        """
        from mavsdk import Configuration, Mavsdk
        from mavsdk.component_type import ComponentType

        timeout_s = self.fleet.timeouts.connect_s if timeout_s is None else timeout_s
        loop = asyncio.get_running_loop()
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await self._blocking(self._mavsdk.add_any_connection_with_handle, self.cfg.connection, timeout_s=timeout_s)
        except TimeoutError:
            raise VehicleError(f"{self.id}: opening {self.cfg.connection} timed out") from None
        except ConnectionError as err:
            raise VehicleError(f"{self.id}: cannot open {self.cfg.connection}: {err}") from None
        fut: asyncio.Future = loop.create_future()

        def found(system: Any) -> None:  # MAVSDK callback thread
            loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(system))

        handle = self._mavsdk.first_autopilot_async(float(timeout_s), found)
        try:
            system = await asyncio.wait_for(fut, timeout_s + 1.0)
        except TimeoutError:
            system = None
        finally:
            self._mavsdk.cancel_first_autopilot(handle)
        if system is None:
            raise VehicleError(f"{self.id}: no autopilot heard on {self.cfg.connection} within {timeout_s:g} s")
        seen = system.get_system_id()
        if seen != self.system_id:
            raise VehicleError(
                f"{self.id}: autopilot on {self.cfg.connection} has system id {seen}, fleet file says {self.system_id}"
            )
        self.autopilot = system.autopilot_type().name.lower()
        if self.cfg.autopilot != "auto" and self.autopilot != self.cfg.autopilot:
            raise VehicleError(
                f"{self.id}: heartbeat says autopilot {self.autopilot}, fleet file says {self.cfg.autopilot}"
            )
        self._system = system
        self._subscribe(system)

    def _subscribe(self, system: Any) -> None:
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.geofence import Geofence
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry as TelemetryPlugin

        tel = self.tel
        p = {
            "telemetry": TelemetryPlugin(system),
            "action": Action(system),
            "geofence": Geofence(system),
            "direct": MavlinkDirect(system),
        }
        self._plugins = p
        t = p["telemetry"]
        now = time.monotonic

        def on_position(pos: Any, _ud: Any) -> None:
            tel.lat, tel.lon = pos.latitude_deg, pos.longitude_deg
            tel.alt_amsl_m, tel.rel_alt_m = pos.absolute_altitude_m, pos.relative_altitude_m
            tel.position_at = now()

        def on_battery(b: Any, _ud: Any) -> None:
            tel.battery_pct = b.remaining_percent  # MAVSDK 4.x: 0..100
            tel.voltage_v = b.voltage_v
            tel.battery_at = now()

        def on_home(h: Any, _ud: Any) -> None:
            tel.home_lat, tel.home_lon, tel.home_amsl_m = h.latitude_deg, h.longitude_deg, h.absolute_altitude_m

        def on_health(h: Any, _ud: Any) -> None:
            tel.health_ok = bool(h.is_global_position_ok and h.is_home_position_ok)
            tel.armable = bool(h.is_armable)

        def on_status(s: Any, _ud: Any) -> None:
            tel.status_texts.append((round(time.time(), 3), s.type.name, s.text))

        def on_heartbeat(msg: Any, _ud: Any) -> None:
            if msg.system_id == self.system_id and msg.component_id == 1:
                tel.heartbeat_at = now()
                tel.heartbeats += 1

        def on_connected(c: bool, _ud: Any) -> None:
            tel.connected = bool(c)

        t.subscribe_position(on_position)
        t.subscribe_battery(on_battery)
        t.subscribe_home(on_home)
        t.subscribe_health(on_health)
        t.subscribe_in_air(lambda v, _ud: setattr(tel, "in_air", bool(v)))
        t.subscribe_armed(lambda v, _ud: setattr(tel, "armed", bool(v)))
        t.subscribe_flight_mode(lambda m, _ud: setattr(tel, "flight_mode", m.name))
        t.subscribe_landed_state(lambda s, _ud: setattr(tel, "landed_state", s.name))
        t.subscribe_status_text(on_status)
        p["direct"].subscribe_message("HEARTBEAT", on_heartbeat)
        system.subscribe_is_connected(on_connected)
        tel.connected = bool(system.is_connected())
        tel.heartbeat_at = now()  # first_autopilot just heard it

    # ------------------------------------------------------------------ state helpers
    @property
    def connected(self) -> bool:
        return self._system is not None

    def link_ok(self) -> bool:
        return self.connected and self.tel.link_age_s() <= self.fleet.timeouts.link_lost_s

    def home_amsl_m(self) -> float:
        """Home altitude AMSL: the vehicle's HOME_POSITION when known, else the fleet file's."""
        h = self.tel.home_amsl_m
        return h if math.isfinite(h) else self.cfg.home.alt_amsl_m

    def target_amsl_m(self) -> float:
        """The fleet altitude (relative to home in the config) as AMSL, which DO_REPOSITION in frame 5 wants."""
        return self.home_amsl_m() + self.fleet.altitude_m

    def distance_to_m(self, lat: float, lon: float) -> float:
        if not (math.isfinite(self.tel.lat) and math.isfinite(self.tel.lon)):
            return math.inf
        return float(distance_m(self.tel.lat, self.tel.lon, lat, lon))

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout_s: float, poll_s: float = 0.1) -> bool:
        """Poll the stored telemetry (no MAVSDK call) until ``predicate`` holds or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate(self.tel):
                return True
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(poll_s)

    async def call(self, plugin: str, method: str, *args: Any, timeout_s: float | None = None) -> Any:
        """Hook for :mod:`gcs.ops` / :mod:`gcs.fly.dialect`: one blocking plugin call on this vehicle's own threads.

        ``plugin`` is ``telemetry``, ``action``, ``geofence`` or ``direct``
        (e.g. ``call("geofence", "download_geofence")``), bounded by
        ``timeout_s`` (default ``timeouts.command_s``). Raises ``KeyError`` when
        not connected, ``asyncio.TimeoutError``, :class:`WedgedError`, or the
        plugin's own error.
        """
        fn = getattr(self._plugins[plugin], method)
        return await self._blocking(
            fn, *args, timeout_s=self.fleet.timeouts.command_s if timeout_s is None else timeout_s
        )

    # ------------------------------------------------------------------ actions
    async def arm(self) -> CommandResult:
        return await self._command("arm", self._plugins["action"].arm) if self._plugins else self._nc("arm")

    async def set_takeoff_altitude(self, rel_alt_m: float) -> CommandResult:
        return (
            await self._command("set_takeoff_altitude", self._plugins["action"].set_takeoff_altitude, float(rel_alt_m))
            if self._plugins
            else self._nc("set_takeoff_altitude")
        )

    async def takeoff(self) -> CommandResult:
        return await self._command("takeoff", self._plugins["action"].takeoff) if self._plugins else self._nc("takeoff")

    async def hold(self) -> CommandResult:
        return await self._command("hold", self._plugins["action"].hold) if self._plugins else self._nc("hold")

    async def rtl(self) -> CommandResult:
        return (
            await self._command("rtl", self._plugins["action"].return_to_launch) if self._plugins else self._nc("rtl")
        )

    async def land(self) -> CommandResult:
        return await self._command("land", self._plugins["action"].land) if self._plugins else self._nc("land")

    async def exit_action(self, action: str) -> CommandResult:
        """The fleet's configured exit action: ``hold``, ``rtl`` or ``land``."""
        return await {"hold": self.hold, "rtl": self.rtl, "land": self.land}[action]()

    def _nc(self, name: str) -> CommandResult:
        return CommandResult(self.id, name, False, "NOT_CONNECTED", 0.0)

    async def reposition(
        self, lat: float, lon: float, alt_amsl_m: float | None = None, speed_m_s: float = -1.0
    ) -> CommandResult:
        """DO_REPOSITION (192) as COMMAND_INT, frame MAV_FRAME_GLOBAL_INT, through MavlinkDirect; ok iff ACCEPTED.

        The caller (the controller) has already checked the target against the
        fence; this method only carries it out.
        """
        if not self._plugins:
            return self._nc("reposition")
        alt = self.target_amsl_m() if alt_amsl_m is None else float(alt_amsl_m)
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        fields = {
            "target_system": self.system_id,
            "target_component": 1,
            "frame": MAV_FRAME_GLOBAL_INT,
            "command": MAV_CMD_DO_REPOSITION,
            "current": 0,
            "autocontinue": 0,
            "param1": float(speed_m_s),
            "param2": float(MAV_DO_REPOSITION_FLAGS_CHANGE_MODE),
            "param3": 0.0,
            "param4": 0.0,  # yaw: JSON has no NaN ("keep yaw"); a multicopter BS does not care where it points
            "x": int(round(lat * 1e7)),
            "y": int(round(lon * 1e7)),
            "z": alt,
        }
        msg = MavlinkMessage(
            message_name="COMMAND_INT",
            target_system_id=self.system_id,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        t0 = time.monotonic()
        timeout_s = self.fleet.timeouts.command_s
        try:
            ack = await self._blocking(self._plugins["direct"].send_command, msg, timeout_s=timeout_s)
        except TimeoutError:
            return CommandResult(
                self.id, "reposition", False, "TIMEOUT", time.monotonic() - t0, detail=f"no ACK within {timeout_s:g} s"
            )
        except WedgedError as err:
            return CommandResult(self.id, "reposition", False, "WEDGED", time.monotonic() - t0, detail=str(err))
        except Exception as err:  # MavlinkDirectError: no final ACK (MAVSDK's own retries ran out)
            res = getattr(getattr(err, "result", None), "name", type(err).__name__)
            return CommandResult(
                self.id, "reposition", False, f"NO_ACK_{res}", time.monotonic() - t0, detail=str(err)[:200]
            )
        latency = time.monotonic() - t0
        try:
            ack_fields = json.loads(ack.fields_json)
            code = int(ack_fields.get("result"))
        except (ValueError, TypeError, json.JSONDecodeError):
            return CommandResult(self.id, "reposition", False, "BAD_ACK", latency, detail=str(ack.fields_json)[:200])
        name = MAV_RESULT_NAMES.get(code, f"MAV_RESULT_{code}")
        return CommandResult(self.id, "reposition", code == 0, name, latency, mav_result=code)

    # ------------------------------------------------------------------ geofence
    async def upload_fence(self) -> CommandResult:
        """Upload the fleet's inclusion polygon and exclusion zones, read them back and compare."""
        if not self._plugins:
            return self._nc("fence")
        from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon

        gf = self.fleet.geofence

        def poly(ring: list, kind: Any) -> Any:
            pts = list(ring[:-1]) if len(ring) > 1 and tuple(ring[0]) == tuple(ring[-1]) else list(ring)
            return Polygon([Point(float(a), float(b)) for a, b in pts], kind)

        want = [poly(gf.inclusion, FenceType.INCLUSION)] + [poly(z, FenceType.EXCLUSION) for z in gf.exclusions]
        t0 = time.monotonic()
        up = await self._command("fence_upload", self._plugins["geofence"].upload_geofence, GeofenceData(want, []))
        if not up.ok:
            return up
        try:
            got = await self._blocking(
                self._plugins["geofence"].download_geofence, timeout_s=self.fleet.timeouts.command_s
            )
        except Exception as err:
            res = getattr(getattr(err, "result", None), "name", type(err).__name__)
            return CommandResult(
                self.id, "fence", False, f"READBACK_{res}", time.monotonic() - t0, detail=str(err)[:200]
            )
        problem = fence_mismatch(want, got.polygons)
        return CommandResult(
            self.id,
            "fence",
            problem is None,
            "SUCCESS" if problem is None else "MISMATCH",
            time.monotonic() - t0,
            detail=problem or f"{len(want)} polygon(s) read back equal",
        )

    # ------------------------------------------------------------------ teardown
    async def close(self, timeout_s: float = 5.0) -> None:
        """Destroy plugins, then the System, then the Mavsdk (libmavsdk aborts in any other order).

        A wedged vehicle's instance is left alone: destroying it under a thread
        still blocked inside libmavsdk is worse than leaking it until exit.
        """
        if self._mavsdk is None:
            return
        mav, system, plugins = self._mavsdk, self._system, list(self._plugins.values())
        self._plugins, self._system, self._mavsdk = {}, None, None

        def destroy() -> None:
            for plugin in plugins:
                plugin.destroy()
            if system is not None:
                system.destroy()
            mav.destroy()

        if self._busy == 0:
            loop = asyncio.get_running_loop()
            try:
                await asyncio.wait_for(loop.run_in_executor(self._pool, destroy), timeout_s)
            except (TimeoutError, RuntimeError):
                pass
        self._pool.shutdown(wait=False, cancel_futures=True)


class WedgedError(RuntimeError):
    """No free worker thread: earlier MAVSDK calls of this vehicle never returned."""


def fence_mismatch(want: list[Any], got: list[Any], tol_deg: float = 2e-7) -> str | None:
    """Why the polygons read back differ from the ones uploaded, or ``None`` (1e-7 deg rounding allowed)."""
    if len(want) != len(got):
        return f"uploaded {len(want)} polygon(s), read back {len(got)}"
    for i, (w, g) in enumerate(zip(want, got)):
        if int(w.fence_type) != int(g.fence_type):
            return f"polygon {i}: type {w.fence_type.name} uploaded, {g.fence_type.name} read back"
        gp = list(g.points)
        if (
            len(gp) > 1
            and (gp[0].latitude_deg, gp[0].longitude_deg) == (gp[-1].latitude_deg, gp[-1].longitude_deg)
            and len(gp) == len(w.points) + 1
        ):
            gp = gp[:-1]
        if len(gp) != len(w.points):
            return f"polygon {i}: {len(w.points)} vertices uploaded, {len(gp)} read back"
        for j, (a, b) in enumerate(zip(w.points, gp)):
            if abs(a.latitude_deg - b.latitude_deg) > tol_deg or abs(a.longitude_deg - b.longitude_deg) > tol_deg:
                return f"polygon {i} vertex {j}: ({a.latitude_deg}, {a.longitude_deg}) uploaded, ({b.latitude_deg}, {b.longitude_deg}) read back"
    return None


_MAVSDK_LOG: deque = deque(maxlen=200)


def quiet_mavsdk(echo_level: str = "ERROR") -> None:
    """Keep libmavsdk's chatter off stdout (the tables and JSON lines live there).

    Messages at ``echo_level`` or above go to stderr; all are kept in a small
    ring buffer (``_MAVSDK_LOG``) for debugging.
    """
    import sys

    from mavsdk import log_subscribe
    from mavsdk.logging import LogLevel

    threshold = LogLevel[echo_level]

    def handler(level: Any, message: str, file: Any, line: int) -> bool:
        _MAVSDK_LOG.append((level.name, message))
        if level >= threshold:
            print(f"mavsdk {level.name.lower()}: {message}", file=sys.stderr, flush=True)
        return True

    log_subscribe(handler)
