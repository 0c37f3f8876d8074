"""One UAV-BS: its system on a shared :class:`~gcs.fly.link.MavLink`, every call bounded by a timeout.

Why it is built this way (MAVSDK 4.1.0, native ctypes binding):

* **One command path.** Every command -- arm, takeoff, hold, RTL, land,
  reposition, in ``gcs fly`` and ``gcs ops`` alike -- is a
  :class:`gcs.fly.dialect.MavCommand` chosen by the dialect table for the
  vehicle's flight stack and sent by :meth:`UavLink.send_command` through
  ``MavlinkDirect.send_command_async``; the COMMAND_ACK's MAV_RESULT is the
  result. MAVSDK's ``Action`` plugin is not used: its ``hold`` is LOITER on
  ArduCopter (we want GUIDED) and its ``goto_location`` sends DO_REPOSITION in
  frame 0, which current PX4 answers 9 and which wedges MAVSDK's callback thread.
* **No thread per call.** Commands and fence transfers use MAVSDK's callback
  (``*_async``) functions, so hundreds of vehicles can have a command in flight
  without hundreds of threads; the few blocking calls run on the link's pool.
* **Shared links.** Vehicles with the same connection URL share one
  :class:`~gcs.fly.link.MavLink` (one ``Mavsdk``); each binds to *its* system id.
  :func:`open_links` builds them for a fleet. Isolation is per link.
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
import re
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any, TypeVar

from ..config import Fleet, Vehicle, connection_key
from ..geo import distance_m
from ..mavlink import MSG_ID
from . import dialect
from .dialect import MavCommand
from .link import MAVSDK_TIMEOUT_S, LinkError, MavLink, WedgedError

__all__ = ["CommandResult", "Telemetry", "UavLink", "VehicleError", "WedgedError", "open_links", "failed"]


#: MAVLink HEARTBEAT period (the spec: 1 Hz), with a little slack for jitter.
HEARTBEAT_PERIOD_S = 1.2
#: Telemetry older than this says nothing about the vehicle's health now: silence is for the link-loss rule to
#: judge. Longer than a heartbeat period, the link clock of links MAVSDK holds itself (TCP, serial).
FRESH_TELEMETRY_S = 1.5
#: Fence transfers (upload, and the read-back download) tried this many times when MAVSDK itself times out.
FENCE_TRANSFER_ATTEMPTS = 3


@dataclass
class CommandResult:
    """Outcome of one vehicle call: never an exception, so a fleet-wide gather cannot lose a vehicle."""

    vehicle: str
    command: str
    ok: bool
    result: str  # "ACCEPTED", a MAV_RESULT name, "TIMEOUT", "WEDGED", "NOT_CONNECTED", a GeofenceResult name ...
    latency_s: float
    mav_result: int | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def failed(vehicle: str, name: str, err: BaseException, t0: float, prefix: str = "") -> CommandResult:
    """The one place an exception of a vehicle call becomes a failed :class:`CommandResult`.

    ``TimeoutError`` -> ``TIMEOUT``, :class:`WedgedError` -> ``WEDGED``, a MAVSDK
    plugin error -> its result enum's name (``prefix`` + name), anything else its
    type name.
    """
    latency = time.monotonic() - t0
    if isinstance(err, TimeoutError):
        return CommandResult(vehicle, name, False, "TIMEOUT", latency, detail="no answer within the timeout")
    if isinstance(err, WedgedError):
        return CommandResult(vehicle, name, False, "WEDGED", latency, detail=str(err))
    res = getattr(getattr(err, "result", None), "name", None) or type(err).__name__
    return CommandResult(vehicle, name, False, f"{prefix}{res}", latency, detail=str(err)[:200])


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
    gps_fix: int = 0  # GPS_FIX_TYPE
    gps_fix_name: str = "NO_GPS"
    gps_satellites: int = 0
    gps_at: float = -math.inf
    heartbeat_at: float = -math.inf
    heartbeats: int = 0
    telemetry_since: float = math.inf  # when MAVSDK's Telemetry plugin started listening (monotonic)
    connected: bool = False
    status_texts: deque[tuple[float, str, str]] = field(default_factory=lambda: deque(maxlen=20))

    def link_age_s(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.heartbeat_at

    def armed_known(self) -> bool:
        """Whether ``armed`` comes from a HEARTBEAT. MAVSDK's Telemetry keeps its own armed flag (false until
        the first HEARTBEAT it processes), while the flight mode is the system's, known since discovery: right
        after connecting, a flying vehicle reads "mode HOLD, not armed". One HEARTBEAT period (1 Hz, the
        MAVLink rule) of link heard after the plugin started means one has been processed."""
        return self.heartbeat_at >= self.telemetry_since + HEARTBEAT_PERIOD_S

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


#: Stream rates a vehicle on a shared link is asked for (Hz; 0 stops the stream), with SET_MESSAGE_INTERVAL.
#: PX4's "normal" mode streams ~31 messages/s per vehicle; the service reads position, battery, health, GPS,
#: landed state, home and the heartbeat, so the streams nobody reads go and the position comes at 2 Hz:
#: ~7 messages/s per vehicle (250 vehicles on one port: 7 750 -> ~1 750 datagrams/s).
SHARED_LINK_RATES_HZ: dict[str, float] = {
    "ATTITUDE": 0.0,  # 15 Hz in PX4's normal mode: half of all traffic
    "VFR_HUD": 0.0,
    "LOCAL_POSITION_NED": 0.0,
    "ALTITUDE": 0.0,
    "GLOBAL_POSITION_INT": 2.0,  # 5 Hz by default; arrival is judged within 4 m of a braking vehicle
}


class VehicleError(Exception):
    """A vehicle could not be connected or prepared; the message names the vehicle and the reason."""


_PerLoop = TypeVar("_PerLoop")


def _of_running_loop(
    registry: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _PerLoop], make: Callable[[], _PerLoop]
) -> _PerLoop:
    """The one instance of a per-event-loop service for the running loop, made on first use."""
    loop = asyncio.get_running_loop()
    obj = registry.get(loop)
    if obj is None:
        obj = registry[loop] = make()
    return obj


class _Poller:
    """One task per event loop that checks every pending :meth:`UavLink.wait_for` each ``POLL_S``.

    250 vehicles waiting for telemetry cost one wakeup per tick instead of 250 sleeping loops.
    """

    POLL_S = 0.1
    _by_loop: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _Poller] = weakref.WeakKeyDictionary()

    def __init__(self) -> None:
        self._waiters: list[tuple[Callable[[], bool], asyncio.Future[bool], float]] = []
        self._task: asyncio.Task[None] | None = None

    @classmethod
    def of_running_loop(cls) -> _Poller:
        return _of_running_loop(cls._by_loop, cls)

    async def wait(self, check: Callable[[], bool], timeout_s: float) -> bool:
        if check():
            return True
        fut: asyncio.Future[bool] = asyncio.get_running_loop().create_future()
        self._waiters.append((check, fut, time.monotonic() + timeout_s))
        if self._task is None or self._task.done():
            self._task = asyncio.ensure_future(self._run())
        return await fut

    async def _run(self) -> None:
        while self._waiters:
            await asyncio.sleep(self.POLL_S)
            now, keep = time.monotonic(), []
            for check, fut, deadline in self._waiters:
                if fut.done():  # the waiter was cancelled
                    continue
                try:
                    ok = check()
                except Exception as err:  # a broken predicate fails its own waiter, never the others
                    fut.set_exception(err)
                    continue
                if ok or now >= deadline:
                    fut.set_result(ok)
                else:
                    keep.append((check, fut, deadline))
            self._waiters = keep


class _Refresher:
    """One task per event loop that refreshes every connected vehicle's telemetry each ``PERIOD_S``."""

    PERIOD_S = 0.25
    _by_loop: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _Refresher] = weakref.WeakKeyDictionary()

    def __init__(self) -> None:
        self._links: weakref.WeakSet[UavLink] = weakref.WeakSet()
        self._task: asyncio.Task[None] | None = None

    @classmethod
    def of_running_loop(cls) -> _Refresher:
        return _of_running_loop(cls._by_loop, cls)

    def add(self, link: UavLink) -> None:
        self._links.add(link)
        if self._task is None or self._task.done():
            self._task = asyncio.ensure_future(self._run())

    async def _run(self) -> None:
        while True:
            links = [link for link in self._links if link.connected]
            if not links:
                return
            for link in links:
                try:
                    link.refresh()
                except RuntimeError:  # destroyed under us (closing): skip it
                    continue
            await asyncio.sleep(self.PERIOD_S)


