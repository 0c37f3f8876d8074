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
import re
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError
from .fence import Fence, polygon_problem
from .textio import MAX_CONFIG_BYTES, read_text

# Numbers are strict: a quoted "12" or a typo like 3_9.98 is an error, not a number pydantic guessed.
# Every bound below is one a field run stays far inside; outside it a value "validates" but cannot run
# (a 1e308 s period, a 1 us sampling interval that allocates hundreds of GiB, a 2**70 seed).
_DECIMAL = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _number_text(v: object) -> object:
    """Accept a plain decimal written as text (PyYAML 1.1 reads ``2.0e9`` as a string); refuse ``3_9.98``."""
    if isinstance(v, str):
        if not _DECIMAL.fullmatch(v.strip()):
            raise ValueError(f"not a number: {v!r}")
        return float(v)
    return v


_N = BeforeValidator(_number_text)


Lat = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=-90.0, le=90.0)]
Lon = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=-180.0, le=180.0)]
Positive = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1e9)]
NonNegative = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1e9)]
Percent = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.0, le=100.0)]
Seed = Annotated[int, Field(strict=True, ge=0, le=2**32 - 1)]  # numpy/scikit-learn seeds are 32-bit
Seconds = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=86_400.0)]  # at most a day
Interval = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.05, le=3600.0)]  # a sampling step
Timeout = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=3600.0)]
Speed = Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=100.0)]  # m/s
MAX_SAMPLES = 10_000  # samples in one window (tau / lambda) or one history / horizon (history_s / step_s)
MAX_FENCE_VERTICES = 10_000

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
    alt_amsl_m: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=-500.0, le=9000.0)] = 0.0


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
    battery_wh: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=100_000.0)] = 150.0
    cruise_speed_m_s: Speed = 10.0
    max_speed_m_s: Speed = 15.0
    climb_rate_m_s: Speed = 3.0
    descent_rate_m_s: Speed = 1.5


class Vehicle(_Strict):
    """One UAV-BS: its name, MAVLink system id, MAVSDK connection URL and home."""

    id: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")]
    system_id: Annotated[int, Field(strict=True, ge=1, le=254)]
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


Ring = Annotated[list[tuple[Lat, Lon]], Field(max_length=MAX_FENCE_VERTICES)]


class Geofence(_Strict):
    """Inclusion polygon and exclusion zones as closed (lat, lon) rings, plus limits."""

    inclusion: Ring
    exclusions: list[Ring] = []
    margin_m: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1000.0)] = 5.0
    max_alt_m: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=10_000.0)] = 120.0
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
    carrier_hz: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=1e8, le=1e11)] = 2.0e9
    max_path_loss_db: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=250.0)] = 100.0
    coverage_radius_m: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=100_000.0)] | None = None
    bandwidth_hz: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1e11)] = 20.0e6
    min_rate_hz: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1e11)] = 0.2e6
    seed: Seed = 0

    @model_validator(mode="after")
    def _serves_someone(self) -> Placement:
        if self.capacity_users < 1:
            raise ValueError(
                f"capacity: bandwidth_hz / min_rate_hz = {self.bandwidth_hz:g} / {self.min_rate_hz:g} "
                "serves 0 users per UAV-BS; need bandwidth_hz >= min_rate_hz"
            )
        return self

    @property
    def capacity_users(self) -> int:
        return int(math.floor(self.bandwidth_hz / self.min_rate_hz + 1e-9))


class Prediction(_Strict):
    """Which predictor the controller uses: a model file, or a named baseline."""

    model: str = "cv"  # "esn:PATH.npz", "cv", "last", ...
    history_s: Seconds = 900.0  # paper: 15 min of history ...
    horizon_s: Seconds = 300.0  # ... -> the next 5 min
    step_s: Interval = 3.0  # at 3 s steps
    # whole_period: place for each UE's predicted trajectory over the period (samples_per_period points);
    # midpoint: the paper's one predicted point per UE at T/2 (for the reproduction)
    planner: Literal["whole_period", "midpoint"] = "whole_period"
    samples_per_period: Annotated[int, Field(ge=1, le=100)] = 10
    # guard: score each predictor's own past forecasts online and shrink them toward the current positions
    # (down to reactive) where they do not beat "last position"; false plans on the raw forecast
    guard: bool = True
    # blend: other predictors (specs like model's) streamed alongside; the guard then fits, per UE and lead,
    # the non-negative blend of all the forecasts (weights summing to at most 1) that matched what happened
    blend: list[str] = Field(default_factory=list, max_length=4)
    # clip_to_seen: no forecast leaves the box the crowd's fixes filled over the last history_s (a UE outside
    # it is only kept from going farther out): people stop before the edge of where anyone has been
    clip_to_seen: bool = True
    max_ue_speed_m_s: Positive = 60.0  # no forecast moves a UE faster than this (long-lead extrapolation bound)

    @model_validator(mode="after")
    def _steps_bounded(self) -> Prediction:
        if self.blend and not self.guard:
            raise ValueError("blend: needs guard: true (the guard is what weighs the blended predictors)")
        for name in ("history_s", "horizon_s"):
            n = getattr(self, name) / self.step_s
            if n > MAX_SAMPLES:
                raise ValueError(f"{name}: {n:.0f} steps of step_s {self.step_s:g} s; at most {MAX_SAMPLES}")
        return self


