"""The flight-log schema: one pydantic model per record type, versioned by ``start.log_version``.

The writer (:class:`gcs.fly.log.FlightLog`) checks every record against its
model before it is written; the reader (:func:`gcs.fly.log.read_log`, used by
``gcs report``, ``gcs view`` and the tests) checks every record it reads, so a
log that is structurally wrong (a ``plan`` without ``period``, a ``ues``
record with a row short, ``ue_ids`` a string, NaN where a time belongs) is one
line naming the file, the line and the field, not a traceback in the report.

Models list the fields readers rely on; other fields are allowed (``extra``),
so a writer may *add* a field without a version bump. Renaming or removing a
field, or changing its meaning, bumps :data:`LOG_VERSION` and adds an upgrade
step to :func:`upgrade`.

Versions:

* 1 -- no ``log_version`` in ``start`` (logs written before the schema). The
  records are the same as version 2: read as is.
* 2 -- ``start.log_version`` written; every record validated on write.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

LOG_VERSION = 2
OLDEST_VERSION = 1

Num = Annotated[float, Field(strict=True, allow_inf_nan=False)]
OptNum = Num | None  # the writer turns NaN/inf into null
Int = Annotated[int, Field(strict=True)]
Str = Annotated[str, Field(strict=True)]


class Record(BaseModel):
    """Fields of every record: its ``type`` and the wall clock; most also carry ``period`` and ``feed_t``."""

    model_config = ConfigDict(extra="allow", strict=True)

    type: str
    wall_t: OptNum = None
    period: Int | None = None
    feed_t: OptNum = None


class Start(Record):
    type: Literal["start"]
    log_version: Int = OLDEST_VERSION
    mode: Literal["live", "dry-run"]
    fleet: dict[str, Any]  # validated as a fleet file by the report (gcs.config.parse_fleet)
    predictor: Str | None = None
    cost: Str | None = None
    feed: dict[str, Any] = {}
    lead_s: OptNum = None
    periods: Int | None = None


class Preflight(Record):
    type: Literal["preflight"]
    mode: Str
    vehicles: dict[str, dict[str, Any]]


class Ues(Record):
    """Actual UE positions sampled since the previous ``ues`` record: ``lat[i][k]`` of ``ue_ids[i]`` at ``t_s[k]``."""

    type: Literal["ues"]
    period: Int
    t_s: list[Num]
    ue_ids: list[Str]
    lat: list[list[OptNum]]
    lon: list[list[OptNum]]

    @model_validator(mode="after")
    def _shape(self) -> Ues:
        n, k = len(self.ue_ids), len(self.t_s)
        for name in ("lat", "lon"):
            rows = getattr(self, name)
            if len(rows) != n:
                raise ValueError(f"{name}: {len(rows)} rows for {n} ue_ids")
            bad = next((i for i, r in enumerate(rows) if len(r) != k), None)
            if bad is not None:
                raise ValueError(f"{name}[{bad}]: {len(rows[bad])} samples for {k} t_s")
        if len(set(self.ue_ids)) != n:
            raise ValueError("ue_ids: an id is listed twice")
        return self


class Fixes(Record):
    type: Literal["fixes"]
    received: Int
    accepted: Int
    dropped: dict[str, Int]
    final: bool = False


class Prediction(Record):
    type: Literal["prediction"]
    period: Int
    model: Str | None = None
    ue_ids: list[Str]
    predicted: list[Any]  # per UE: [lat, lon], or [[lat, lon], ...] over the period (whole-period planner)

    @model_validator(mode="after")
    def _one_per_ue(self) -> Prediction:
        if len(self.predicted) != len(self.ue_ids):
            raise ValueError(f"predicted: {len(self.predicted)} rows for {len(self.ue_ids)} ue_ids")
        return self


class Plan(Record):
    type: Literal["plan"]
    period: Int
    feed_t: Num
    available: list[Str]
    targets: list[dict[str, Any]]
    pairs: list[dict[str, Any]]
    coverage_ratio: OptNum = None
    uav_positions: dict[str, list[OptNum]] = {}
    skipped: Str | None = None


class Command(Record):
    type: Literal["command"]
    uav: Str
    cmd: Str
    ok: bool
    result: Str
    lat: OptNum = None
    lon: OptNum = None
    distance_m: OptNum = None
    energy_j: OptNum = None


class Arrival(Record):
    type: Literal["arrival"]
    uav: Str
    arrived: bool
    after_s: OptNum = None
    miss_m: OptNum = None


class Safety(Record):
    type: Literal["safety"]
    kind: Str
    uav: Str | None = None
    detail: Str | None = None


class VehicleState(BaseModel):
    """One vehicle in a ``state`` or ``exit`` record (telemetry snapshot; more fields are allowed)."""

    model_config = ConfigDict(extra="allow", strict=True)

    lat: OptNum = None
    lon: OptNum = None
    in_air: bool | None = None
    battery_pct: OptNum = None
    role: Str | None = None


class State(Record):
    type: Literal["state"]
    vehicles: dict[str, VehicleState] = {}


class Exit(Record):
    type: Literal["exit"]
    action: Str
    results: dict[str, Any]
    vehicles: dict[str, VehicleState] = {}


class Skip(Record):
    """Decision times the feed clock had already passed: planned once at the latest, the others skipped."""

    type: Literal["skip"]
    period: Int
    from_period: Int
    periods_skipped: Int
    detail: Str | None = None


class End(Record):
    type: Literal["end"]
    reason: Str
    periods: Int | None = None
    tick_latency_s: list[Num] = []
    plan_time_s: list[Num] = []


MODELS: dict[str, type[Record]] = {
    m.model_fields["type"].annotation.__args__[0]: m  # type: ignore[union-attr]
    for m in (Start, Preflight, Ues, Fixes, Prediction, Plan, Command, Arrival, Safety, State, Exit, Skip, End)
}


class SchemaError(ValueError):
    """A record that does not match its type's model; ``field`` is the dotted path, ``problem`` what is wrong."""

    def __init__(self, type_: str, field: str, problem: str) -> None:
        super().__init__(f"{type_}{'.' + field if field else ''}: {problem}")
        self.type, self.field, self.problem = type_, field, problem


