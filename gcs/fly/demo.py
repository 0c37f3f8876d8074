"""A complete flight in well under a minute: the built-in SITL fleet, a synthetic crowd, a few short periods.

Everything the live service does happens here (real MAVSDK, real MAVLink over
loopback UDP, preflight, fence upload, takeoff, prediction, placement,
Kuhn-Munkres, repositions with ACK checks, exit action, flight log, report);
only the clock is compressed: the simulator runs ``time_scale`` x real time
and the synthetic feed is replayed at the same speed-up, so a 30 s period
takes 30 / time_scale wall seconds and the vehicles' speeds, climb rates and
battery drain stay consistent with the UEs' motion.
"""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from ..config import Fleet, parse_fleet
from ..feed import FixFeed
from ..feed.synthetic import SyntheticFeed
from .controller import Controller, LiveFleet, RunOptions, RunSummary, default_executor_threads
from .log import FlightLog

CENTER = (39.9845, 116.3160)


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports free on loopback right now (never a fixed 14540: others run tests too)."""
    socks: list[socket.socket] = []
    ports: list[int] = []
    try:
        while len(ports) < n:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


def demo_fleet_dict(
    ports: list[int],
    *,
    period_s: float = 30.0,
    sample_interval_s: float = 1.0,
    sample_window_s: float = 20.0,
    altitude_m: float = 20.0,
    ues: int = 60,
    seed: int = 3,
    half_side_deg: tuple[float, float] = (0.0040, 0.0052),
    battery: dict | None = None,
    exit_action: str = "rtl",
    spacing_m: float = 40.0,
) -> dict[str, Any]:
    """A fleet file (as a dict) for ``len(ports)`` vehicles around :data:`CENTER` with short periods."""
    lat0, lon0 = CENTER
    dlat, dlon = half_side_deg
    n = len(ports)
    dlon_home = spacing_m / (111_320.0 * math.cos(math.radians(lat0)))
    vehicles = [
        {
            "id": f"uav{i + 1}",
            "system_id": i + 1,
            "connection": f"udpin://127.0.0.1:{p}",  # loopback: nothing off this host can feed the demo MAVLink
            "home": {"lat": lat0, "lon": lon0 + (i - (n - 1) / 2) * dlon_home, "alt_amsl_m": 50.0},
        }
        for i, p in enumerate(ports)
    ]
    ring = [
        [lat0 - dlat, lon0 - dlon],
        [lat0 - dlat, lon0 + dlon],
        [lat0 + dlat, lon0 + dlon],
        [lat0 + dlat, lon0 - dlon],
        [lat0 - dlat, lon0 - dlon],
    ]
    return {
        "name": "demo",
        "altitude_m": altitude_m,
        "period_s": period_s,
        "sample_interval_s": sample_interval_s,
        "sample_window_s": sample_window_s,
        "exit_action": exit_action,
        "vehicles": vehicles,
        "airframes": {"default": {"battery_wh": 150.0, "cruise_speed_m_s": 10.0}},
        "geofence": {"inclusion": ring, "exclusions": [], "margin_m": 10.0, "max_alt_m": 120.0, "action": "rtl"},
        "battery": battery or {"min_start_pct": 60.0, "reserve_pct": 25.0, "low_pct": 20.0},
        "placement": {
            "environment": "urban",
            "carrier_hz": 2.0e9,
            "max_path_loss_db": 100.0,
            "bandwidth_hz": 20.0e6,
            "min_rate_hz": 0.5e6,
        },
        "prediction": {"model": "cv", "history_s": sample_window_s, "horizon_s": period_s, "step_s": sample_interval_s},
        "feed": {"kind": "synthetic", "ues": ues, "seed": seed},
        "timeouts": {"connect_s": 15.0, "command_s": 3.0, "takeoff_s": 30.0, "arrival_s": 60.0, "link_lost_s": 2.5},
    }


def demo_fleet(ports: list[int], **kw: Any) -> Fleet:
    return parse_fleet(demo_fleet_dict(ports, **kw), "<demo fleet>")


@dataclass
class FlightResult:
    summary: RunSummary
    log: FlightLog
    sim: Any  # the sitl SimFleet (closed by now), for tests to inspect true vehicle state


async def fly_against_sitl(
    fleet: Fleet,
    feed: FixFeed,
    log: FlightLog,
    *,
    periods: int | None,
    time_scale: float = 1.0,
    on_period: Callable[[dict], None] | None = None,
    sim_params: list[dict] | None = None,
    during: Callable[[Any, Controller], Any] | None = None,
    predictor: str | None = None,
    handle_signals: bool = False,
) -> FlightResult:
    """Start the built-in SITL for ``fleet`` in this event loop, fly ``periods`` periods, stop everything.

    ``during(sim, controller)`` (a coroutine function) runs alongside the flight, for tests
    that inject faults; ``sim_params[i]`` are simulator parameters for vehicle ``i``.
    """
    from sitl.runner import SimFleet, specs_from_fleet

    loop = asyncio.get_running_loop()
    loop.set_default_executor(ThreadPoolExecutor(default_executor_threads(len(fleet.vehicles))))
    specs = specs_from_fleet(fleet)
    if sim_params:
        for spec, extra in zip(specs, sim_params):
            spec.params.update(extra or {})
    async with SimFleet.start(vehicles=specs, time_scale=time_scale) as sim:
        ctl = Controller(
            fleet,
            feed,
            LiveFleet(fleet, log),
            log,
            RunOptions(periods=periods, on_period=on_period, predictor=predictor, handle_signals=handle_signals),
        )
        side = asyncio.create_task(during(sim, ctl)) if during else None
        try:
            summary = await ctl.run()
        finally:
            if side is not None:
                side.cancel()
                await asyncio.gather(side, return_exceptions=True)
        await asyncio.sleep(0.2)  # let the exit action's first effects show in the simulator
    return FlightResult(summary, log, sim)


def demo_feed(
    fleet: Fleet,
    periods: int,
    speedup: float,
    area_m: float = 500.0,
    mix: tuple[tuple[str, float], ...] | None = None,
) -> SyntheticFeed:
    """The demo's synthetic crowd; ``mix`` picks its kinds (default: the project's mix)."""
    duration = (periods + 3) * fleet.period_s + fleet.sample_window_s
    return SyntheticFeed(
        fleet, fleet.feed.ues, duration, fleet.sample_interval_s, speedup, seed=fleet.feed.seed, area_m=area_m, mix=mix
    )
