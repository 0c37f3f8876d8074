"""`gcs assign` and `gcs plan` through `gcs.cli.main`: JSON shape, values vs independent computations, exit 2."""

import itertools
import json
from pathlib import Path

import pytest
from pyproj import Geod

from gcs.cli import main
from gcs.config import Airframe, load_fleet
from gcs.energy import propulsion_power_w

ROOT = Path(__file__).resolve().parents[1]
CUR = ROOT / "examples" / "paper_current.csv"
PRED = ROOT / "examples" / "paper_predicted.csv"
SIM3 = ROOT / "fleet_configs" / "sim-3.yaml"
UES = ROOT / "examples" / "ues-beijing.csv"
GEOD = Geod(ellps="WGS84")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_assign_json_paper(capsys):
    code, out, _ = run(capsys, "assign", str(CUR), str(PRED), "--json")
    assert code == 0
    d = json.loads(out)
    assert set(d) == {"pairs", "total_distance_m", "total_energy_j"}
    assert [(p["uav"], p["target"]) for p in d["pairs"]] == [("A", "gamma"), ("B", "alpha"), ("C", "beta")]
    # distances: pyproj directly; energy: P(10 m/s) * d / 10 m/s
    pw = float(propulsion_power_w(10.0, Airframe()))
    pts = {
        "A": (39.984536, 116.316354),
        "B": (39.984501, 116.313659),
        "C": (39.98492, 116.314663),
        "alpha": (39.986506, 116.314564),
        "beta": (39.988203, 116.316238),
        "gamma": (39.988461, 116.321711),
    }
    for p in d["pairs"]:
        a, b = pts[p["uav"]], pts[p["target"]]
        assert p["distance_m"] == pytest.approx(GEOD.inv(a[1], a[0], b[1], b[0])[2], abs=1e-6)
        assert p["energy_j"] == pytest.approx(pw * p["distance_m"] / 10.0, rel=1e-9)
    assert d["total_distance_m"] == pytest.approx(sum(p["distance_m"] for p in d["pairs"]))
    assert round(d["total_distance_m"]) == 1256


def test_assign_table_and_rectangular(capsys, tmp_path):
    code, out, _ = run(capsys, "assign", str(CUR), str(PRED))
    assert code == 0 and "gamma" in out and "1256.1" in out
    two = tmp_path / "two.csv"
    two.write_text("id,lat,lon\nalpha,39.986506,116.314564\ngamma,39.988461,116.321711\n")
    code, out, _ = run(capsys, "assign", str(CUR), str(two), "--json")
    d = json.loads(out)
    # brute force over choosing 2 of the 3 UAVs for the 2 targets
    D = {
        (u, t): GEOD.inv(*reversed(pu), *reversed(pt))[2]
        for u, pu in [("A", (39.984536, 116.316354)), ("B", (39.984501, 116.313659)), ("C", (39.98492, 116.314663))]
        for t, pt in [("alpha", (39.986506, 116.314564)), ("gamma", (39.988461, 116.321711))]
    }
    best = min(D[(a, "alpha")] + D[(b, "gamma")] for a, b in itertools.permutations("ABC", 2))
    assert len(d["pairs"]) == 2 and d["total_distance_m"] == pytest.approx(best, abs=1e-6)
    code, out, _ = run(capsys, "assign", str(CUR), str(two))
    assert "no target: " in out


@pytest.mark.parametrize(
    "content, expected",
    [
        ("", "empty file"),
        ("id,lat\nA,1\n", "row 1: column lon: missing from the header"),
        ("id,lat,lon\nA,north,116.3\n", "row 2: column lat: not a number: 'north'"),
        ("id,lat,lon\nA,39.9,116.3\nB,91.0,116.3\n", "row 3: column lat: 91.0 is out of range"),
        ("id,lat,lon\nA,39.9,200\n", "row 2: column lon: 200 is out of range"),
        ("id,lat,lon\nA,39.9,116.3\nA,39.8,116.3\n", "row 3: column id: duplicate id 'A' (also row 2)"),
        ("id,lat,lon\n", "no data rows"),
        ("id,lat,lon\nA,nan,116.3\n", "row 2: column lat: not a finite number: 'nan'"),
    ],
)
def test_bad_csv_exits_2_with_one_line(capsys, tmp_path, content, expected):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    for argv in (["assign", str(bad), str(PRED)], ["plan", "--fleet", str(SIM3), "--ues", str(bad)]):
        code, out, err = run(capsys, *argv)
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: ") and expected in lines[0]