def _where(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def check(rec: dict[str, Any]) -> Record | None:
    """The typed form of one record (``None`` for a type this version does not know), or :class:`SchemaError`."""
    type_ = rec.get("type")
    model = MODELS.get(type_) if isinstance(type_, str) else None
    if model is None:
        return None
    try:
        return model.model_validate(rec)
    except ValidationError as err:
        e = err.errors()[0]
        msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
        if e.get("type") == "missing":
            msg = "required field missing"
        where = _where(tuple(e.get("loc", ())))
        if not where and ": " in msg:  # a cross-field check names its field first ("lat[0]: 2 samples for 3 t_s")
            where, msg = msg.split(": ", 1)
        raise SchemaError(str(type_), where, msg) from None


def version_problem(start: dict[str, Any]) -> str | None:
    """Why this gcs cannot read a log with this ``start`` record, or ``None``."""
    v = start.get("log_version", OLDEST_VERSION)
    if isinstance(v, bool) or not isinstance(v, int):
        return f"start.log_version: expected an integer, got {v!r}"
    if v > LOG_VERSION:
        return f"start.log_version: {v} is newer than this gcs reads ({LOG_VERSION}); upgrade gcs to read it"
    if v < OLDEST_VERSION:
        return f"start.log_version: {v} is older than any gcs wrote (oldest {OLDEST_VERSION})"
    return None


def upgrade(records: list[dict[str, Any]], version: int) -> list[dict[str, Any]]:
    """Records of a ``version`` log in the current version's shape (1 -> 2: the same records)."""
    return records
