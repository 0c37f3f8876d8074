"""Field-trial operations on a fleet: preflight checks, status, and hold / RTL / land / takeoff / fence.

Built on :class:`gcs.fly.vehicle.UavLink` (vehicles that share a connection share
one MAVSDK instance; every command goes through ``UavLink.send_command``, every
call bounded) and :func:`gcs.fly.fleet.each` (all vehicles at
once, each with its own timeout), so one vehicle that does not answer costs the
others nothing: its row says ``TIMEOUT`` (or why it failed) and the rest are done.

Nothing here prints or parses arguments; :mod:`gcs.commands.ops` does that. The
results are plain dataclasses so a test or a script can read them.

How the fence on board is compared: MAVSDK 4.1.0's ``Geofence.download_geofence``
reads the vehicle's FENCE mission back (MISSION_REQUEST_LIST with mission_type
FENCE); the polygons read back are compared vertex by vertex with the fleet
file's inclusion polygon and exclusion zones (:func:`gcs.fly.vehicle.fence_mismatch`,
1e-7 deg tolerance for the int32 encoding).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from .config import Fleet, Vehicle
from .errors import InputError
from .fly.fleet import each
from .fly.vehicle import CommandResult, UavLink, VehicleError, failed, fence_mismatch, fence_polygons, open_links
from .geo import distance_m
from .plan.period import fence_of

#: A vehicle whose reported home is further than this from the fleet file's home fails preflight:
#: usually the wrong vehicle on this link, or a stale fleet file.
HOME_TOLERANCE_M = 50.0
#: GPS check: at least a 3D fix and this many satellites (PX4's EKF2_REQ_NSATS default is 6).
MIN_SATELLITES = 6
#: After battery and home are known, how long health / pre-arm may take to turn good before the check fails.
HEALTH_GRACE_S = 3.0
CHECKS = ("connection", "system_id", "autopilot", "health", "gps", "home", "battery", "fence", "armable")
#: Actions that change what a vehicle does or enforces: a person confirms them (or passes --yes).
CONFIRM = ("takeoff", "rtl", "land", "fence")


@dataclass
class Check:
    """One PASS/FAIL row cell; ``ok=None`` means not checked (an earlier step failed)."""

    name: str
    ok: bool | None
    detail: str = ""

    @property
    def mark(self) -> str:
        return "PASS" if self.ok else ("FAIL" if self.ok is False else "-")


@dataclass
class VehicleCheck:
    id: str
    checks: list[Check] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "ok": self.ok, "checks": [asdict(c) for c in self.checks]}


@dataclass
class ActionRow:
    """One vehicle's answer to an action: the acknowledgement and what it did next."""

    id: str
    action: str
    ok: bool
    result: str
    latency_s: float = 0.0
    detail: str = ""
    mode_after: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------- selection
def select(fleet: Fleet, only: str | None) -> list[Vehicle]:
    """The vehicles named by ``--only ID,ID`` (all when None); an unknown id is an :class:`InputError`."""
    if only is None:
        return list(fleet.vehicles)
    ids = [s.strip() for s in only.split(",") if s.strip()]
    if not ids:
        raise InputError("--only: no vehicle id given")
    known = {v.id: v for v in fleet.vehicles}
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise InputError(
            f"--only: unknown vehicle id{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
            f"the fleet has {', '.join(known)}"
        )
    seen: list[Vehicle] = []
    for i in ids:
        if known[i] not in seen:
            seen.append(known[i])
    return seen


# ---------------------------------------------------------------------------- links
@dataclass
class Session:
    """Open links to the chosen vehicles; ``errors[id]`` says why a vehicle could not be connected."""

    fleet: Fleet
    links: dict[str, UavLink]
    errors: dict[str, str]

    def connected(self) -> list[UavLink]:
        return [l for vid, l in self.links.items() if vid not in self.errors and l.connected]

    async def close(self) -> None:
        await asyncio.gather(*(l.close() for l in self.links.values()), return_exceptions=True)