def test_missing_csv(capsys, tmp_path):
    code, _, err = run(capsys, "assign", str(tmp_path / "none.csv"), str(PRED))
    assert code == 2 and "none.csv: no such file" in err


def test_plan_json(capsys):
    code, out, _ = run(capsys, "plan", "--fleet", str(SIM3), "--ues", str(UES), "--json")
    assert code == 0
    d = json.loads(out)
    fleet = load_fleet(SIM3)
    assert len(d["targets"]) == 3 and len(d["pairs"]) == 3
    for t in d["targets"]:
        assert set(t) >= {"lat", "lon", "coverage_radius_m", "ues_covered"}
        assert 0 <= t["ues_covered"] <= fleet.placement.capacity_users
    n_ues = len(UES.read_text().strip().splitlines()) - 1
    assert d["coverage_ratio"] == pytest.approx(sum(t["ues_covered"] for t in d["targets"]) / n_ues)
    # pairs start from the configured homes; distances by pyproj; assignment = brute force minimum
    home = {v.id: (v.home.lat, v.home.lon) for v in fleet.vehicles}
    tg = [(t["lat"], t["lon"]) for t in d["targets"]]
    for p in d["pairs"]:
        h, t = home[p["uav"]], tg[p["target"]]
        assert p["distance_m"] == pytest.approx(GEOD.inv(h[1], h[0], t[1], t[0])[2], abs=1e-6)
    ids = [v.id for v in fleet.vehicles]
    best = min(
        sum(GEOD.inv(home[ids[i]][1], home[ids[i]][0], tg[p[i]][1], tg[p[i]][0])[2] for i in range(3))
        for p in itertools.permutations(range(3))
    )
    assert d["total_distance_m"] == pytest.approx(best, abs=1e-6)


def test_plan_table_and_bad_battery(capsys):
    code, out, _ = run(capsys, "plan", "--fleet", str(SIM3), "--ues", str(UES))
    assert code == 0 and "coverage" in out and "uav1" in out
    code, _, err = run(capsys, "plan", "--fleet", str(SIM3), "--ues", str(UES), "--battery-pct", "120")
    assert code == 2 and "--battery-pct" in err


def test_help_has_examples(capsys):
    for cmd in (["assign", "--help"], ["plan", "--help"], ["bench", "plan", "--help"]):
        with pytest.raises(SystemExit) as ex:
            main(cmd)
        out = capsys.readouterr().out
        assert ex.value.code == 0 and "example" in out and "gcs " in out


def test_plan_compare_exact_beats_baselines(capsys):
    code, out, _ = run(capsys, "plan", "--fleet", str(SIM3), "--ues", str(UES), "--compare", "--json")
    assert code == 0
    c = json.loads(out)["placement_comparison"]
    for k in range(3):  # per cluster, the exact disk holds at least as many as either baseline
        assert c["exact"]["covered"][k] >= c["approx"]["covered"][k]
        assert c["exact"]["covered"][k] >= c["centroid"]["covered"][k]


def test_plan_plot_writes_a_png(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "plan.png"
    code, _, _ = run(capsys, "plan", "--fleet", str(SIM3), "--ues", str(UES), "--plot", str(out))
    assert code == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_radio_budget_too_small_exits_2(capsys, tmp_path):
    import yaml

    d = yaml.safe_load(SIM3.read_text())
    d["placement"]["max_path_loss_db"] = 50.0
    p = tmp_path / "tight.yaml"
    p.write_text(yaml.safe_dump(d))
    code, _, err = run(capsys, "plan", "--fleet", str(p), "--ues", str(UES))
    assert code == 2 and err.startswith(f"error: {p}: placement.max_path_loss_db: 50.0 dB is not reached")