def open_links(vehicles: Iterable[Vehicle], fleet: Fleet, threads: int | None = None) -> dict[str, UavLink]:
    """One :class:`UavLink` per vehicle, and one :class:`MavLink` per distinct connection (vehicles share it).

    ``threads``: worker threads per link (default: 3, plus one per 25 vehicles on it).
    """
    vehicles = list(vehicles)
    groups: dict[str, list[Vehicle]] = {}
    for v in vehicles:
        groups.setdefault(connection_key(v.connection), []).append(v)
    links: dict[str, MavLink] = {
        key: MavLink(vs[0].connection, threads or 3 + len(vs) // 25) for key, vs in groups.items()
    }
    return {v.id: UavLink(v, fleet, link=links[connection_key(v.connection)]) for v in vehicles}


class UavLink:
    """One UAV-BS as the controller sees it. Create, ``await connect()``, command, ``await close()``.

    Without ``link`` the vehicle gets a link of its own (``threads`` worker threads).
    """

    def __init__(self, vehicle: Vehicle, fleet: Fleet, threads: int = 3, link: MavLink | None = None) -> None:
        self.cfg = vehicle
        self.fleet = fleet
        self.id = vehicle.id
        self.system_id = vehicle.system_id
        self.tel = Telemetry()
        self.link = link if link is not None else MavLink(vehicle.connection, threads)
        self.link.attach()
        self._system: Any = None
        self._plugins: dict[str, Any] = {}
        self._takeoff_rel_m = fleet.altitude_m
        self._sources_reported = 0
        self.autopilot: str = "unknown"

    # ------------------------------------------------------------------ plumbing
    @property
    def wedged(self) -> bool:
        """The vehicle's link is wedged (its MAVSDK calls never return)."""
        return self.link.wedged

    @property
    def busy_threads(self) -> int:
        return self.link.busy_threads

    async def _blocking(self, fn: Callable[..., Any], *args: Any, timeout_s: float) -> Any:
        return await self.link.blocking(fn, *args, timeout_s=timeout_s)

    @property
    def stack(self) -> str:
        """The dialect the commands are chosen for: the fleet file's, else the heartbeat's (PX4 for an unknown one)."""
        return self.cfg.autopilot if self.cfg.autopilot != "auto" else dialect.for_heartbeat(self.autopilot)

    # ------------------------------------------------------------------ connect
    async def connect(self, timeout_s: float | None = None) -> None:
        """Open (or join) the link, wait for the autopilot with this vehicle's system id, subscribe.

        Raises :class:`VehicleError` on timeout, when only other system ids are
        heard, or on an autopilot other than the configured one.
        """
        timeout_s = self.fleet.timeouts.connect_s if timeout_s is None else timeout_s
        try:
            await self.link.open(timeout_s)
            expect = None if self.cfg.autopilot == "auto" else dialect.get(self.cfg.autopilot).autopilot
            system = await self.link.system(self.system_id, timeout_s, expect)
        except LinkError as err:
            raise VehicleError(f"{self.id}: {err}") from None
        except WedgedError as err:
            raise VehicleError(f"{self.id}: {err}") from None
        self.autopilot = system.autopilot_type().name.lower()
        if self.cfg.autopilot != "auto" and self.autopilot != dialect.get(self.cfg.autopilot).autopilot:
            raise VehicleError(
                f"{self.id}: heartbeat says autopilot {self.autopilot}, fleet file says {self.cfg.autopilot}"
            )
        self._system = system
        self._sources_reported = max(1, len(self._sources()))  # where it was heard so far is known
        self._subscribe(system)

    def _subscribe(self, system: Any) -> None:
        from mavsdk.plugins.geofence import Geofence
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry as TelemetryPlugin

        tel = self.tel
        p = {"telemetry": TelemetryPlugin(system), "geofence": Geofence(system), "direct": MavlinkDirect(system)}
        self._plugins = p
        t = p["telemetry"]
        now = time.monotonic

        def on_status(s: Any, _ud: Any) -> None:
            tel.status_texts.append((round(time.time(), 3), s.type.name, s.text))

        def on_armed(armed: bool) -> None:
            # MAVSDK's Telemetry calls this once per HEARTBEAT of this system's autopilot: the link clock.
            # Not a MavlinkDirect subscription: in MAVSDK 4.1.0 every MavlinkDirect subscriber looks at every
            # message of the whole link, so 160 vehicles on one port starved the link (no ACK came through).
            tel.heartbeat_at = now()
            tel.heartbeats += 1
            tel.armed = bool(armed)

        def on_connected(c: bool, _ud: Any) -> None:
            tel.connected = bool(c)

        t.subscribe_status_text(on_status)
        if self.link.router is None:  # a router link's clock is the router's (refresh() reads it)
            t.subscribe_armed(lambda a, _ud: on_armed(a))
        system.subscribe_is_connected(on_connected)
        tel.connected = bool(system.is_connected())
        tel.heartbeat_at = now()  # discovery just heard it
        tel.telemetry_since = tel.heartbeat_at
        self.refresh()
        _Refresher.of_running_loop().add(self)

    def refresh(self) -> None:
        """Copy the latest telemetry from MAVSDK's own cache into :attr:`tel` (getters: no network, no callback).

        Why not one subscription per value: libmavsdk runs every callback of a link on one
        thread, each needing the GIL; at 250 vehicles on one link (~11 callbacks/s each) it
        fell behind and dropped callbacks -- among them the results of fence uploads. One
        batched read per vehicle every :attr:`_Refresher.PERIOD_S` costs a few microseconds per
        value on the event loop instead. Only status texts still arrive as callbacks, and, on a link
        MAVSDK holds itself (TCP, serial, ``udpout://``), the heartbeat (``armed``: link age). On a
        ``udpin://`` link the router's clock is the link age (:attr:`gcs.fly.router.UdpRouter.heard_at`).
        """
        t = self._plugins.get("telemetry")
        if t is None:
            return
        tel, now = self.tel, time.monotonic()
        router = self.link.router
        if router is not None:  # the link clock: the latest datagram of this system id (gcs.fly.router)
            heard = router.heard_at.get(self.system_id, -math.inf)
            if heard > tel.heartbeat_at:
                tel.heartbeat_at, tel.heartbeats = heard, tel.heartbeats + 1
            tel.armed = bool(t.armed())
        pos = t.position()
        if math.isfinite(pos.latitude_deg) and (pos.latitude_deg, pos.longitude_deg) != (tel.lat, tel.lon):
            tel.position_at = now
        tel.lat, tel.lon = pos.latitude_deg, pos.longitude_deg
        tel.alt_amsl_m, tel.rel_alt_m = pos.absolute_altitude_m, pos.relative_altitude_m
        if math.isfinite(pos.latitude_deg) and not math.isfinite(tel.position_at):
            tel.position_at = now
        b = t.battery()
        if math.isfinite(b.remaining_percent):
            tel.battery_pct, tel.voltage_v, tel.battery_at = b.remaining_percent, b.voltage_v, now  # 0..100
        h = t.home()
        tel.home_lat, tel.home_lon, tel.home_amsl_m = h.latitude_deg, h.longitude_deg, h.absolute_altitude_m
        health = t.health()
        tel.health_ok = bool(health.is_global_position_ok and health.is_home_position_ok)
        tel.armable = bool(health.is_armable)
        g = t.gps_info()
        tel.gps_fix, tel.gps_fix_name = int(g.fix_type), getattr(g.fix_type, "name", str(g.fix_type))
        tel.gps_satellites = int(g.num_satellites)
        if tel.gps_fix > 0:
            tel.gps_at = now
        tel.flight_mode = t.flight_mode().name
        landed = t.landed_state().name
        tel.landed_state, tel.in_air = landed, landed in ("IN_AIR", "TAKING_OFF", "LANDING")

    # ------------------------------------------------------------------ state helpers
    @property
    def connected(self) -> bool:
        return self._system is not None

    def link_ok(self) -> bool:
        """Heard within ``link_lost_s``, and not a system MAVSDK has given up on while it is silent.

        Two clocks: the link's (the router's latest datagram, or the heartbeat callback) and MAVSDK's own
        heartbeat timeout. On real PX4 the second lapses first -- telemetry goes on for up to a heartbeat period
        after the last HEARTBEAT -- and MAVSDK then resets the system's health, which must read as a lost link,
        not as a lost GPS fix. MAVSDK's word alone is not enough: on a starved machine it timed out systems
        whose datagrams were still arriving (12 PX4 instances at load 11), so the link must also be silent for
        a heartbeat period.
        """
        age = self.tel.link_age_s()
        if not self.connected or age > self.fleet.timeouts.link_lost_s:
            return False
        return self.tel.connected or age <= HEARTBEAT_PERIOD_S

    def telemetry_fresh(self) -> bool:
        """What the telemetry says (health, airborne, armed) is current: heard within :data:`FRESH_TELEMETRY_S`,
        and MAVSDK still holds the system (it resets a timed-out system's health and state)."""
        return self.tel.connected and self.tel.link_age_s() <= min(FRESH_TELEMETRY_S, self.fleet.timeouts.link_lost_s)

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
        """Until ``predicate`` holds on the stored telemetry (no MAVSDK call) or ``timeout_s`` passes.

        Every waiting vehicle of the event loop is checked by one shared poller task
        (:class:`_Poller`), not by a polling loop of its own; ``poll_s`` is kept for callers.
        """
        tel = self.tel
        return await _Poller.of_running_loop().wait(lambda: predicate(tel), timeout_s)

    def _sources(self) -> list[str]:
        """Where this system id has been heard from: the link's router, else libmavsdk's log (:data:`SOURCES`)."""
        seen = self.link.sources(self.system_id)
        return SOURCES.get(self.system_id, []) if seen is None else seen

    def source_warning(self) -> str | None:
        """Once per new address: this system id's messages now also arrive from a second source.

        On a UDP link that is either the autopilot restarting on a new port or someone else
        sending as this vehicle (MAVLink spoofing): MAVSDK follows the newest address for its
        replies and takes the other one's telemetry as this vehicle's. Only MAVLink 2 signing
        tells them apart (docs/ops.md); here it is at least reported.
        """
        seen = self._sources()
        if not self.connected or len(seen) <= self._sources_reported:
            return None
        self._sources_reported = len(seen)
        return (
            f"system id {self.system_id} heard from a new source {seen[-1]} (before: {', '.join(seen[:-1])}): "
            "autopilot restarted, or MAVLink spoofing; replies now go to the new source"
        )

    # ------------------------------------------------------------------ the command path
    def _nc(self, name: str) -> CommandResult:
        return CommandResult(self.id, name, False, "NOT_CONNECTED", 0.0)

    async def send_command(self, name: str, cmd: MavCommand, timeout_s: float | None = None) -> CommandResult:
        """One :class:`~gcs.fly.dialect.MavCommand` to this vehicle; ok iff its COMMAND_ACK says ACCEPTED.

        COMMAND_LONG, or COMMAND_INT when ``cmd.frame`` is set (lat/lon as 1e7
        integers); NaN parameters travel as JSON ``null``, which MAVSDK encodes
        as NaN ("unset"). MAVSDK retransmits until the final ACK.
        """
        direct = self._plugins.get("direct")
        if direct is None:
            return self._nc(name)
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        msg_name, fields = cmd.message(self.system_id, 1)
        msg = MavlinkMessage(
            message_name=msg_name,
            target_system_id=self.system_id,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        timeout_s = self.fleet.timeouts.command_s if timeout_s is None else timeout_s
        t0 = time.monotonic()
        try:
            result, ack, _ud = await self.link.callback_call(lambda cb: direct.send_command_async(msg, cb), timeout_s)
        except (TimeoutError, WedgedError, RuntimeError) as err:
            return failed(self.id, name, err, t0)
        latency = time.monotonic() - t0
        if result.name != "SUCCESS":  # no final ACK: MAVSDK's own retransmissions ran out
            return CommandResult(self.id, name, False, f"NO_ACK_{result.name}", latency)
        try:
            code = int(json.loads(ack.fields_json)["result"])
        except (KeyError, ValueError, TypeError, json.JSONDecodeError):
            return CommandResult(self.id, name, False, "BAD_ACK", latency, detail=str(ack.fields_json)[:200])
        return CommandResult(self.id, name, code == 0, dialect.result_name(code), latency, mav_result=code)

    async def send_sequence(self, name: str, cmds: list[MavCommand]) -> CommandResult:
        """Commands in order, stopping at the first one not accepted; the last result (named ``name``)."""
        res = self._nc(name)
        for cmd in cmds:
            res = await self.send_command(name, cmd)
            if not res.ok:
                break
        return res

    async def lean_streams(self, rates_hz: dict[str, float] | None = None) -> CommandResult:
        """Ask the autopilot for only the streams the service reads (:data:`SHARED_LINK_RATES_HZ`).

        One SET_MESSAGE_INTERVAL per stream, in order; the result of the first one
        refused (or the last). The rates last until the autopilot reboots.
        """
        rates = SHARED_LINK_RATES_HZ if rates_hz is None else rates_hz
        return await self.send_sequence(
            "stream_rates", [dialect.message_interval_command(MSG_ID[name], hz) for name, hz in rates.items()]
        )

    # ------------------------------------------------------------------ actions (all from the dialect table)
    async def arm(self) -> CommandResult:
        return await self.send_command("arm", dialect.arm_command(True))

    async def set_takeoff_altitude(self, rel_alt_m: float) -> CommandResult:
        """Remember the takeoff height: it travels in NAV_TAKEOFF param7 on both stacks (nothing is sent)."""
        if not rel_alt_m > 0:
            return CommandResult(self.id, "set_takeoff_altitude", False, "INVALID", 0.0, detail=f"{rel_alt_m} m")
        self._takeoff_rel_m = float(rel_alt_m)
        return CommandResult(self.id, "set_takeoff_altitude", True, "STORED", 0.0, detail="sent with NAV_TAKEOFF")

    def takeoff_base_amsl_m(self) -> float:
        """What the takeoff height counts from: where the vehicle stands now, while on the ground and heard.

        PX4 moves home to the vehicle's position when it arms, and its altitude estimate drifts on the ground
        (PX4 SIH: 1.8 m between two landings), so the HOME_POSITION read before arming can be metres off the
        home the climb is measured from (a takeoff to "15 m" ended at 13.2 m above the new home).
        """
        t = self.tel
        if not t.in_air and math.isfinite(t.alt_amsl_m) and self.telemetry_fresh():
            return t.alt_amsl_m
        return self.home_amsl_m()

    async def takeoff(self) -> CommandResult:
        """The dialect's takeoff sequence (ArduCopter: GUIDED, then NAV_TAKEOFF) to the stored height."""
        return await self.send_sequence(
            "takeoff", dialect.takeoff_sequence(self.stack, self._takeoff_rel_m, self.takeoff_base_amsl_m())
        )

    async def action(self, action: str) -> CommandResult:
        """``hold``, ``rtl`` or ``land`` as the dialect table says for this stack (ArduCopter hold = GUIDED)."""
        return await self.send_command(action, dialect.action_command(self.stack, action))

    async def hold(self) -> CommandResult:
        return await self.action("hold")

    async def rtl(self) -> CommandResult:
        return await self.action("rtl")

    async def land(self) -> CommandResult:
        return await self.action("land")

    async def exit_action(self, action: str) -> CommandResult:
        """The fleet's configured exit action: ``hold``, ``rtl`` or ``land``."""
        return await self.action(action)

    async def reposition(
        self, lat: float, lon: float, alt_amsl_m: float | None = None, speed_m_s: float = -1.0
    ) -> CommandResult:
        """DO_REPOSITION as COMMAND_INT in MAV_FRAME_GLOBAL_INT with CHANGE_MODE (the dialect's command).

        The caller (the controller) has already checked the target against the
        fence; this method only carries it out.
        """
        alt = self.target_amsl_m() if alt_amsl_m is None else float(alt_amsl_m)
        return await self.send_command("reposition", dialect.reposition_command(lat, lon, alt, speed_m_s))

    # ------------------------------------------------------------------ geofence
    def _transfer_s(self) -> float:
        """A fence transfer is a chain of request/answer pairs (count, each item, ack): three command timeouts,
        and never less than MAVSDK's own give-up time (a first send and four resends), so that a lossy link
        ends in MAVSDK's TIMEOUT, which :meth:`upload_fence` retries, rather than in ours."""
        return max(3.0 * self.fleet.timeouts.command_s, 6.0 * MAVSDK_TIMEOUT_S)

    def fence_budget_s(self) -> float:
        """The longest :meth:`upload_fence` may take: the position wait, every attempt of the upload and of the
        read-back, and a set and a get of each breach-action parameter."""
        cmd_s = self.fleet.timeouts.command_s
        return cmd_s + 2 * FENCE_TRANSFER_ATTEMPTS * self._transfer_s() + 4 * cmd_s

    async def _fence_transfer(
        self, start: Callable[[Callable[..., None]], None], timeout_s: float | None = None
    ) -> Any:
        """One mission-protocol transfer (``start(callback)``), within this link's transfer slots; the callback's
        arguments, the first being MAVSDK's result.

        MAVSDK gives a transfer up after a few lost packets (its own timeout x resends); on a busy shared port
        that happens now and then, and both an upload and a download can simply be repeated: a MAVSDK TIMEOUT
        is tried again, up to :data:`FENCE_TRANSFER_ATTEMPTS` times in all.
        """
        for _ in range(FENCE_TRANSFER_ATTEMPTS):
            async with self.link.transfers:  # the timeout runs from the start of this vehicle's own transfer
                args = await self.link.callback_call(start, self._transfer_s() if timeout_s is None else timeout_s)
            if args[0].name != "TIMEOUT":
                break
        return args

    async def download_fence(self, timeout_s: float | None = None) -> Any:
        """The polygons on board (MAVSDK ``GeofenceData``); raises like a plugin call (TimeoutError, WedgedError ...)."""
        gf = self._plugins.get("geofence")
        if gf is None:
            raise VehicleError(f"{self.id}: not connected")
        result, data, _ud = await self._fence_transfer(gf.download_geofence_async, timeout_s)
        if result.name != "SUCCESS":
            from mavsdk.plugins.geofence import GeofenceError

            raise GeofenceError(result, "download_geofence()")
        return data

    async def upload_fence(self) -> CommandResult:
        """Upload the fleet's inclusion polygon and exclusion zones, read them back and compare."""
        gf = self._plugins.get("geofence")
        if gf is None:
            return self._nc("fence")
        from mavsdk.plugins.geofence import GeofenceData

        want = fence_polygons(self.fleet)
        t0 = time.monotonic()
        # where the vehicle is decides whether the autopilot will enforce the fence; right after connecting
        # the first GLOBAL_POSITION_INT may not be in yet
        await self.wait_for(lambda t: math.isfinite(t.lat) and math.isfinite(t.lon), self.fleet.timeouts.command_s)
        outside = self._outside_new_fence()
        if outside:
            return CommandResult(self.id, "fence", False, "VEHICLE_OUTSIDE", 0.0, detail=outside)
        try:
            (result, _ud) = await self._fence_transfer(lambda cb: gf.upload_geofence_async(GeofenceData(want, []), cb))
        except (TimeoutError, WedgedError, RuntimeError) as err:
            return failed(self.id, "fence_upload", err, t0)
        if result.name != "SUCCESS":
            tries = f" after {FENCE_TRANSFER_ATTEMPTS} attempt(s)" if result.name == "TIMEOUT" else ""
            return CommandResult(
                self.id,
                "fence_upload",
                False,
                result.name,
                time.monotonic() - t0,
                detail=f"MAVSDK {result.name}{tries}",
            )
        try:
            got = await self.download_fence()
        except Exception as err:
            return failed(self.id, "fence", err, t0, prefix="READBACK_")
        problem = fence_mismatch(want, got.polygons)
        if problem is not None:
            return CommandResult(self.id, "fence", False, "MISMATCH", time.monotonic() - t0, detail=problem)
        action = await self._apply_fence_action()
        if not action.ok:
            return CommandResult(self.id, "fence", False, action.result, time.monotonic() - t0, detail=action.detail)
        detail = f"{len(want)} polygon(s) read back equal; {action.detail}"
        return CommandResult(self.id, "fence", True, "SUCCESS", time.monotonic() - t0, detail=detail)

    def _outside_new_fence(self) -> str | None:
        """Why the fence must not be uploaded now: the vehicle is outside it (None: inside, or position unknown).

        PX4 stores such a fence, reads it back equal, and then ignores it ("Geofence invalid, doesn't contain
        current vehicle position", navigator): the vehicle would fly with no fence at all, and no breach action.
        """
        tel = self.tel
        if not (math.isfinite(tel.lat) and math.isfinite(tel.lon)):
            return None
        if bool(self.fleet.geofence.fence().contains(tel.lat, tel.lon)):  # the polygon itself: no margin
            return None
        return (
            f"{self.id} is at {tel.lat:.6f},{tel.lon:.6f}, outside this fence: the autopilot would keep it unenforced "
            "(bring the vehicle inside first, or fix geofence.inclusion/exclusions)"
        )

    async def _apply_fence_action(self) -> CommandResult:
        """The autopilot's own breach action set to the fleet's ``geofence.action``, and read back.

        Without it the uploaded fence is enforced with whatever the autopilot was set to (PX4's default
        ``GF_ACTION`` is hold, not the fleet file's rtl). ArduPilot's fence is also switched on (``FENCE_ENABLE``).
        """
        from mavsdk.plugins.param import Param, ParamError

        params = dialect.get(self.stack).params
        name, value = dialect.fence_action_param(self.stack, self.fleet.geofence.action)
        wanted = [(name, value)] + ([(params.fence_enable, 1)] if params.fence_enable else [])
        param = self._plugins.setdefault("param", Param(self._system))
        t0, timeout_s = time.monotonic(), self.fleet.timeouts.command_s
        for pname, pvalue in wanted:
            try:
                await self._blocking(param.set_param_int, pname, pvalue, timeout_s=timeout_s)
                got = await self._blocking(param.get_param_int, pname, timeout_s=timeout_s)
            except (TimeoutError, WedgedError, ParamError) as err:
                return failed(self.id, "fence_action", err, t0, prefix="PARAM_")
            if got != pvalue:
                return CommandResult(
                    self.id, "fence_action", False, "PARAM_MISMATCH", 0.0, detail=f"{pname} reads {got}"
                )
        set_text = ", ".join(f"{n} {v}" for n, v in wanted)
        detail = f"{set_text} ({self.fleet.geofence.action} on breach)"
        return CommandResult(self.id, "fence_action", True, "SUCCESS", time.monotonic() - t0, detail=detail)

    # ------------------------------------------------------------------ teardown
    async def close(self, timeout_s: float = 5.0) -> None:
        """Destroy this vehicle's plugins, then leave the link (the last vehicle out destroys the ``Mavsdk``).

        A wedged link is left alone: destroying it under a thread still blocked
        inside libmavsdk is worse than leaking it until exit.
        """
        plugins, self._plugins, self._system = list(self._plugins.values()), {}, None
        if plugins and not self.link.wedged:

            def destroy() -> None:
                for plugin in plugins:
                    plugin.destroy()

            try:
                await self.link.blocking(destroy, timeout_s=timeout_s)
            except (TimeoutError, WedgedError):
                pass
        await self.link.release(timeout_s)


def fence_polygons(fleet: Fleet) -> list[Any]:
    """The fleet's geofence as MAVSDK polygons (inclusion first), open rings as the autopilot stores them."""
    from mavsdk.plugins.geofence import FenceType, Point, Polygon

    def poly(ring: list[tuple[float, float]], kind: Any) -> Any:
        pts = list(ring[:-1]) if len(ring) > 1 and tuple(ring[0]) == tuple(ring[-1]) else list(ring)
        return Polygon([Point(float(a), float(b)) for a, b in pts], kind)

    gf = fleet.geofence
    return [poly(gf.inclusion, FenceType.INCLUSION)] + [poly(z, FenceType.EXCLUSION) for z in gf.exclusions]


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


_MAVSDK_LOG: deque[tuple[str, str]] = deque(maxlen=200)
#: Counts of MAVSDK log messages that matter at scale ("Could not get a MAVLink channel": the channel table is full).
MAVSDK_EVENTS: dict[str, int] = {"channel": 0, "dropped_callbacks": 0}
_DROPPED = re.compile(r"Dropping subscription callbacks \((\d+) so far\)")
#: Source addresses each system id has been heard from, in order (MAVSDK's UDP connection logs
#: "New system on: HOST:PORT (system ID: N)" whenever a system id arrives from an address it has not seen).
SOURCES: dict[int, list[str]] = {}
_NEW_SYSTEM = re.compile(r"New system on: (\S+) \(system ID: (\d+)\)")


def note_mavsdk_message(message: str) -> None:
    """Book-keeping on one libmavsdk log line: channel-table exhaustion and where each system id is heard from."""
    if "Could not get a MAVLink channel" in message:
        MAVSDK_EVENTS["channel"] += 1
    dropped = _DROPPED.search(message)  # libmavsdk's running count, per process
    if dropped:
        MAVSDK_EVENTS["dropped_callbacks"] = max(MAVSDK_EVENTS["dropped_callbacks"], int(dropped.group(1)))
    m = _NEW_SYSTEM.search(message)
    if m:
        seen = SOURCES.setdefault(int(m.group(2)), [])
        if m.group(1) not in seen:
            seen.append(m.group(1))


def quiet_mavsdk(echo_level: str = "ERROR") -> None:
    """Keep libmavsdk's chatter off stdout (the tables and JSON lines live there).

    Messages at ``echo_level`` or above go to stderr; all are kept in a small
    ring buffer (``_MAVSDK_LOG``) for debugging, and read by :func:`note_mavsdk_message`.
    """
    import sys

    from mavsdk import log_subscribe
    from mavsdk.logging import LogLevel

    threshold = LogLevel[echo_level]

    def handler(level: Any, message: str, file: Any, line: int) -> bool:
        _MAVSDK_LOG.append((level.name, message))
        note_mavsdk_message(message)
        if level >= threshold:
            print(f"mavsdk {level.name.lower()}: {message}", file=sys.stderr, flush=True)
        return True

    log_subscribe(handler)