async def open_session(fleet: Fleet, vehicles: list[Vehicle], connect_timeout_s: float | None = None) -> Session:
    """Connect every chosen vehicle at once, one MAVSDK instance per connection (bounded by ``connect_timeout_s``)."""
    timeout = fleet.timeouts.connect_s if connect_timeout_s is None else connect_timeout_s
    links = open_links(vehicles, fleet)

    async def one(link: UavLink) -> str | None:
        try:
            await link.connect(timeout)
            return None
        except VehicleError as err:
            return str(err)

    res = await each(links.values(), one, timeout + 3.0, "connect")
    errors = {}
    for vid, r in res.items():
        if isinstance(r, CommandResult):
            errors[vid] = f"{vid}: connect {r.result} {r.detail}".strip()
        elif r is not None:
            errors[vid] = r
    return Session(fleet, links, errors)


# ---------------------------------------------------------------------------- preflight
def _connect_failure(vid: str, why: str) -> VehicleCheck:
    """Rows for a vehicle that never got past ``connect``: which check failed is in the error text."""
    rep = VehicleCheck(vid)
    if "system id" in why:
        rep.checks += [Check("connection", True, "heard an autopilot"), Check("system_id", False, why)]
    elif "autopilot" in why and "heartbeat says" in why:
        rep.checks += [
            Check("connection", True, "heard an autopilot"),
            Check("system_id", True),
            Check("autopilot", False, why),
        ]
    else:
        rep.checks.append(Check("connection", False, why))
    done = {c.name for c in rep.checks}
    rep.checks += [Check(n, None, "not checked: no connection") for n in CHECKS if n not in done]
    return rep


async def fence_on_board(link: UavLink, fleet: Fleet, timeout_s: float | None = None) -> Check:
    """Download the vehicle's fence and compare it with the fleet file's."""
    t0 = time.monotonic()
    try:
        got = await link.download_fence(timeout_s)
    except Exception as err:  # GeofenceError, TimeoutError, WedgedError: the one translation says why
        r = failed(link.id, "fence", err, t0)
        return Check("fence", False, f"cannot read the fence back: {r.result}" + (f" ({r.detail})" if r.detail else ""))
    polys = list(getattr(got, "polygons", []) or [])
    if not polys:
        return Check("fence", False, "no fence on board: run `gcs ops fence`")
    problem = fence_mismatch(fence_polygons(fleet), polys)
    if problem:
        return Check("fence", False, f"fence on board differs from the fleet file: {problem}")
    return Check("fence", True, f"{len(polys)} polygon(s) on board equal the fleet file")


async def preflight_vehicle(link: UavLink, fleet: Fleet, wait_s: float = 8.0) -> VehicleCheck:
    """Every check for one connected vehicle; waits up to ``wait_s`` for telemetry to arrive."""
    rep = VehicleCheck(link.id)
    rep.checks.append(Check("connection", True, f"{link.cfg.connection}"))
    rep.checks.append(Check("system_id", True, f"{link.system_id}"))
    want_ap = link.cfg.autopilot
    rep.checks.append(
        Check("autopilot", True, f"{link.autopilot}" + ("" if want_ap == "auto" else f" (fleet file: {want_ap})"))
    )
    await _wait_for_telemetry(link, wait_s)
    tel = link.tel
    rep.checks.append(
        Check(
            "health",
            tel.health_ok,
            "global position and home ok" if tel.health_ok else "global position or home position not ok",
        )
    )
    rep.checks.append(_gps_check(link))
    rep.checks.append(_home_check(link, fleet))
    rep.checks.append(_battery_check(link, fleet))
    rep.checks.append(await fence_on_board(link, fleet))
    rep.checks.append(_armable_check(link))
    return rep


async def _wait_for_telemetry(link: UavLink, wait_s: float) -> None:
    """First everything a verdict needs (battery, home), then a short grace for health/pre-arm to settle:
    a vehicle that is simply not ready must not hold the crew up for the whole wait."""
    t0 = time.monotonic()
    await link.wait_for(lambda t: math.isfinite(t.battery_pct) and math.isfinite(t.home_lat), wait_s)
    grace = max(0.0, min(HEALTH_GRACE_S, wait_s - (time.monotonic() - t0)))
    await link.wait_for(lambda t: t.health_ok and t.armable, grace)


