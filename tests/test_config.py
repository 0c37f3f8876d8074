"""Bad fleet files: each mistake is one line naming the file and the field, and `gcs plan` exits 2 with it."""

import copy
from pathlib import Path

import pytest
import yaml

from gcs.cli import main
from gcs.config import load_fleet
from gcs.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
SIM3 = ROOT / "fleet_configs" / "sim-3.yaml"
UES = ROOT / "examples" / "ues-beijing.csv"
BASE = yaml.safe_load(SIM3.read_text())


def _bowtie(d):
    d["geofence"]["inclusion"] = [
        [39.9755, 116.3030],
        [39.9935, 116.3290],
        [39.9755, 116.3290],
        [39.9935, 116.3030],
        [39.9755, 116.3030],
    ]


def _set(path, value):
    def f(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return f


CASES = {
    # name: (mutation, text the one line must contain)
    "unknown top-level key": (_set(["altitude_ft"], 100), "altitude_ft: unknown key"),
    "unknown nested key": (_set(["placement", "max_pathloss_db"], 90), "placement.max_pathloss_db: unknown key"),
    "duplicate vehicle id": (_set(["vehicles", 1, "id"], "uav1"), "vehicles[1].id: duplicate id 'uav1'"),
    "duplicate system id on one connection": (
        lambda d: (_set(["vehicles", 2, "system_id"], 1)(d), _set(["vehicles", 2, "connection"], _conn(d, 0))(d)),
        "vehicles[2].system_id: duplicate system id 1 on connection udpin://127.0.0.1:14540 (also used by uav1)",
    ),
    "connection port out of range": (
        _set(["vehicles", 1, "connection"], "udpin://0.0.0.0:99999"),
        "vehicles[1].connection: connection 'udpin://0.0.0.0:99999': needs HOST:PORT with a port 1..65535",
    ),
    "connection host not an address": (
        _set(["vehicles", 1, "connection"], "udpin://localhost:14541"),
        "vehicles[1].connection: connection 'udpin://localhost:14541': host 'localhost' is not an IP address",
    ),
    "connection serial without baud": (
        _set(["vehicles", 1, "connection"], "serial:///dev/ttyUSB0"),
        "vehicles[1].connection: connection 'serial:///dev/ttyUSB0': a serial URL needs a device and a baud rate",
    ),
    "unknown connection scheme": (_set(["vehicles", 1, "connection"], "udpx://1.2.3.4:5"), "unknown connection URL"),
    "one port, two connection strings": (
        _set(["vehicles", 1, "connection"], "udpin://0.0.0.0:14540"),
        "vehicles[1].connection: udpin://0.0.0.0:14540 listens on the same port as uav1's udpin://127.0.0.1:14540",
    ),
    "non-numeric latitude": (_set(["vehicles", 0, "home", "lat"], "north"), "vehicles[0].home.lat"),
    "latitude out of range": (_set(["vehicles", 0, "home", "lat"], 95.0), "vehicles[0].home.lat"),
    "longitude out of range": (_set(["vehicles", 0, "home", "lon"], 181.0), "vehicles[0].home.lon"),
    "fence does not close": (lambda d: d["geofence"]["inclusion"].pop(), "geofence.inclusion: polygon does not close"),
    "fence self-intersects": (_bowtie, "geofence.inclusion: polygon is not a simple polygon"),
    "required field missing": (lambda d: d.pop("period_s"), "period_s: required field missing"),
    "home outside the fence": (_set(["vehicles", 0, "home", "lat"], 39.90), "vehicles[0].home"),
}


def _conn(d, i):
    return d["vehicles"][i]["connection"]


def test_vehicles_may_share_a_connection_and_reuse_system_ids_across_links():
    """Issue 10: one radio/port for several system ids; the same id on two different links is fine."""
    from gcs.config import connection_key, parse_fleet

    d = copy.deepcopy(BASE)
    d["vehicles"][1]["connection"] = d["vehicles"][0]["connection"]  # uav1, uav2 on one link
    d["vehicles"][2]["system_id"] = d["vehicles"][0]["system_id"]  # uav3: same id, its own link
    f = parse_fleet(d)
    keys = [connection_key(v.connection) for v in f.vehicles]
    assert keys[0] == keys[1] != keys[2]
    assert connection_key("udp://:14550") == "udpin://0.0.0.0:14550"  # MAVSDK's deprecated spelling listens


def _write(tmp_path, name, data):
    p = tmp_path / f"{name.replace(' ', '-')}.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_the_shipped_fleet_file_loads():
    f = load_fleet(SIM3)
    assert [v.id for v in f.vehicles] == ["uav1", "uav2", "uav3"]
    assert f.placement.capacity_users == 40  # 20 MHz / 0.5 MHz


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_fleet_file_is_one_line_with_file_and_field(tmp_path, name, capsys):
    mutate, expected = CASES[name]
    data = copy.deepcopy(BASE)
    mutate(data)
    path = _write(tmp_path, name, data)
    with pytest.raises(InputError) as err:
        load_fleet(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert expected in msg
    # and the CLI: exit 2, the same line on stderr, no traceback
    assert main(["plan", "--fleet", str(path), "--ues", str(UES)]) == 2
    errout = capsys.readouterr().err
    assert errout.strip() == f"error: {msg}"
    assert "Traceback" not in errout


def test_yaml_syntax_error_names_the_line(tmp_path, capsys):
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nvehicles: [\n  - id: a\n")
    with pytest.raises(InputError, match=r"broken\.yaml: line \d+: YAML syntax error"):
        load_fleet(p)
    assert main(["plan", "--fleet", str(p), "--ues", str(UES)]) == 2


def test_missing_fleet_file(tmp_path, capsys):
    assert main(["plan", "--fleet", str(tmp_path / "nope.yaml"), "--ues", str(UES)]) == 2
    assert "nope.yaml: no such fleet file" in capsys.readouterr().err


def test_top_level_not_a_mapping(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="expected a mapping at the top level"):
        load_fleet(p)


def test_misspelt_key_is_named_with_a_suggestion(tmp_path):
    # A typo makes two problems (unknown key + missing field); the one to show is the typo itself.
    text = (Path(__file__).resolve().parents[1] / "fleet_configs" / "sim-3.yaml").read_text()
    bad = tmp_path / "typo.yaml"
    bad.write_text(text.replace("altitude_m: 30.0", "altitud_m: 30.0", 1))
    with pytest.raises(InputError) as err:
        load_fleet(bad)
    assert str(err.value).startswith(f"{bad}: altitud_m: unknown key (did you mean 'altitude_m'?)")
