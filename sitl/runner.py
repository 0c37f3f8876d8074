"""Run a fleet of simulated vehicles in one asyncio process.

Two ways in:

* :func:`run_fleet` (what ``gcs sim`` calls): run until cancelled / signalled.
* :meth:`SimFleet.start`, an async context manager for tests, the demo and
  the controller's tests, in the caller's own event loop::

      async with SimFleet.start([(47.397742, 8.545594, 488.0)], base_port=port) as fleet:
          v = fleet.vehicles[0]          # true state: v.lat_lon, v.alt_rel_m, v.battery ...
          v.set_param("SIM_GPS_LOSS", 1)  # faults at run time

One task ticks every vehicle (physics at ``tick_hz`` on simulated time =
``time_scale`` x wall time) and emits whatever telemetry is due; each vehicle
owns one UDP socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Iterable, Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from gcs.config import Airframe, Fleet
from gcs.geo import destination

from .endpoint import MavEndpoint
from .faults import Faults
from .vehicle import SimVehicle, VehicleConfig

DEFAULT_BASE_PORT = 14540


@dataclass
class FleetSpec:
    """What to simulate: one VehicleConfig per vehicle plus the clock."""

    vehicles: list[VehicleConfig]
    time_scale: float = 1.0
    tick_hz: float = 50.0
    host: str = "127.0.0.1"
    extra: dict = field(default_factory=dict)


def spread_homes(
    lat_deg: float, lon_deg: float, alt_amsl_m: float, count: int, spread_m: float
) -> list[tuple[float, float, float]]:
    """``count`` homes in a row going east, ``spread_m`` apart (like PX4 SITL's multi-vehicle spawn)."""
    lat, lon = destination([lat_deg] * count, [lon_deg] * count, [90.0] * count, [i * spread_m for i in range(count)])
    return [(float(a), float(b), alt_amsl_m) for a, b in zip(lat, lon)]


def port_of(connection_url: str) -> int:
    """The UDP port in a MAVSDK connection URL such as ``udpin://0.0.0.0:14540``."""
    tail = connection_url.rsplit(":", 1)
    if len(tail) != 2 or not tail[1].isdigit():
        raise ValueError(f"no port in connection URL {connection_url!r}")
    port = int(tail[1])
    if not 0 < port < 65536:
        raise ValueError(f"port {port} out of range in {connection_url!r}")
    return port


def specs_from_fleet(fleet: Fleet, faults: Faults | None = None, params: dict | None = None) -> list[VehicleConfig]:
    """One VehicleConfig per fleet vehicle: its system id, home, port and airframe."""
    overrides = {**(faults.to_params() if faults else {}), **(params or {})}
    out = []
    for v in fleet.vehicles:
        if not v.connection.startswith(("udpin://", "udp://")):
            raise ValueError(
                f"vehicle {v.id}: the built-in simulator needs a udpin:// connection, got {v.connection!r}"
            )
        out.append(
            VehicleConfig(
                v.system_id,
                v.home.lat,
                v.home.lon,
                v.home.alt_amsl_m,
                port_of(v.connection),
                fleet.airframe_of(v),
                dict(overrides),
            )
        )
    return out


def specs_from_homes(
    homes: Sequence[tuple[float, float, float]],
    base_port: int = DEFAULT_BASE_PORT,
    system_ids: Sequence[int] | None = None,
    ports: Sequence[int] | None = None,
    airframe: Airframe | None = None,
    faults: Faults | Sequence[Faults] | None = None,
    params: dict | Sequence[dict] | None = None,
    log_commands: bool = False,
) -> list[VehicleConfig]:
    """Vehicle i: system id ``i+1`` (or ``system_ids[i]``), port ``base_port+i`` (or ``ports[i]``)."""
    n = len(homes)
    out = []
    for i, (lat, lon, alt) in enumerate(homes):
        f = faults if faults is None or isinstance(faults, Faults) else faults[i]
        pr = params if params is None or isinstance(params, dict) else params[i]
        overrides = {**(f.to_params() if f else {}), **(pr or {})}
        out.append(
            VehicleConfig(
                system_ids[i] if system_ids else i + 1,
                lat,
                lon,
                alt,
                ports[i] if ports else base_port + i,
                airframe or Airframe(),
                overrides,
                log_commands=log_commands,
            )
        )
    if len({c.system_id for c in out}) != n:
        raise ValueError("system ids must be distinct")
    return out


class SimFleet:
    """A running fleet: vehicles, their endpoints and the tick task."""

    def __init__(self, spec: FleetSpec) -> None:
        self.spec = spec
        self.vehicles: list[SimVehicle] = []
        self.endpoints: list[MavEndpoint] = []
        self._task: asyncio.Task | None = None
        self.ticks = 0
        self.late_ticks = 0

    def vehicle(self, system_id: int) -> SimVehicle:
        for v in self.vehicles:
            if v.system_id == system_id:
                return v
        raise KeyError(system_id)

    async def open(self) -> None:
        for cfg in self.spec.vehicles:
            holder: list[SimVehicle] = []

            def deliver(m: mavlink.MAVLink_message, h: list[SimVehicle] = holder) -> None:
                h[0].handle(m)

            ep = await MavEndpoint.open(
                cfg.system_id, cfg.component_id, (self.spec.host, cfg.port), deliver, bind_host=self.spec.host
            )
            v = SimVehicle(cfg, send=ep.send, mav=ep.mav)
            holder.append(v)
            self.vehicles.append(v)
            self.endpoints.append(ep)
        self._task = asyncio.create_task(self._run(), name="sitl-fleet")

    async def _run(self) -> None:
        period = 1.0 / self.spec.tick_hz
        scale = self.spec.time_scale
        last = time.monotonic()
        next_t = last
        while True:
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                self.late_ticks += 1
                if delay < -1.0:
                    next_t = time.monotonic()  # far behind (suspended?): do not burst
                await asyncio.sleep(0)
            now = time.monotonic()
            dt = min(now - last, 0.5) * scale
            last = now
            for v, ep in zip(self.vehicles, self.endpoints):
                ep.link_up = v.link_up
                try:
                    v.tick(dt)
                    v.emit_due(now)
                except Exception as err:  # one vehicle's bug must not stop the fleet
                    print(f"sitl: vehicle {v.system_id}: {type(err).__name__}: {err}", flush=True)
            self.ticks += 1

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for ep in self.endpoints:
            ep.close()

    @classmethod
    @contextlib.asynccontextmanager
    async def start(
        cls,
        homes: Sequence[tuple[float, float, float]] | None = None,
        *,
        base_port: int = DEFAULT_BASE_PORT,
        system_ids: Sequence[int] | None = None,
        ports: Sequence[int] | None = None,
        airframe: Airframe | None = None,
        faults: Faults | Sequence[Faults] | None = None,
        params: dict | Sequence[dict] | None = None,
        time_scale: float = 1.0,
        tick_hz: float | None = None,
        vehicles: Iterable[VehicleConfig] | None = None,
        log_commands: bool = False,
        rates: str | None = None,
    ) -> AsyncIterator[SimFleet]:
        """Start vehicles in the running loop; stop them on exit.

        ``rates``: "normal" (PX4's default GCS-link stream rates) or "onboard" (PX4 SITL's API
        link); None keeps each VehicleConfig's own. ``tick_hz`` defaults to 50 (100 for onboard).
        """
        cfgs = (
            list(vehicles)
            if vehicles is not None
            else specs_from_homes(homes or [], base_port, system_ids, ports, airframe, faults, params, log_commands)
        )
        if rates is not None:
            for c in cfgs:
                c.rates = rates
        if tick_hz is None:  # fast enough for the fastest default stream (ATTITUDE 100 Hz on "onboard")
            tick_hz = 100.0 if any(c.rates == "onboard" for c in cfgs) else 50.0
        fleet = cls(FleetSpec(cfgs, time_scale=time_scale, tick_hz=tick_hz))
        await fleet.open()
        try:
            yield fleet
        finally:
            await fleet.close()


async def run_fleet(
    vehicles: list[VehicleConfig], time_scale: float = 1.0, tick_hz: float = 50.0, stop: asyncio.Event | None = None
) -> SimFleet:
    """Run until ``stop`` is set (or the task is cancelled); always closes the sockets."""
    fleet = SimFleet(FleetSpec(vehicles, time_scale=time_scale, tick_hz=tick_hz))
    await fleet.open()
    try:
        if stop is None:
            await asyncio.Event().wait()
        else:
            await stop.wait()
    finally:
        await fleet.close()
    return fleet
