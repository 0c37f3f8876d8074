"""Fuzz every file-taking command with malformed files (issue 13's bad-input lists, plus random ones).

Each malformed input must end in exit code 2 with exactly one line on stderr that names the file
(and, where the file has fields, the line or field), no traceback, within 10 s, and must leave the
output files that already existed byte for byte as they were. Commands run in-process through
``gcs.cli.main`` for speed; a few run as real subprocesses to prove no traceback reaches stderr.
Random cases come from hypothesis with derandomised (fixed) seeds, so CI sees the same cases.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.cli import main

ROOT = Path(__file__).resolve().parents[1]
SIM3 = ROOT / "fleet_configs" / "sim-3.yaml"
FLEET = yaml.safe_load(SIM3.read_text())
HOME = FLEET["vehicles"][0]["home"]
DEADLINE_S = 10.0
TALLY: dict[str, list[int]] = {}  # kind of input -> [thrown, passed], printed at the end of the module


# ----------------------------------------------------------------------------- good inputs
def _ues_csv() -> str:
    rows = [f"u{i},{HOME['lat'] + 1e-4 * i:.7f},{HOME['lon'] - 1e-4 * i:.7f}" for i in range(12)]
    return "id,lat,lon\n" + "\n".join(rows) + "\n"


def _traj_csv(n_ue: int = 3, n_t: int = 60, reverse: bool = False) -> str:
    ks = range(n_t - 1, -1, -1) if reverse else range(n_t)
    rows = [
        f"u{i},{1.7e9 + 3 * k:.3f},{HOME['lat'] + 2e-5 * k:.7f},{HOME['lon'] + 1e-4 * i:.7f}"
        for k in ks
        for i in range(n_ue)
    ]
    return "ue_id,t,lat,lon\n" + "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Good inputs, a good flight log, and output files that already exist (must never be damaged)."""
    d = tmp_path_factory.mktemp("fuzz")
    files = {
        "fleet": d / "good-fleet.yaml",
        "ues": d / "good-ues.csv",
        "traj": d / "good-traj.csv",
        "log": d / "good-log.jsonl",
        "out_log": d / "existing-log.jsonl",
        "out_png": d / "existing.png",
        "out_npz": d / "existing.npz",
        "dir": d,
    }
    files["fleet"].write_text(SIM3.read_text())
    files["ues"].write_text(_ues_csv())
    files["traj"].write_text(_traj_csv())
    assert main(["fly", "--fleet", str(SIM3), "--dry-run", "--periods", "1", "--log", str(files["log"])]) == 0
    files["out_log"].write_text('{"type":"keep","note":"an earlier run"}\n')
    files["out_png"].write_bytes(b"\x89PNG an earlier plot")
    files["out_npz"].write_bytes(b"PK an earlier model")
    return files


def _outputs(ws: dict[str, Path]) -> dict[str, bytes]:
    return {k: ws[k].read_bytes() for k in ("out_log", "out_png", "out_npz")}


def expect_refused(
    capsys: pytest.CaptureFixture[str], ws: dict[str, Path], kind: str, argv: list[str], bad: Path, needle: str = ""
) -> None:
    """``gcs ARGV`` exits 2 with one ``error: BAD...`` line, no traceback, within the deadline, outputs intact."""
    before = _outputs(ws)
    capsys.readouterr()
    t0 = time.monotonic()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: not what the fuzz is about, but must still be 2
        code = int(exc.code or 0)
    elapsed = time.monotonic() - t0
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    tally = TALLY.setdefault(kind, [0, 0])
    tally[0] += 1
    assert code == 2, f"{kind}: {argv}: exit {code}; stderr {err!r}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"{kind}: {argv}: stderr {err!r}"
    assert "Traceback" not in err
    assert bad.name in lines[0], f"{kind}: the error does not name {bad.name}: {lines[0]}"
    assert needle in lines[0], f"{kind}: expected {needle!r} in {lines[0]}"
    assert elapsed < DEADLINE_S, f"{kind}: {argv} took {elapsed:.1f} s"
    assert _outputs(ws) == before, f"{kind}: {argv} changed an existing output file"
    tally[1] += 1