class Feed(_Strict):
    """Where UE fixes come from."""

    # A kind registered in gcs.feed.registry (synthetic, csv, geolife, udp, ...); checked when the feed is
    # opened, since the fleet file is pure data and knows no feed code.
    kind: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_-]{0,31}$")] = "synthetic"
    path: str | None = None  # csv file or GeoLife Data/ directory
    bind: str = "127.0.0.1:47800"  # udp: address to listen on
    speedup: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1e6)] = 1.0  # time compression
    ues: Annotated[int, Field(strict=True, ge=1, le=100_000)] = 60  # synthetic crowd size
    seed: Seed = 0
    # A live feed's ``t`` is Unix time: a fix further than this from the wall clock is dropped (``clock_skew``),
    # so one bad datagram can neither jump decision time ahead nor anchor it in 1970.
    max_clock_skew_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 10.0
    # At most this many UEs live at once (a fix within tau); a new id beyond it is dropped (``too_many_ues``).
    max_ues: Annotated[int, Field(ge=1, le=1_000_000)] = 10_000
    # A UDP datagram longer than this is dropped unparsed (``oversized``).
    max_datagram_bytes: Annotated[int, Field(ge=64, le=65507)] = 8192
    # geolife: every trip starts together; True also moves each trip (rigidly) to start in the fleet's area
    recentre: bool = True
    # udp: a file of `PRODUCER KEY` lines (KEY: 32+ hex digits); when set, only datagrams signed by one of
    # those producers (HMAC-SHA256, a counter that only goes up) are read (docs/ops.md)
    key_file: str | None = None
    # udp: only datagrams from these addresses or networks (e.g. [10.1.0.0/24, 127.0.0.1]); empty: any
    allow_from: list[str] = []
    # udp: a UE's fix more than this many seconds further ahead of the receive clock than its previous one was
    # is `implausible` (a fix stamped in the future would drop its next true fixes as `time_backwards`)
    max_ahead_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 2.0
    # mqtt, nats: the broker is feed.path (or --feed KIND:URL): mqtt[s]://[USER@]HOST[:PORT]/TOPIC/FILTER or
    # nats://[USER@]HOST[:PORT]/SUBJECT (tls:// for TLS); every message is JSON fixes as in one UDP datagram,
    # and max_datagram_bytes, max_clock_skew_s, max_ahead_s and max_ues hold for it (docs/inputs.md)
    # mqtt: the subscription's QoS. 0: a lost fix is superseded within lambda anyway; 1 or 2 make the broker
    # resend what the link lost while connected (a fix sent twice is dropped as `duplicate_time`)
    qos: Annotated[int, Field(strict=True, ge=0, le=2)] = 0
    # mqtt, nats: TLS. The CA bundle the broker's certificate is checked against (default: the system's), and
    # a client certificate with its key for brokers that ask for one. Setting any of them turns TLS on.
    tls_ca_file: str | None = None
    tls_cert_file: str | None = None
    tls_key_file: str | None = None
    # mqtt, nats: the login. The password comes from a file (its first line; keep it mode 600) or from an
    # environment variable, never from this file: fleet files get copied, diffed and logged.
    username: Annotated[str, Field(min_length=1, max_length=256, pattern=r"^[^\x00-\x1f:@/]+$")] | None = None
    password_file: str | None = None
    password_env: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")] | None = None
    # mqtt: the client id (default gcs-<fleet name>-<random>: two clients with one id evict each other)
    client_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.:-]{1,128}$")] | None = None
    # nats: the durable JetStream consumer (default gcs-<fleet name>): a restarted service resumes where this
    # name left off; one service per name (two would share its messages)
    durable: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] | None = None
    # nats: the stream (default: the stream whose subjects hold the URL's subject)
    stream: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] | None = None
    # mqtt, nats: the longest wait for one connect or broker request, and the cap of the reconnect backoff
    broker_timeout_s: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.1, le=300.0)] = 10.0
    reconnect_max_s: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=0.1, le=3600.0)] = 30.0

    @field_validator("allow_from")
    @classmethod
    def _networks(cls, v: list[str]) -> list[str]:
        import ipaddress

        for i, net in enumerate(v):
            try:
                ipaddress.ip_network(net, strict=False)
            except ValueError:
                raise ValueError(
                    f"allow_from[{i}]: {net!r} is not an IP address or network (e.g. 10.1.0.0/24)"
                ) from None
        return v

    @model_validator(mode="after")
    def _broker_login(self) -> Feed:
        if self.password_file is not None and self.password_env is not None:
            raise ValueError("password_file and password_env: give one of them")
        if self.tls_key_file is not None and self.tls_cert_file is None:
            raise ValueError("tls_key_file: needs tls_cert_file (the client certificate it belongs to)")
        return self


