"""GeoLife reader on hand-written PLT files (CRLF, -777 altitude, corrupt lines, clock going backwards) and on the real sample."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gcs.data.geolife import load_geolife, read_plt
from gcs.errors import InputError

HEADER = "Geolife trajectory\r\nWGS 84\r\nAltitude is in Feet\r\nReserved 3\r\n0,2,255,My Track,0,0,2,8421376\r\n0\r\n"


def _write_user(root: Path, user: str, name: str, body: str, crlf: bool = True) -> Path:
    d = root / "Data" / user / "Trajectory"
    d.mkdir(parents=True, exist_ok=True)
    text = HEADER + body
    if not crlf:
        text = text.replace("\r\n", "\n")
    p = d / name
    p.write_bytes(text.encode())
    return p


BODY = (
    "39.984702,116.318417,0,492,39744.1201851852,2008-10-23,02:53:04\r\n"
    "39.984683,116.318450,0,-777,39744.1202546296,2008-10-23,02:53:10\r\n"  # invalid altitude: kept
    "this line is corrupt\r\n"  # corrupt
    "39.98,116.31,0,492,39744.12,2008-10-23\r\n"  # 6 fields: corrupt
    "39.984686,116.318417,0,492,39744.1203125,2008-10-23,02:53:05\r\n"  # earlier than 02:53:10: backwards
    "95.0,116.318417,0,492,39744.1203125,2008-10-23,02:53:20\r\n"  # impossible latitude
    "0,0,0,492,39744.1203125,2008-10-23,02:53:21\r\n"  # null island
    "31.230000,121.470000,0,492,39744.1203125,2008-10-23,02:53:22\r\n"  # Shanghai: outside the Beijing box
    "39.984688,116.318385,0,492,39744.1203703704,2008-10-23,02:53:25\r\n"
)


def test_plt_drops_are_counted(tmp_path: Path) -> None:
    p = _write_user(tmp_path, "042", "20081023025304.plt", BODY)
    from gcs.data.geolife import GeoLifeSummary

    s = GeoLifeSummary()
    t, lat, lon = read_plt(p, summary=s)
    assert lat.tolist() == [39.984702, 39.984683, 39.984688]
    # 2008-10-23 02:53:04 UTC = 1224730384 (date -u -d '2008-10-23 02:53:04' +%s)
    assert t.tolist() == [1224730384.0, 1224730390.0, 1224730405.0]
    assert s.dropped["corrupt"] == 2 and s.dropped["time_backwards"] == 1
    assert s.dropped["bad_coordinate"] == 2 and s.dropped["outside_bbox"] == 1
    assert s.altitude_invalid == 1 and s.kept == 3 and s.lines == 9
    assert "3 fixes kept, 6 dropped" in s.line()


def test_lf_and_crlf_give_the_same_fixes(tmp_path: Path) -> None:
    a = read_plt(_write_user(tmp_path / "a", "1", "x.plt", BODY, crlf=True))
    b = read_plt(_write_user(tmp_path / "b", "1", "x.plt", BODY, crlf=False))
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_load_merges_files_labels_and_users(tmp_path: Path) -> None:
    _write_user(
        tmp_path,
        "001",
        "b.plt",
        "39.99,116.30,0,10,0,2008-10-23,03:00:00\r\n39.99,116.31,0,10,0,2008-10-23,03:00:05\r\n",
    )
    _write_user(
        tmp_path,
        "001",
        "a.plt",
        "39.98,116.30,0,10,0,2008-10-23,02:00:00\r\n39.98,116.30,0,10,0,2008-10-23,03:00:00\r\n",
    )
    _write_user(tmp_path, "002", "c.plt", "39.90,116.40,0,10,0,2008-10-24,02:00:00\r\n")
    (tmp_path / "Data" / "001" / "labels.txt").write_text(
        "Start Time\tEnd Time\tTransportation Mode\n2008/10/23 02:59:00\t2008/10/23 03:10:00\twalk\n"
    )
    traj, s = load_geolife(tmp_path)
    assert traj.ue_ids == ["001", "002"]
    sel = traj.ue_id == "001"
    assert np.all(np.diff(traj.t_s[sel]) > 0)
    assert int(sel.sum()) == 3 and s.dropped["duplicate_time"] == 1  # 03:00:00 appears in both files
    assert traj.mode[sel].tolist() == ["", "walk", "walk"]
    only, _ = load_geolife(tmp_path, users=["002"])
    assert only.ue_ids == ["002"]
    with pytest.raises(InputError, match="no such user"):
        load_geolife(tmp_path, users=["999"])


def test_no_usable_trajectory_is_a_clear_error(tmp_path: Path) -> None:
    _write_user(tmp_path, "007", "x.plt", "garbage\r\nmore garbage\r\n")
    with pytest.raises(InputError, match="no usable trajectories"):
        load_geolife(tmp_path)
    with pytest.raises(InputError, match="not a directory"):
        load_geolife(tmp_path / "missing")


def _sample_dir() -> Path | None:
    base = Path(os.environ.get("GCS_SHARED_DIR", Path(__file__).resolve().parents[1].parent / "shared"))
    d = base / "data" / "geolife"
    return d if (d / "Data").is_dir() else None


@pytest.mark.geolife
def test_real_sample_reads_and_windows() -> None:
    d = _sample_dir()
    if d is None:
        pytest.skip("GeoLife sample not found (set GCS_SHARED_DIR)")
    from gcs.data.resample import resample
    from gcs.data.windows import make_windows

    traj, s = load_geolife(d, users=["000", "004"])
    assert s.files == 18 and traj.ue_ids == ["000", "004"]
    assert s.kept == len(traj) and s.kept > 5000
    assert 39.4 < traj.lat_deg.min() and traj.lat_deg.max() < 41.1
    tracks = resample(traj, min_steps=400)
    w = make_windows(tracks, stride=50)
    assert len(w) > 10 and w.X_m.shape[1:] == (300, 2) and w.Y_m.shape[1:] == (100, 2)
    # 3 s steps of a GPS trace: no step implies more than 70 m/s (the resampler cuts impossible jumps)
    step = np.linalg.norm(np.diff(w.X_m, axis=1), axis=-1)
    assert step.max() < 70.0 * 3.0