# ----------------------------------------------------------------------------- the commands
def csv_commands(ws: dict[str, Path], bad: Path) -> list[list[str]]:
    """Every command that reads an ``id,lat,lon`` file, with ``bad`` in its place."""
    return [
        ["assign", str(bad), str(ws["ues"])],
        ["assign", str(ws["ues"]), str(bad)],
        ["plan", "--fleet", str(ws["fleet"]), "--ues", str(bad), "--plot", str(ws["out_png"])],
    ]


def traj_commands(ws: dict[str, Path], bad: Path) -> list[list[str]]:
    """Every command that reads a ``ue_id,t,lat,lon`` file."""
    fleet, log = str(ws["fleet"]), str(ws["out_log"])
    return [
        ["fly", "--fleet", fleet, "--dry-run", "--periods", "1", "--feed", f"csv:{bad}", "--log", log],
        ["predict", "train", "--data", str(bad), "--model", "cv", "--out", str(ws["out_npz"])],
        ["predict", "eval", "--data", str(bad), "--model", "cv"],
    ]


def fleet_commands(ws: dict[str, Path], bad: Path) -> list[list[str]]:
    """Every command that reads a fleet file."""
    log = str(ws["out_log"])
    return [
        ["fly", "--fleet", str(bad), "--dry-run", "--periods", "1", "--log", log],
        ["fly", "--fleet", str(bad), "--periods", "1", "--log", log],
        ["plan", "--fleet", str(bad), "--ues", str(ws["ues"]), "--plot", str(ws["out_png"])],
        ["ops", "status", "--fleet", str(bad)],
        ["sim", "--fleet", str(bad)],
    ]


def log_commands(ws: dict[str, Path], bad: Path) -> list[list[str]]:
    return [["report", str(bad), "--plot", str(ws["out_png"])], ["report", str(bad), "--json"]]


# ----------------------------------------------------------------------------- malformed text files
LONG_FIELD = "x" * (140 * 1024)
TEXT_CASES: dict[str, Callable[[str], bytes]] = {
    "field over 128 KiB": lambda good: (good.splitlines()[0] + "\n" + f"{LONG_FIELD},1,2,3\n").encode(),
    "UTF-16": lambda good: good.encode("utf-16"),
    "UTF-16 without BOM": lambda good: good.encode("utf-16-le"),
    "Latin-1": lambda good: (good + "\u00e9t\u00e9,1,2,3\n").encode("latin-1"),
    "binary": lambda good: bytes(range(256)) * 64,
    "empty": lambda good: b"",
    "header only": lambda good: (good.splitlines()[0] + "\n").encode(),
    "wrong header": lambda good: ("name,x,y,z\n" + "\n".join(good.splitlines()[1:])).encode(),
    "every row bad": lambda good: (good.splitlines()[0] + "\n" + "a,north,south,east\n" * 50).encode(),
}


def _write(ws: dict[str, Path], name: str, data: bytes) -> Path:
    p = ws["dir"] / name
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("case", sorted(TEXT_CASES))
def test_malformed_csv(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], case: str) -> None:
    for which, commands in (("ues", csv_commands), ("traj", traj_commands)):
        bad = _write(ws, f"bad-{which}-{case.replace(' ', '_')}.csv", TEXT_CASES[case](ws[which].read_text()))
        for argv in commands(ws, bad):
            expect_refused(capsys, ws, f"csv: {case}", argv, bad)