def _gps_check(link: UavLink) -> Check:
    """A 3D fix with enough satellites, from the last GPS_RAW_INT."""
    tel = link.tel
    if not math.isfinite(tel.gps_at):
        return Check("gps", False, "no GPS_RAW_INT report")
    fix, sats = tel.gps_fix, tel.gps_satellites
    ok = fix >= 3 and sats >= MIN_SATELLITES
    return Check(
        "gps",
        ok,
        f"{tel.gps_fix_name}, {sats} satellites" + ("" if ok else f" (need 3D fix and >= {MIN_SATELLITES})"),
    )


def _home_check(link: UavLink, fleet: Fleet) -> Check:
    """Reported home inside the geofence and near the fleet file's home (else: wrong vehicle on the link?)."""
    tel = link.tel
    if not math.isfinite(tel.home_lat):
        return Check("home", False, "no home position reported")
    off = float(distance_m(tel.home_lat, tel.home_lon, link.cfg.home.lat, link.cfg.home.lon))
    inside = bool(fence_of(fleet.geofence).contains(tel.home_lat, tel.home_lon))  # built once per fleet
    ok = inside and off <= HOME_TOLERANCE_M
    why = f"{tel.home_lat:.6f},{tel.home_lon:.6f}, {off:.0f} m from the fleet file's home"
    if not inside:
        why += ", OUTSIDE the geofence"
    elif off > HOME_TOLERANCE_M:
        why += f" (> {HOME_TOLERANCE_M:g} m: wrong vehicle on this link?)"
    return Check("home", ok, why)


def _battery_check(link: UavLink, fleet: Fleet) -> Check:
    """Enough charge to start, per the fleet file's min_start_pct."""
    tel = link.tel
    if not math.isfinite(tel.battery_pct):
        return Check("battery", False, "no battery report")
    ok = tel.battery_pct >= fleet.battery.min_start_pct
    return Check(
        "battery",
        ok,
        f"{tel.battery_pct:.0f}%" + ("" if ok else f" < min_start_pct {fleet.battery.min_start_pct:g}%"),
    )


def _armable_check(link: UavLink) -> Check:
    """Pre-arm verdict, with the vehicle's last status text when it is not armable."""
    armable = link.tel.armable
    last = _last_text(link)
    return Check(
        "armable",
        armable,
        "pre-arm checks pass" if armable else "not armable" + (f" (last message: {last})" if last else ""),
    )


def _last_text(link: UavLink) -> str:
    texts = list(link.tel.status_texts)
    return texts[-1][2] if texts else ""


async def preflight(session: Session, wait_s: float = 8.0, timeout_s: float | None = None) -> list[VehicleCheck]:
    """Preflight every vehicle of the session at once; a vehicle that hangs gets a TIMEOUT row."""
    fleet = session.fleet
    limit = timeout_s if timeout_s is not None else wait_s + 2 * fleet.timeouts.command_s + 5.0
    ok_links = session.connected()
    res = await each(ok_links, lambda l: preflight_vehicle(l, fleet, wait_s), limit, "preflight")
    out = []
    for vid in session.links:
        if vid in session.errors:
            out.append(_connect_failure(vid, session.errors[vid]))
        elif isinstance(res.get(vid), VehicleCheck):
            out.append(res[vid])
        else:
            r = res.get(vid)
            why = f"{r.result} {r.detail}".strip() if isinstance(r, CommandResult) else "no result"
            rep = VehicleCheck(
                vid,
                [
                    Check("connection", True),
                    Check("system_id", True),
                    Check("autopilot", True),
                    Check("health", False, f"preflight {why}"),
                ],
            )
            rep.checks += [Check(n, None, "not checked") for n in CHECKS[4:]]
            out.append(rep)
    return out