class Timeouts(_Strict):
    """Per-call limits: no vehicle call waits longer than these."""

    connect_s: Timeout = 30.0
    command_s: Timeout = 5.0
    takeoff_s: Timeout = 60.0
    arrival_s: Timeout = 300.0
    link_lost_s: Timeout = 3.0


class Fleet(_Strict):
    """A whole fleet file."""

    # The name goes into the default log file name (flight-<name>.jsonl): no path separators.
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")] = "fleet"
    altitude_m: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, gt=2.0, le=10_000.0)]  # above home
    period_s: Annotated[float, _N, Field(strict=True, allow_inf_nan=False, ge=1.0, le=86_400.0)]  # T
    sample_interval_s: Interval  # lambda
    sample_window_s: Seconds  # tau
    vehicles: Annotated[list[Vehicle], Field(min_length=1)]
    airframes: dict[str, Airframe] = {"default": Airframe()}
    geofence: Geofence
    battery: Battery = Battery()
    placement: Placement = Placement()
    prediction: Prediction = Prediction()
    feed: Feed = Field(default_factory=Feed)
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
        if self.sample_window_s / self.sample_interval_s > MAX_SAMPLES:
            raise ValueError(
                f"sample_window_s: {self.sample_window_s:g} s every {self.sample_interval_s:g} s is "
                f"{self.sample_window_s / self.sample_interval_s:.0f} samples per UE; at most {MAX_SAMPLES}"
            )
        if self.altitude_m > self.geofence.max_alt_m:
            raise ValueError(f"altitude_m {self.altitude_m} is above geofence.max_alt_m {self.geofence.max_alt_m}")
        fence = self.geofence.fence()
        if fence.allowed_area_m2() <= 0.0:
            raise ValueError(
                f"geofence.margin_m: {self.geofence.margin_m:g} m leaves no room inside the inclusion polygon"
            )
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


def _loc(loc: tuple[int | str, ...]) -> str:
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


MAX_YAML_DEPTH = 50  # a fleet file nests 4 deep; 20 000 deep would overflow the parser's recursion

_NO_UNDERSCORE = {
    # YAML 1.1 (PyYAML) reads 3_9.98 as 39.98 and 1_000 as 1000: a typo must not become a number.
    "tag:yaml.org,2002:int": re.compile(
        r"""^(?:[-+]?0b[01]+|[-+]?0[0-7]+|[-+]?(?:0|[1-9][0-9]*)|[-+]?0x[0-9a-fA-F]+)$""", re.X
    ),
    "tag:yaml.org,2002:float": re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9]*)?\.[0-9]*(?:[eE][-+]?[0-9]+)?|[-+]?[0-9][0-9]*(?:[eE][-+]?[0-9]+)
        |\.[0-9]+(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
}


class StrictYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses duplicate keys, deep nesting, aliases and numbers with underscores."""

    yaml_implicit_resolvers = {
        ch: [(tag, _NO_UNDERSCORE.get(tag, rx)) for tag, rx in resolvers]
        for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "anchors and aliases (*name) are not supported in a fleet file", event.start_mark
            )
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise yaml.composer.ComposerError(
                None,
                None,
                f"nested more than {MAX_YAML_DEPTH} levels deep",
                self.peek_event().start_mark,
            )
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[object, object]:
        seen: dict[object, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (also line {seen[key] + 1})", key_node.start_mark
                )
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


def load_yaml(text: str) -> object:
    """Parse YAML with :class:`StrictYamlLoader`; errors are :class:`yaml.YAMLError` with a mark."""
    loader = StrictYamlLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load_fleet(path: str | Path) -> Fleet:
    """Read and validate a fleet YAML file; any problem raises :class:`InputError` in one line."""
    path = Path(path)
    text = read_text(path, "fleet file", MAX_CONFIG_BYTES)
    try:
        data = load_yaml(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise InputError(f"{path}: {where}YAML syntax error: {problem}") from None
    return parse_fleet(data, str(path))
