"""The fleet file: pydantic models and :func:`load_fleet`, which turns any mistake into one line.

A fleet file describes everything one service run needs to know and nothing it
could guess: the vehicles and how to reach them, the fixed flight altitude, the
period T with the sampling interval lambda and window tau, the geofence, the
battery limits and the placement's radio parameters. Unknown keys are errors
(a typo must not silently fall back to a default), and so are duplicate ids,
coordinates out of range, and fence polygons that do not close or cross
themselves.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError, read_text
from .fence import Fence, polygon_problem

Lat = Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False)]
Lon = Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Percent = Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]

CONNECTION_SCHEMES = (
    "udpin://",
    "udpout://",
    "udp://",
    "tcpin://",
    "tcpout://",
    "tcp://",
    "serial://",
    "serial_flowcontrol://",
)
#: Deprecated MAVSDK spellings and what MAVSDK 4 reads them as (udp:// listens, tcp:// connects out).
_SCHEME_ALIASES = {"udp": "udpin", "tcp": "tcpout"}


def parse_connection(url: str) -> tuple[str, str, int | str]:
    """``(scheme, host or device, port or baud)`` of a MAVSDK connection URL, as MAVSDK 4.1.0 parses it.

    Rules checked against ``Mavsdk.add_any_connection`` itself: UDP/TCP need an
    IP address (MAVSDK does not resolve names; only the deprecated ``udp://`` and
    ``tcp://`` may leave it empty) and a port 1..65535; serial needs
    ``/dev/PATH:BAUD``. Raises ``ValueError`` naming the problem.
    """
    import ipaddress

    scheme, sep, rest = url.partition("://")
    if not sep or f"{scheme}://" not in CONNECTION_SCHEMES:
        raise ValueError(f"unknown connection URL {url!r}; expected one of {', '.join(CONNECTION_SCHEMES)}")
    where, colon, tail = rest.rpartition(":")
    if scheme.startswith("serial"):
        if not (colon and where and tail.isdigit() and int(tail) > 0):
            raise ValueError(
                f"connection {url!r}: a serial URL needs a device and a baud rate, e.g. serial:///dev/ttyUSB0:57600"
            )
        return scheme, where, int(tail)
    if not colon or not tail.isdigit() or not 0 < int(tail) < 65536:
        raise ValueError(f"connection {url!r}: needs HOST:PORT with a port 1..65535, e.g. {scheme}://127.0.0.1:14540")
    if where or scheme not in _SCHEME_ALIASES:
        try:
            ipaddress.ip_address(where)
        except ValueError:
            raise ValueError(
                f"connection {url!r}: host {where!r} is not an IP address (MAVSDK does not resolve names)"
            ) from None
    return _SCHEME_ALIASES.get(scheme, scheme), where or "0.0.0.0", int(tail)


def connection_key(url: str) -> str:
    """The one link a URL means: vehicles whose URLs have the same key share one MAVSDK connection."""
    scheme, where, port = parse_connection(url)
    return f"{scheme}://{where}:{port}"


def _listens_on(url: str) -> tuple[str, int] | None:
    """(protocol, local port) a listening URL binds, for the same-port-twice check."""
    scheme, _where, port = parse_connection(url)
    return (scheme[:3], int(port)) if scheme in ("udpin", "tcpin") else None


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Position(_Strict):
    """A WGS84 position; ``alt_amsl_m`` is the ground (home) altitude above mean sea level."""

    lat: Lat
    lon: Lon
    alt_amsl_m: Annotated[float, Field(ge=-500.0, le=9000.0, allow_inf_nan=False)] = 0.0


class Airframe(_Strict):
    """Rotary-wing propulsion model parameters (Zeng, Xu, Zhang, IEEE TWC 2019, Table I defaults).

    ``P(V) = P0 (1 + 3V^2/U_tip^2) + Pi sqrt(sqrt(1 + V^4/(4 v0^4)) - V^2/(2 v0^2)) + d0 rho s A V^3 / 2``
    with ``P0 = delta/8 rho s A Omega^3 R^3`` and ``Pi = (1 + k) W^1.5 / sqrt(2 rho A)``.
    """

    weight_n: Positive = 20.0  # W, aircraft weight
    air_density_kg_m3: Positive = 1.225  # rho
    rotor_radius_m: Positive = 0.4  # R
    rotor_disc_area_m2: Positive = 0.503  # A
    blade_angular_velocity_rad_s: Positive = 300.0  # Omega
    tip_speed_m_s: Positive = 120.0  # U_tip
    rotor_solidity: Positive = 0.05  # s
    fuselage_drag_ratio: Positive = 0.6  # d0
    induced_power_correction: NonNegative = 0.1  # k
    mean_hover_induced_velocity_m_s: Positive = 4.03  # v0
    profile_drag_coefficient: Positive = 0.012  # delta
    battery_wh: Positive = 150.0
    cruise_speed_m_s: Positive = 10.0
    max_speed_m_s: Positive = 15.0
    climb_rate_m_s: Positive = 3.0
    descent_rate_m_s: Positive = 1.5


class Vehicle(_Strict):
    """One UAV-BS: its name, MAVLink system id, MAVSDK connection URL and home."""

    id: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")]
    system_id: Annotated[int, Field(ge=1, le=254)]
    connection: str
    home: Position
    airframe: str = "default"
    # Which flight stack to expect; "auto" trusts the heartbeat's autopilot field.
    # The vehicle layer refuses to fly a vehicle whose heartbeat contradicts this.
    # One of the dialects in gcs/fly/dialects/ (px4, ardupilot).
    autopilot: str = "auto"

    @field_validator("autopilot")
    @classmethod
    def _known_autopilot(cls, v: str) -> str:
        from .fly import dialect  # the registry of flight stacks (pure data); imported only to check the name

        if v != "auto" and v not in dialect.names():
            raise ValueError(f"unknown autopilot {v!r}; expected auto, {', '.join(dialect.names())}")
        return v

    @field_validator("connection")
    @classmethod
    def _known_scheme(cls, v: str) -> str:
        parse_connection(v)
        return v


Ring = list[tuple[Lat, Lon]]


class Geofence(_Strict):
    """Inclusion polygon and exclusion zones as closed (lat, lon) rings, plus limits."""

    inclusion: Ring
    exclusions: list[Ring] = []
    margin_m: NonNegative = 5.0
    max_alt_m: Positive = 120.0
    action: Literal["hold", "rtl", "land"] = "rtl"

    @field_validator("inclusion")
    @classmethod
    def _inclusion_ok(cls, v: Ring) -> Ring:
        problem = polygon_problem(v)
        if problem:
            raise ValueError(f"polygon {problem}")
        return v

    @field_validator("exclusions")
    @classmethod
    def _exclusions_ok(cls, v: list[Ring]) -> list[Ring]:
        for i, ring in enumerate(v):
            problem = polygon_problem(ring)
            if problem:
                raise ValueError(f"zone {i}: polygon {problem}")
        return v

    def fence(self) -> Fence:
        return Fence(
            tuple((a, b) for a, b in self.inclusion),
            tuple(tuple((a, b) for a, b in z) for z in self.exclusions),
            self.margin_m,
        )


class Battery(_Strict):
    """Battery limits in percent of capacity."""

    min_start_pct: Percent = 60.0  # preflight refuses to launch below this
    reserve_pct: Percent = 25.0  # must remain after reaching a target and flying home
    low_pct: Percent = 20.0  # a report below this sends the vehicle home

    @model_validator(mode="after")
    def _ordered(self) -> Battery:
        if not self.low_pct <= self.reserve_pct <= self.min_start_pct:
            raise ValueError(
                f"need low_pct <= reserve_pct <= min_start_pct, got {self.low_pct}, {self.reserve_pct}, {self.min_start_pct}"
            )
        return self


class Placement(_Strict):
    """Radio parameters of the density-aware placement (Lai, Chen, Wang, IEEE WCL 2019).

    The coverage radius follows from the Al-Hourani air-to-ground path-loss model
    at the fleet altitude, unless ``coverage_radius_m`` is given directly. Each
    UAV-BS serves at most ``floor(bandwidth_hz / min_rate_hz)`` users: the
    knapsack capacity, where ``min_rate_hz`` is the bandwidth one user needs for
    its guaranteed rate.
    """

    environment: Literal["suburban", "urban", "dense_urban", "high_rise_urban"] = "urban"
    carrier_hz: Positive = 2.0e9
    max_path_loss_db: Positive = 100.0
    coverage_radius_m: Positive | None = None
    bandwidth_hz: Positive = 20.0e6
    min_rate_hz: Positive = 0.2e6
    seed: int = 0

    @property
    def capacity_users(self) -> int:
        return int(math.floor(self.bandwidth_hz / self.min_rate_hz + 1e-9))


class Prediction(_Strict):
    """Which predictor the controller uses: a model file, or a named baseline."""

    model: str = "cv"  # "esn:PATH.npz", "cv", "last", ...
    history_s: Positive = 900.0  # paper: 15 min of history ...
    horizon_s: Positive = 300.0  # ... -> the next 5 min
    step_s: Positive = 3.0  # at 3 s steps
    # whole_period: place for each UE's predicted trajectory over the period (samples_per_period points);
    # midpoint: the paper's one predicted point per UE at T/2 (for the reproduction)
    planner: Literal["whole_period", "midpoint"] = "whole_period"
    samples_per_period: Annotated[int, Field(ge=1, le=100)] = 10
    # guard: score each predictor's own past forecasts online and shrink them toward the current positions
    # (down to reactive) where they do not beat "last position"; false plans on the raw forecast
    guard: bool = True
    max_ue_speed_m_s: Positive = 60.0  # no forecast moves a UE faster than this (long-lead extrapolation bound)


class Feed(_Strict):
    """Where UE fixes come from."""

    kind: Literal["synthetic", "csv", "geolife", "udp"] = "synthetic"
    path: str | None = None  # csv file or GeoLife Data/ directory
    bind: str = "127.0.0.1:47800"  # udp: address to listen on
    speedup: Positive = 1.0  # replay/synthetic time compression
    ues: Annotated[int, Field(ge=1)] = 60  # synthetic crowd size
    seed: int = 0
    # A live feed's ``t`` is Unix time: a fix further than this from the wall clock is dropped (``clock_skew``),
    # so one bad datagram can neither jump decision time ahead nor anchor it in 1970.
    max_clock_skew_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 10.0
    # At most this many UEs live at once (a fix within tau); a new id beyond it is dropped (``too_many_ues``).
    max_ues: Annotated[int, Field(ge=1, le=1_000_000)] = 10_000
    # A UDP datagram longer than this is dropped unparsed (``oversized``).
    max_datagram_bytes: Annotated[int, Field(ge=64, le=65507)] = 8192
    # geolife: every trip starts together; True also moves each trip (rigidly) to start in the fleet's area
    recentre: bool = True

    @model_validator(mode="after")
    def _path_needed(self) -> Feed:
        if self.kind in ("csv", "geolife") and not self.path:
            raise ValueError(f"feed kind {self.kind!r} needs a path")
        return self


class Timeouts(_Strict):
    """Per-call limits: no vehicle call waits longer than these."""

    connect_s: Positive = 30.0
    command_s: Positive = 5.0
    takeoff_s: Positive = 60.0
    arrival_s: Positive = 300.0
    link_lost_s: Positive = 3.0


class Fleet(_Strict):
    """A whole fleet file."""

    name: str = "fleet"
    altitude_m: Annotated[float, Field(gt=2.0, allow_inf_nan=False)]  # above home, same for every UAV-BS
    period_s: Positive  # T
    sample_interval_s: Positive  # lambda
    sample_window_s: Positive  # tau
    vehicles: Annotated[list[Vehicle], Field(min_length=1)]
    airframes: dict[str, Airframe] = {"default": Airframe()}
    geofence: Geofence
    battery: Battery = Battery()
    placement: Placement = Placement()
    prediction: Prediction = Prediction()
    feed: Feed = Feed()
    timeouts: Timeouts = Timeouts()
    exit_action: Literal["hold", "rtl", "land"] = "rtl"

    @model_validator(mode="after")
    def _consistent(self) -> Fleet:
        seen_ids: dict[str, int] = {}
        seen_sys: dict[tuple[str, int], str] = {}  # system ids are unique per link (connection)
        listening: dict[tuple[str, int], tuple[str, str]] = {}
        for i, v in enumerate(self.vehicles):
            if v.id in seen_ids:
                raise ValueError(f"vehicles[{i}].id: duplicate id {v.id!r} (also vehicles[{seen_ids[v.id]}])")
            key = connection_key(v.connection)
            if (key, v.system_id) in seen_sys:
                raise ValueError(
                    f"vehicles[{i}].system_id: duplicate system id {v.system_id} on connection {v.connection} "
                    f"(also used by {seen_sys[(key, v.system_id)]})"
                )
            bind = _listens_on(v.connection)
            if bind is not None and listening.setdefault(bind, (key, v.id))[0] != key:
                other = listening[bind]
                raise ValueError(
                    f"vehicles[{i}].connection: {v.connection} listens on the same port as {other[1]}'s "
                    f"{other[0]}; give vehicles on one link the same connection string"
                )
            if v.airframe not in self.airframes:
                raise ValueError(
                    f"vehicles[{i}].airframe: unknown airframe {v.airframe!r}; defined: {', '.join(sorted(self.airframes))}"
                )
            seen_ids[v.id] = i
            seen_sys[(key, v.system_id)] = v.id
        if self.sample_interval_s > self.sample_window_s:
            raise ValueError(
                f"sample_interval_s ({self.sample_interval_s}) is longer than sample_window_s ({self.sample_window_s})"
            )
        if self.altitude_m > self.geofence.max_alt_m:
            raise ValueError(f"altitude_m {self.altitude_m} is above geofence.max_alt_m {self.geofence.max_alt_m}")
        fence = self.geofence.fence()
        for i, v in enumerate(self.vehicles):
            if not bool(fence.contains(v.home.lat, v.home.lon)):
                raise ValueError(f"vehicles[{i}].home: ({v.home.lat}, {v.home.lon}) is outside the geofence")
        return self

    def airframe_of(self, vehicle: Vehicle) -> Airframe:
        return self.airframes[vehicle.airframe]

    def vehicle(self, vehicle_id: str) -> Vehicle:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def format_validation_error(source: str, err: ValidationError) -> str:
    """The most telling problem of a pydantic error as ``source: field.path: message``.

    A misspelt key shows up twice, as an unknown key and as a missing field; the
    unknown key is reported first, with the missing field it probably meant.
    """
    errors = err.errors()
    unknown = [e for e in errors if e.get("type") == "extra_forbidden"]
    first = unknown[0] if unknown else errors[0]
    where = _loc(tuple(first.get("loc", ())))
    msg = first.get("msg", "invalid")
    msg = msg.removeprefix("Value error, ")
    if first.get("type") == "extra_forbidden":
        loc = tuple(first.get("loc", ()))
        missing = [str(e["loc"][-1]) for e in errors if e.get("type") == "missing" and tuple(e["loc"][:-1]) == loc[:-1]]
        guess = difflib.get_close_matches(str(loc[-1]) if loc else "", missing, n=1)
        msg = "unknown key" + (f" (did you mean {guess[0]!r}?)" if guess else "")
    elif first.get("type") == "missing":
        msg = "required field missing"
    more = len(err.errors()) - 1
    suffix = f" (+{more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{source}: {where + ': ' if where else ''}{msg}{suffix}"


def parse_fleet(data: object, source: str = "<fleet>") -> Fleet:
    """Validate an already-parsed mapping as a fleet."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    try:
        return Fleet.model_validate(data)
    except ValidationError as err:
        raise InputError(format_validation_error(source, err)) from None


def load_fleet(path: str | Path) -> Fleet:
    """Read and validate a fleet YAML file; any problem raises :class:`InputError` in one line."""
    path = Path(path)
    text = read_text(path, "fleet file")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise InputError(f"{path}: {where}YAML syntax error: {problem}") from None
    return parse_fleet(data, str(path))