@pytest.mark.parametrize("endless", ["/dev/zero", "/dev/urandom"])
def test_endless_files(
    capsys: pytest.CaptureFixture[str], ws: dict[str, Path], endless: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The caps are lowered for speed (the default 256 MiB takes ~0.5 s per read); the mechanism is the same:
    # bounded reads that stop at the cap. One real process below reads /dev/zero at the default fleet cap.
    monkeypatch.setattr("gcs.textio.MAX_CSV_BYTES", 8 << 20)
    monkeypatch.setattr("gcs.fly.log.MAX_LINE_BYTES", 8 << 20)
    bad = Path(endless)
    for argv in csv_commands(ws, bad) + traj_commands(ws, bad) + fleet_commands(ws, bad) + log_commands(ws, bad):
        expect_refused(capsys, ws, "endless file (/dev/zero, /dev/urandom)", argv, bad)


def test_fifo_without_writer(
    capsys: pytest.CaptureFixture[str], ws: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    # A FIFO nobody writes to made open() block forever (Ctrl-C could not interrupt it). The wait is
    # bounded (5 s by default; lowered here for speed), then the command refuses the file in one line.
    monkeypatch.setattr("gcs.textio.FIFO_WAIT_S", 0.2)
    bad = ws["dir"] / "no-writer.fifo"
    os.mkfifo(bad)
    for argv in csv_commands(ws, bad) + traj_commands(ws, bad) + fleet_commands(ws, bad) + log_commands(ws, bad):
        expect_refused(capsys, ws, "FIFO with no writer", argv, bad, "no writer")


def test_fifo_with_a_writer_is_read(tmp_path: Path) -> None:
    """A FIFO is a legitimate input when something writes to it: its whole text is read."""
    from gcs.textio import read_text

    fifo = tmp_path / "ues.fifo"
    os.mkfifo(fifo)
    text = _ues_csv()

    def write() -> None:
        with open(fifo, "w") as fh:  # blocks until the reader below has opened its end
            fh.write(text)

    writer = threading.Thread(target=write)
    writer.start()
    try:
        assert read_text(fifo, "file") == text
    finally:
        writer.join(timeout=10)


def test_missing_and_directory_inputs(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    for bad in (ws["dir"] / "no-such-file", ws["dir"]):
        for argv in csv_commands(ws, bad) + fleet_commands(ws, bad) + log_commands(ws, bad):
            expect_refused(capsys, ws, "missing file or a directory", argv, bad)


# ----------------------------------------------------------------------------- malformed fleet files
def _set(d: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(d)
    *parents, leaf = path.split(".")
    node: Any = d
    for k in parents:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    node[leaf] = value
    return d


FLEET_VALUES = {  # issue 13: values that validated but could not run
    "capacity 0": ({"placement.bandwidth_hz": 1.0, "placement.min_rate_hz": 2.0}, "capacity"),
    "placement.seed 2**70": ({"placement.seed": 2**70}, "placement.seed"),
    "feed.seed -1": ({"feed.seed": -1}, "feed.seed"),
    "period_s 1e308": ({"period_s": 1e308}, "period_s"),
    "sample_window_s 1e308": ({"sample_window_s": 1e308}, "sample_window_s"),
    "sample_interval_s 1e-6": ({"sample_interval_s": 1e-6}, "sample_interval_s"),
    "feed.ues 1e7": ({"feed.ues": 10_000_000}, "feed.ues"),
    "feed.ues 1e7 as float": ({"feed.ues": 1e7}, "feed.ues"),
    "margin_m 1e6": ({"geofence.margin_m": 1e6}, "margin_m"),
    "margin swallows the fence": (
        {
            "geofence.inclusion": [
                [HOME["lat"] + a, HOME["lon"] + b]
                for a, b in ((-2e-3, -2e-3), (-2e-3, 4e-3), (2e-3, 4e-3), (2e-3, -2e-3), (-2e-3, -2e-3))
            ],
            "geofence.margin_m": 400.0,
        },
        "margin_m",
    ),
    "name escapes the directory": ({"name": "x/../../../escape"}, "name"),
    "timeout 1e308": ({"timeouts.command_s": 1e308}, "timeouts.command_s"),
    "history of 1e6 steps": ({"prediction.history_s": 86_400.0, "prediction.step_s": 0.05}, "history_s"),
    "lat as text": ({"vehicles.0.home.lat": "north"}, "vehicles[0].home.lat"),
    "lat 3_9.98": ({"vehicles.0.home.lat": "3_9.98"}, "vehicles[0].home.lat"),
    "system_id true": ({"vehicles.0.system_id": True}, "vehicles[0].system_id"),
    "feed kind not a name": ({"feed.kind": "../x"}, "feed.kind"),
}


FEED_ONLY = {  # the feed section is checked when the feed opens: by gcs fly (plan, ops and sim use no feed)
    "unknown feed kind": ({"feed.kind": "pigeon"}, "feed.kind"),
    "csv feed without path": ({"feed.kind": "csv"}, "feed.path"),
    "csv feed path missing": ({"feed.kind": "csv", "feed.path": "/nonexistent/x.csv"}, "x.csv"),
    "synthetic crowd too big": ({"feed.ues": 100_000, "sample_interval_s": 0.05, "sample_window_s": 10.0}, "feed.ues"),
    # predictor specs, likewise checked when gcs fly loads the predictors
    "unknown model": ({"prediction.model": "bogus"}, "prediction.model: unknown predictor spec 'bogus'"),
    "unknown blend": ({"prediction.blend": ["cv", "oracle"]}, "prediction.blend[1]: unknown predictor spec"),
}


def _fleet_with(changes: dict[str, Any]) -> bytes:
    d = FLEET
    for path, value in changes.items():
        d = _set(d, path, value)
    return yaml.safe_dump(d).encode()


@pytest.mark.parametrize("case", sorted(FLEET_VALUES) + sorted(FEED_ONLY))
def test_fleet_values_that_cannot_run(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], case: str) -> None:
    feed_only = case in FEED_ONLY
    changes, field = FEED_ONLY[case] if feed_only else FLEET_VALUES[case]
    bad = _write(ws, f"bad-fleet-{case.replace(' ', '_').replace('/', '_')}.yaml", _fleet_with(changes))
    named = Path("x.csv") if case == "csv feed path missing" else bad
    for argv in fleet_commands(ws, bad)[: 2 if feed_only else None]:
        expect_refused(capsys, ws, f"fleet {'feed' if feed_only else 'value'}: {case}", argv, named, field)


YAML_CASES = {
    "nested 20 000 deep": ("a: " + "[" * 20_000 + "]" * 20_000 + "\n", "nested more than"),
    "duplicate key": (SIM3.read_text() + "\naltitude_m: 50\n", "duplicate key 'altitude_m'"),
    "duplicate nested key": (SIM3.read_text().replace("  margin_m:", "  max_alt_m: 100\n  margin_m:", 1), "duplicate"),
    "lat 3_9.98 in the YAML": (SIM3.read_text().replace("lat: 39.9845", "lat: 3_9.9845", 1), "lat"),
    "alias bomb": ("a: &a [1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a]\nc: [*b,*b,*b,*b,*b,*b,*b,*b]\n", "alias"),
    "YAML syntax": ("vehicles: [\n", "YAML syntax error"),
    "a list at the top": ("- 1\n- 2\n", "mapping"),
    "tab indentation": ("name: x\n\tvehicles: []\n", "line 2"),
}


@pytest.mark.parametrize("case", sorted(YAML_CASES))
def test_malformed_yaml(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], case: str) -> None:
    text, needle = YAML_CASES[case]
    bad = _write(ws, f"bad-yaml-{case.replace(' ', '_')}.yaml", text.encode())
    for argv in fleet_commands(ws, bad):
        expect_refused(capsys, ws, f"YAML: {case}", argv, bad, needle)


@pytest.mark.parametrize("case", ["UTF-16", "Latin-1", "binary", "empty"])
def test_fleet_file_encodings(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], case: str) -> None:
    good = SIM3.read_text().replace("name: sim-3", "name: sim-3  # d\u00e9j\u00e0 vu")
    bad = _write(ws, f"bad-fleet-enc-{case}.yaml", TEXT_CASES[case](good))
    for argv in fleet_commands(ws, bad):
        expect_refused(capsys, ws, f"fleet file: {case}", argv, bad)


# ----------------------------------------------------------------------------- malformed flight logs
def _records(ws: dict[str, Path]) -> list[dict[str, Any]]:
    return [json.loads(line) for line in ws["log"].read_text().splitlines()]


def _first(recs: list[dict[str, Any]], type_: str) -> dict[str, Any]:
    return next(r for r in recs if r["type"] == type_)


def _mutate(fn: Callable[[list[dict[str, Any]]], None]) -> Callable[[list[dict[str, Any]]], list[dict[str, Any]]]:
    def apply(recs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        recs = copy.deepcopy(recs)
        fn(recs)
        return recs

    return apply


LOG_CASES: dict[str, tuple[Callable[[list[dict[str, Any]]], list[dict[str, Any]]], str]] = {
    "plan without period": (_mutate(lambda rs: _first(rs, "plan").pop("period")), "plan.period"),
    "ues one lat short": (_mutate(lambda rs: _first(rs, "ues")["lat"][0].pop()), "ues.lat"),
    "ues one row short": (_mutate(lambda rs: _first(rs, "ues")["lat"].pop()), "ues.lat"),
    "ue_ids a string": (_mutate(lambda rs: _first(rs, "ues").update(ue_ids="u1,u2")), "ues.ue_ids"),
    "ue_ids missing": (_mutate(lambda rs: _first(rs, "ues").pop("ue_ids")), "ues.ue_ids"),
    "unknown UAV in available": (_mutate(lambda rs: _first(rs, "plan")["available"].append("ghost")), "ghost"),
    "lat 'north'": (_mutate(lambda rs: _first(rs, "ues")["lat"][0].__setitem__(0, "north")), "ues.lat[0][0]"),
    "state.vehicles a list": (
        _mutate(lambda rs: rs.insert(3, {"type": "state", "wall_t": 1.0, "vehicles": [1, 2]})),
        "state.vehicles",
    ),
    "fleet in start broken": (_mutate(lambda rs: rs[0]["fleet"].pop("vehicles")), "start.fleet"),
    "newer log version": (_mutate(lambda rs: rs[0].update(log_version=99)), "log_version"),
    "plan feed_t a string": (_mutate(lambda rs: _first(rs, "plan").update(feed_t="noon")), "plan.feed_t"),
    "command ok as text": (_mutate(lambda rs: _first(rs, "command").update(ok="yes")), "command.ok"),
    "no start record": (_mutate(lambda rs: rs.pop(0)), "start"),
}
RAW_LOG_LINES = {  # lines spliced in after the start record
    "feed_t NaN": ('{"type":"fixes","wall_t":1,"feed_t":NaN,"received":0,"accepted":0,"dropped":{}}', "feed_t"),
    "a line of 100 000 '['": ("[" * 100_000, "line 2"),
    "a 5000-digit integer": ('{"type":"fixes","wall_t":1,"received":' + "9" * 5000 + "}", "line 2"),
    "not JSON": ("this is not a flight log", "line 2"),
}


@pytest.mark.parametrize("case", sorted(LOG_CASES) + sorted(RAW_LOG_LINES))
def test_structurally_wrong_logs(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], case: str) -> None:
    recs = _records(ws)
    if case in LOG_CASES:
        fn, needle = LOG_CASES[case]
        lines = [json.dumps(r) for r in fn(recs)]
    else:
        raw, needle = RAW_LOG_LINES[case]
        lines = [json.dumps(r) for r in recs]
        lines.insert(1, raw)
    bad = _write(ws, f"bad-log-{case.replace(' ', '_').replace('/', '_')}.jsonl", ("\n".join(lines) + "\n").encode())
    for argv in log_commands(ws, bad):
        expect_refused(capsys, ws, f"log: {case}", argv, bad, needle)


def test_log_encodings(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    for case in ("UTF-16", "binary", "empty"):
        bad = _write(ws, f"bad-log-{case}.jsonl", TEXT_CASES[case](ws["log"].read_text()))
        for argv in log_commands(ws, bad):
            expect_refused(capsys, ws, f"log: {case}", argv, bad)


# ----------------------------------------------------------------------------- outputs
def test_bad_output_paths(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    missing = ws["dir"] / "no-such-dir" / "out"
    cases = [
        (["report", str(ws["log"]), "--plot", str(missing) + ".png"], missing.parent),
        (["report", str(ws["log"]), "--plot", str(ws["dir"])], ws["dir"]),  # would have written DIR.png
        (["report", str(ws["log"]), "--plot", str(ws["dir"] / "coverage.jpgg")], ws["dir"] / "coverage.jpgg"),
        (["plan", "--fleet", str(ws["fleet"]), "--ues", str(ws["ues"]), "--plot", str(missing) + ".png"], missing),
        (["fly", "--fleet", str(ws["fleet"]), "--dry-run", "--log", str(missing) + ".jsonl"], missing),
        (["fly", "--fleet", str(ws["fleet"]), "--dry-run", "--periods", "1", "--log", "/dev/full"], Path("/dev/full")),
        (["predict", "train", "--data", str(ws["traj"]), "--model", "cv", "--out", str(missing) + ".npz"], missing),
        (["predict", "train", "--data", str(ws["traj"]), "--model", "cv", "--out", str(ws["dir"] / "m")], Path("m")),
    ]
    for argv, bad in cases:
        expect_refused(capsys, ws, "output path: missing dir, a directory, wrong suffix, /dev/full", argv, bad)
    assert not (ws["dir"].parent / f"{ws['dir'].name}.png").exists()


def test_refused_run_keeps_the_existing_log(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    before = ws["out_log"].read_bytes()
    argv = ["fly", "--fleet", str(ws["fleet"]), "--dry-run", "--log", str(ws["out_log"]), "--predictor", "esn:none.npz"]
    expect_refused(capsys, ws, "refused run with an existing --log", argv, Path("none.npz"))
    assert ws["out_log"].read_bytes() == before


def test_assign_too_big(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    rows = "\n".join(
        f"p{i},{HOME['lat'] + 1e-6 * (i % 1000)},{HOME['lon'] + 1e-6 * (i // 1000)}" for i in range(20_000)
    )
    big = _write(ws, "big-20000.csv", f"id,lat,lon\n{rows}\n".encode())
    expect_refused(capsys, ws, "assign 20 000 x 20 000", ["assign", str(big), str(big)], big, "limit")


# ----------------------------------------------------------------------------- random files (hypothesis)
HOSTILE = st.one_of(
    st.sampled_from([1e308, -1e308, -1, 0, 2**70, 1e-9, "3_9.98", "north", "", None, True, [], {}, "1e7"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.text(max_size=20),
)
LEAVES = sorted(
    {
        "altitude_m",
        "period_s",
        "sample_interval_s",
        "sample_window_s",
        "name",
        "exit_action",
        "vehicles.0.home.lat",
        "vehicles.0.home.lon",
        "vehicles.0.system_id",
        "vehicles.1.connection",
        "geofence.margin_m",
        "geofence.max_alt_m",
        "battery.reserve_pct",
        "placement.bandwidth_hz",
        "placement.min_rate_hz",
        "placement.seed",
        "placement.carrier_hz",
        "prediction.history_s",
        "prediction.step_s",
        "feed.ues",
        "feed.seed",
        "feed.speedup",
        "timeouts.command_s",
    }
)


@settings(max_examples=30, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(leaf=st.sampled_from(LEAVES), value=HOSTILE)
def test_random_fleet_values(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], leaf: str, value: Any) -> None:
    """Any hostile value at any leaf: the plan runs (exit 0) or is refused by one line naming the field."""
    d = _set(FLEET, leaf, value)
    bad = _write(ws, "random-fleet.yaml", yaml.safe_dump(d).encode())
    argv = ["plan", "--fleet", str(bad), "--ues", str(ws["ues"]), "--json"]
    capsys.readouterr()
    code = main(argv)
    _, err = capsys.readouterr()
    tally = TALLY.setdefault("fleet: random hostile value at a random field (hypothesis)", [0, 0])
    tally[0] += 1
    assert code in (0, 2), err
    if code == 2:
        line = err.strip()
        assert "\n" not in line and line.startswith(f"error: {bad}: ") and "Traceback" not in err
        parent, name = ([p for p in leaf.split(".") if not p.isdigit()] * 2)[-2:]
        assert name in line or parent in line, line  # the field, or the section whose check it failed
    tally[1] += 1


@settings(max_examples=25, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=600) | st.text(max_size=300).map(str.encode))
def test_random_csv_bytes(capsys: pytest.CaptureFixture[str], ws: dict[str, Path], blob: bytes) -> None:
    """Random bytes after a valid header: rows are read, skipped and counted, or the file is refused in one line."""
    for header, argv_of in (("id,lat,lon\n", csv_commands), ("ue_id,t,lat,lon\n", traj_commands)):
        bad = _write(ws, "random.csv", header.encode() + blob)
        for argv in argv_of(ws, bad)[:1]:
            before = _outputs(ws)
            capsys.readouterr()
            code = main(argv)
            _, err = capsys.readouterr()
            tally = TALLY.setdefault("csv: random bytes after the header (hypothesis)", [0, 0])
            tally[0] += 1
            assert code in (0, 2) and "Traceback" not in err
            if code == 2:
                assert err.count("\n") == 1 and err.startswith("error: ") and bad.name in err, err
                assert _outputs(ws) == before
            tally[1] += 1


# ----------------------------------------------------------------------------- real processes
def test_no_traceback_reaches_stderr(ws: dict[str, Path]) -> None:
    deep = _write(ws, "sub-deep.yaml", ("a: " + "[" * 20_000 + "]" * 20_000 + "\n").encode())
    utf16 = _write(ws, "sub-utf16.csv", ws["traj"].read_text().encode("utf-16"))
    log = _write(ws, "sub-log.jsonl", ("[" * 100_000 + "\n").encode())
    cases = [
        (["fly", "--fleet", str(deep), "--dry-run"], deep),
        (["predict", "eval", "--data", str(utf16), "--model", "cv"], utf16),
        (["report", str(log)], log),
        (["plan", "--fleet", "/dev/zero", "--ues", str(ws["ues"])], Path("/dev/zero")),  # the default 8 MiB cap
    ]
    for argv, bad in cases:
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "gcs.cli", *argv], capture_output=True, text=True, timeout=30)
        tally = TALLY.setdefault("real subprocess (no traceback on stderr)", [0, 0])
        tally[0] += 1
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and bad.name in proc.stderr
        assert time.monotonic() - t0 < DEADLINE_S + 5  # + interpreter start-up
        tally[1] += 1


# ----------------------------------------------------------------------------- accepted, not silently wrong
def test_reverse_time_replay_is_sorted_and_counted(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    rev = _write(ws, "reverse.csv", _traj_csv(reverse=True).encode())
    log = ws["dir"] / "reverse.jsonl"
    assert main(["fly", "--fleet", str(ws["fleet"]), "--dry-run", "--feed", f"csv:{rev}", "--log", str(log)]) == 0
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    start, final = recs[0], [r for r in recs if r["type"] == "fixes" and r.get("final")][-1]
    assert start["feed"]["reordered"] == 3 * 59  # each of 3 UEs' 60 rows run backwards
    assert "time_backwards" not in final["dropped"]


def test_bom_on_both_csv_kinds(capsys: pytest.CaptureFixture[str], ws: dict[str, Path]) -> None:
    ues = _write(ws, "bom-ues.csv", b"\xef\xbb\xbf" + ws["ues"].read_bytes())
    traj = _write(ws, "bom-traj.csv", b"\xef\xbb\xbf" + ws["traj"].read_bytes())
    assert main(["assign", str(ues), str(ws["ues"]), "--json"]) == 0
    capsys.readouterr()
    assert main(["predict", "eval", "--data", str(traj), "--model", "cv", "--history", "10", "--horizon", "5"]) == 0
    assert "csv: 3 UEs, 180 fixes kept, 0 rows skipped" in capsys.readouterr().err
    log = ws["dir"] / "bom.jsonl"
    assert main(["fly", "--fleet", str(ws["fleet"]), "--dry-run", "--feed", f"csv:{traj}", "--log", str(log)]) == 0
    final = [json.loads(x) for x in log.read_text().splitlines() if '"final"' in x][-1]
    assert final["accepted"] == 180 and final["dropped"] == {}


@pytest.fixture(scope="module", autouse=True)
def bad_input_table() -> Any:
    """After the module: the bad-input table (kind -> handled as required / thrown) on stderr, for the README."""
    yield
    if not TALLY:
        return
    width = max(len(k) for k in TALLY)
    lines = ["", "bad-input fuzz (handled as required / thrown):"]
    lines += [f"  {kind:<{width}}  {ok:>4} / {n:<4}" for kind, (n, ok) in sorted(TALLY.items())]
    total = [sum(v[i] for v in TALLY.values()) for i in (0, 1)]
    lines.append(f"  {'total':<{width}}  {total[1]:>4} / {total[0]:<4}")
    print("\n".join(lines), file=sys.__stderr__)
