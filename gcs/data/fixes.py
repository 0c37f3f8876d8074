"""One UE position fix and its validation: the rules and drop-reason names every reader of fixes shares.

Pure (no I/O): the live feeds (:mod:`gcs.feed`), the replay and the
``ue_id,t,lat,lon`` CSV reader (:mod:`gcs.data.trajcsv`) all turn a raw record
into a :class:`Fix` through :func:`parse_fix`, so a bad row is counted under
the same reason whichever way it came in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Fix:
    """One UE position report: ``ue_id`` was at (``lat``, ``lon``) degrees at feed time ``t`` seconds."""

    ue_id: str
    t: float
    lat: float
    lon: float


class BadFix(ValueError):
    """A fix that cannot be used; ``reason`` is the short counter key (e.g. ``"lat_range"``)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


_ID_KEYS = ("ue_id", "id", "ue")


def parse_fix(obj: Any) -> Fix:
    """Validate a mapping ``{ue_id, t, lat, lon}`` (``id``/``ue`` accepted for ``ue_id``) into a :class:`Fix`.

    Raises :class:`BadFix` with a counter reason: ``not_object``, ``missing_field``,
    ``bad_id``, ``not_number``, ``non_finite``, ``lat_range``, ``lon_range``.
    """
    if not isinstance(obj, Mapping):
        raise BadFix("not_object", type(obj).__name__)
    ue = next((obj[k] for k in _ID_KEYS if k in obj), None)
    if ue is None or not all(k in obj for k in ("t", "lat", "lon")):
        raise BadFix("missing_field", ",".join(sorted(map(str, obj.keys()))))
    if isinstance(ue, bool) or not isinstance(ue, (str, int)):
        raise BadFix("bad_id", repr(ue)[:40])
    if isinstance(ue, int) and ue.bit_length() > 212:  # > 64 digits; str() of a huge int is itself an error
        raise BadFix("bad_id", f"an integer of {ue.bit_length()} bits")
    ue = str(ue).strip()
    if not ue or len(ue) > 64:
        raise BadFix("bad_id", repr(ue))
    vals = []
    for k in ("t", "lat", "lon"):
        v = obj[k]
        if isinstance(v, bool):
            raise BadFix("not_number", f"{k}={v!r}")
        try:
            vals.append(float(v))
        except OverflowError:  # an integer too large for a float: as good as infinite
            raise BadFix("non_finite", f"{k}: too large for a float") from None
        except (TypeError, ValueError):
            raise BadFix("not_number", f"{k}={str(v)[:40]!r}") from None
    t, lat, lon = vals
    if not all(math.isfinite(v) for v in vals):
        raise BadFix("non_finite", f"t={t}, lat={lat}, lon={lon}")
    if not -90.0 <= lat <= 90.0:
        raise BadFix("lat_range", str(lat))
    if not -180.0 <= lon <= 180.0:
        raise BadFix("lon_range", str(lon))
    return Fix(ue, t, lat, lon)