# ---------------------------------------------------------------------------- actions
async def do_takeoff(link: UavLink, fleet: Fleet, wait_s: float = 8.0) -> CommandResult:
    """Preflight, then takeoff altitude, arm, take off; the result is the takeoff ACK (or the first failure)."""
    rep = await preflight_vehicle(link, fleet, wait_s)
    if not rep.ok:
        bad = [f"{c.name}: {c.detail}" for c in rep.checks if c.ok is False]
        return CommandResult(link.id, "takeoff", False, "PREFLIGHT_FAIL", 0.0, detail="; ".join(bad))
    alt = await link.set_takeoff_altitude(fleet.altitude_m)
    if not alt.ok:
        return CommandResult(link.id, "takeoff", False, f"TAKEOFF_ALT_{alt.result}", alt.latency_s, detail=alt.detail)
    arm = await link.arm()
    if not arm.ok:
        return CommandResult(
            link.id, "takeoff", False, f"ARM_{arm.result}", arm.latency_s, detail=arm.detail or _last_text(link)
        )
    return await link.takeoff()


async def act(session: Session, action: str, wait_s: float = 8.0, timeout_s: float | None = None) -> list[ActionRow]:
    """Run one action on every connected vehicle of the session at once; one row per chosen vehicle."""
    fleet = session.fleet
    cmd_s = fleet.timeouts.command_s
    fns: dict[str, Callable[[UavLink], Awaitable[Any]]] = {
        "hold": lambda l: l.action("hold"),
        "rtl": lambda l: l.action("rtl"),
        "land": lambda l: l.action("land"),
        "takeoff": lambda l: do_takeoff(l, fleet, wait_s),
        "fence": lambda l: l.upload_fence(),
    }
    if action not in fns:
        raise InputError(f"unknown action {action!r}; expected one of {', '.join(fns)}")
    # Bound per vehicle: takeoff runs a preflight first; fence is upload + download (each retried on a
    # MAVSDK timeout), then the breach-action parameters.
    fence_s = max((link.fence_budget_s() for link in session.connected()), default=cmd_s) + 2
    limit = (
        timeout_s
        if timeout_s is not None
        else {"takeoff": wait_s + 6 * cmd_s + 5, "fence": fence_s}.get(action, cmd_s + 2)
    )
    res = await each(session.connected(), fns[action], limit, action)
    if action in ("hold", "rtl", "land", "takeoff"):
        await asyncio.sleep(min(1.5, cmd_s))  # let the next HEARTBEAT show the new mode
    rows = []

    def mode(link: UavLink) -> str:
        return "" if action == "fence" else link.tel.flight_mode

    for vid, link in session.links.items():
        if vid in session.errors:
            rows.append(ActionRow(vid, action, False, "NOT_CONNECTED", 0.0, session.errors[vid]))
            continue
        r = res.get(vid)
        if isinstance(r, CommandResult):
            rows.append(ActionRow(vid, action, r.ok, r.result, round(r.latency_s, 3), r.detail, mode(link)))
        else:
            rows.append(ActionRow(vid, action, False, "NO_RESULT", 0.0, repr(r)[:200], mode(link)))
    return rows


# ---------------------------------------------------------------------------- status
def status_row(link: UavLink | None, vid: str, error: str | None = None) -> dict[str, Any]:
    """One vehicle's status as a flat dict (mode, armed, position, altitude, battery, link age)."""
    if link is None or error:
        return {"id": vid, "connected": False, "error": error or "not connected"}
    t = link.tel
    age = t.link_age_s() if t.heartbeats or math.isfinite(t.heartbeat_at) else math.inf

    def num(x: float, nd: int) -> float | None:
        return round(x, nd) if math.isfinite(x) else None

    return {
        "id": vid,
        "connected": True,
        "system_id": link.system_id,
        "autopilot": link.autopilot,
        "link_ok": link.link_ok(),
        "link_age_s": num(age, 2),
        "mode": t.flight_mode,
        "armed": t.armed if t.armed_known() else None,  # None: no HEARTBEAT processed yet (Telemetry.armed_known)
        "in_air": t.in_air,
        "landed_state": t.landed_state,
        "lat": num(t.lat, 7),
        "lon": num(t.lon, 7),
        "rel_alt_m": num(t.rel_alt_m, 1),
        "alt_amsl_m": num(t.alt_amsl_m, 1),
        "battery_pct": num(t.battery_pct, 1),
        "voltage_v": num(t.voltage_v, 2),
        "last_text": _last_text(link),
    }


def status_rows(session: Session) -> list[dict[str, Any]]:
    return [status_row(session.links.get(vid), vid, session.errors.get(vid)) for vid in session.links]
