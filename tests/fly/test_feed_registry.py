"""The feed registry: a new kind is one module registering a FeedKind; config, --feed and help pick it up.

This test is the "add a feed kind" walk done for real: it defines a kind here (as a new
``gcs/feed/<kind>.py`` would), registers it, and drives ``gcs fly --dry-run`` with it through
the fleet file and through ``--feed``, with no other file edited.
"""

from __future__ import annotations

import json
import math
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.cli import main
from gcs.feed import KINDS, FixFeed, open_feed
from gcs.feed.registry import FeedKind, FeedRequest, register

ROOT = Path(__file__).resolve().parents[2]


class GridFeed(FixFeed):
    """Four UEs standing on a square around a point given as ``grid:LAT,LON``, one fix each per second."""

    name = "grid"

    def __init__(self, lat: float, lon: float, duration_s: float) -> None:
        super().__init__()
        self.lat, self.lon, self.duration_s = lat, lon, duration_s

    async def _raw(self) -> AsyncIterator[Any]:
        for k in range(int(self.duration_s) + 1):
            for i, (dy, dx) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
                yield {"ue_id": f"g{i}", "t": 1e9 + k, "lat": self.lat + 5e-4 * dy, "lon": self.lon + 5e-4 * dx}
            yield {"ue_id": "junk", "t": "soon", "lat": 0, "lon": 0}  # counted once, by the base class


def _open(req: FeedRequest) -> GridFeed:
    lat, lon = (float(x) for x in req.require_arg("LAT,LON").split(","))
    return GridFeed(lat, lon, req.duration_s)


@pytest.fixture(autouse=True)
def grid_kind():
    register(FeedKind("grid", "grid:LAT,LON", "four UEs on a square", _open, needs_arg=True))
    yield
    KINDS.pop("grid")


def _fleet(tmp_path: Path, **feed: Any) -> tuple[Path, dict[str, Any]]:
    d = yaml.safe_load((ROOT / "fleet_configs" / "sim-3.yaml").read_text())
    d["feed"] = feed
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(d))
    return p, d


def test_new_kind_from_the_fleet_file_and_from_the_command_line(tmp_path, capsys):
    home = None
    fleet_path, d = _fleet(tmp_path, kind="synthetic")
    home = d["vehicles"][0]["home"]
    spec = f"grid:{home['lat']},{home['lon']}"
    assert main(["fly", "--fleet", str(fleet_path), "--dry-run", "--json", "--periods", "1", "--feed", spec]) == 0
    recs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert recs and all(r["n_ues"] == 4 for r in recs)

    fleet_path, _ = _fleet(tmp_path, kind="grid", path=f"{home['lat']},{home['lon']}")
    log = tmp_path / "grid.jsonl"
    assert main(["fly", "--fleet", str(fleet_path), "--dry-run", "--periods", "1", "--log", str(log)]) == 0
    end = [json.loads(x) for x in log.read_text().splitlines() if '"fixes"' in x and '"final"' in x][-1]
    assert end["dropped"] == {"not_number": end["received"] - end["accepted"]} and end["accepted"] > 0


def test_new_kind_needs_its_argument_and_help_lists_it(tmp_path, capsys):
    fleet_path, _ = _fleet(tmp_path, kind="grid")
    assert main(["fly", "--fleet", str(fleet_path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{fleet_path}: feed.path: kind grid needs LAT,LON" in err
    with pytest.raises(SystemExit):
        main(["fly", "--help"])
    assert "grid:LAT,LON" in capsys.readouterr().out


def test_unknown_kind_lists_the_registered_ones(tmp_path, capsys):
    fleet_path, _ = _fleet(tmp_path, kind="synthetic")
    assert main(["fly", "--fleet", str(fleet_path), "--dry-run", "--feed", "carrier-pigeon:x"]) == 2
    err = capsys.readouterr().err
    for k in ("csv:PATH", "geolife:DIR", "synthetic", "udp[:HOST:PORT]", "grid:LAT,LON"):
        assert k in err
    fleet_path, _ = _fleet(tmp_path, kind="pigeon")
    assert main(["fly", "--fleet", str(fleet_path), "--dry-run"]) == 2
    assert f"{fleet_path}: feed.kind: unknown kind 'pigeon'" in capsys.readouterr().err


def test_replay_counts_once_through_the_base_class(tmp_path):
    # reverse time order: sorted, not dropped; every fix counted once when delivered
    p = tmp_path / "rev.csv"
    rows = [f"u{i % 3},{1000 - k},39.9,116.3" for k, i in enumerate(range(30))]
    p.write_text("ue_id,t,lat,lon\n" + "\n".join(rows) + "\nu0,bad,1,1\n")
    import asyncio

    from gcs.config import load_fleet

    fleet = load_fleet(ROOT / "fleet_configs" / "sim-3.yaml")
    feed = open_feed(fleet, 60.0, kind="csv", arg=str(p), speedup=math.inf)

    async def drain() -> list[Any]:
        return [f async for f in feed]

    got = asyncio.run(drain())
    assert len(got) == 30 and [f.t for f in got] == sorted(f.t for f in got)
    assert feed.counter.as_dict() == {"received": 31, "accepted": 30, "dropped": {"not_number": 1}}
    assert feed.describe()["reordered"] == 27  # each UE's 10 rows run backwards: 9 out of order each
