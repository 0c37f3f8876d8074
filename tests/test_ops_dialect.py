"""PX4 vs ArduPilot mapping (``gcs.fly.dialect``) against independent sources.

There is no ArduPilot simulator here, so ArduPilot support is tested as data:
the expected numbers come from pymavlink's generated ArduPilot dialect and
``mavutil`` (built from the MAVLink XML and ArduPilot's mode tables, not from our
code), and from ArduPilot / PX4 sources quoted in the comments.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as apm

from gcs import mavlink
from gcs.fly import dialect
from gcs.fly.dialects import px4


def test_arducopter_mode_numbers_match_pymavlink():
    for name in ("STABILIZE", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE", "SMART_RTL"):
        assert mavlink.COPTER_MODES[name] == getattr(apm, f"COPTER_MODE_{name}"), name
    # and against mavutil's own ArduCopter name table (what MAVProxy shows)
    for name, num in mavutil.mode_mapping_acm.items():
        if name in mavlink.COPTER_MODES:
            assert mavlink.COPTER_MODES[name] == num, name
    assert (
        mavlink.COPTER_MODES["GUIDED"],
        mavlink.COPTER_MODES["LOITER"],
        mavlink.COPTER_MODES["RTL"],
        mavlink.COPTER_MODES["LAND"],
    ) == (4, 5, 6, 9)


@pytest.mark.parametrize(
    "main, sub, want",
    [
        ("AUTO", "LOITER", "LOITER"),
        ("AUTO", "RTL", "RTL"),
        ("AUTO", "LAND", "LAND"),
        ("AUTO", "TAKEOFF", "TAKEOFF"),
        ("AUTO", "MISSION", "MISSION"),
        ("POSCTL", None, "POSCTL"),
    ],
)
def test_px4_custom_mode_decoded_by_pymavlink(main, sub, want):
    cm = px4.custom_mode(main, sub)
    # mavutil.interpret_px4_mode is pymavlink's independent decoder of PX4's main<<16 | sub<<24 encoding
    assert mavutil.interpret_px4_mode(mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, cm) == want
    assert px4.mode_name(cm) == (f"AUTO.{sub}" if sub else main)


def test_px4_constants_match_mavutil():
    assert mavlink.PX4_MAIN["AUTO"] == mavutil.PX4_CUSTOM_MAIN_MODE_AUTO == 4
    assert mavlink.PX4_MAIN["POSCTL"] == mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
    for sub in ("READY", "TAKEOFF", "LOITER", "MISSION", "RTL", "LAND"):
        assert mavlink.PX4_AUTO_SUB[sub] == getattr(mavutil, f"PX4_CUSTOM_SUB_MODE_AUTO_{sub}"), sub


def test_hold_on_ardupilot_is_guided_set_mode():
    c = dialect.action_command("ardupilot", "hold")
    assert c.command == apm.MAV_CMD_DO_SET_MODE and c.frame is None
    assert c.params[0] == apm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and c.params[1] == apm.COPTER_MODE_GUIDED
    p = dialect.action_command("px4", "hold")
    assert (p.params[1], p.params[2]) == (mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER)
    r = dialect.action_command("ardupilot", "rtl")
    assert r.params[1] == apm.COPTER_MODE_RTL
    assert dialect.action_command("ardupilot", "land").command == apm.MAV_CMD_NAV_LAND


def test_takeoff_sequences():
    # ArduCopter: GUIDED first, then NAV_TAKEOFF with param7 = metres above home (GCS_Mavlink.cpp: param7 * 100 -> cm)
    a = dialect.takeoff_sequence("ardupilot", 30.0, 488.0)
    assert [c.command for c in a] == [apm.MAV_CMD_DO_SET_MODE, apm.MAV_CMD_NAV_TAKEOFF]
    assert a[0].params[1] == apm.COPTER_MODE_GUIDED and a[1].params[6] == 30.0
    # PX4: NAV_TAKEOFF alone, param7 AMSL
    p = dialect.takeoff_sequence("px4", 30.0, 488.0)
    assert len(p) == 1 and p[0].command == apm.MAV_CMD_NAV_TAKEOFF and p[0].params[6] == 518.0
    with pytest.raises(ValueError):
        dialect.takeoff_sequence("ardupilot", 0.0, 0.0)


def test_reposition_is_command_int_global_with_change_mode():
    c = dialect.reposition_command(39.98451234, 116.3160987, 80.0)
    assert c.command == apm.MAV_CMD_DO_REPOSITION and c.frame == apm.MAV_FRAME_GLOBAL_INT
    assert int(c.params[1]) & apm.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE  # ArduCopter DENIES without it outside GUIDED
    assert (c.params[4], c.params[5], c.params[6]) == (399845123, 1163160987, 80.0)


def test_safety_parameter_names_and_values():
    # ArduPilot AC_Fence.cpp FENCE_ACTION (Copter): 1 RTL or Land, 2 Always Land, 4 Brake or Land
    assert dialect.fence_action_param("ardupilot", "rtl") == ("FENCE_ACTION", 1)
    assert dialect.fence_action_param("ardupilot", "land") == ("FENCE_ACTION", 2)
    assert dialect.fence_action_param("ardupilot", "hold") == ("FENCE_ACTION", 4)
    # PX4 geofence_params.c GF_ACTION: 2 Hold, 3 Return, 5 Land
    assert dialect.fence_action_param("px4", "hold") == ("GF_ACTION", 2)
    assert dialect.fence_action_param("px4", "rtl") == ("GF_ACTION", 3)
    assert dialect.fence_action_param("px4", "land") == ("GF_ACTION", 5)
    # ArduPilot wiki failsafe-battery BATT_FS_LOW_ACT: 1 Land, 2 RTL; PX4 COM_LOW_BAT_ACT: 2 Land, 3 Return
    assert dialect.battery_action_param("ardupilot", "rtl") == ("BATT_FS_LOW_ACT", 2)
    assert dialect.battery_action_param("ardupilot", "land") == ("BATT_FS_LOW_ACT", 1)
    assert dialect.battery_action_param("px4", "rtl") == ("COM_LOW_BAT_ACT", 3)
    with pytest.raises(ValueError):
        dialect.battery_action_param("px4", "hold")
    with pytest.raises(ValueError):
        dialect.fence_action_param("inav", "rtl")
    # the simulator uses PX4's names and meanings: its GF_ACTION default must decode to "hold"
    from sitl.params import DEFAULTS

    assert DEFAULTS["GF_ACTION"][0] == dialect.get("px4").params.fence_action_values["hold"]


def test_mode_names_round_trip():
    assert dialect.mode_name("ardupilot", 4) == "GUIDED" and dialect.mode_name("ardupilot", 99).startswith("UNKNOWN")
    assert dialect.mode_name("px4", px4.custom_mode("AUTO", "RTL")) == "AUTO.RTL"
    assert not math.isnan(dialect.set_mode_command("px4", "AUTO.LOITER").params[2])


def test_dialect_registry_finds_every_module_and_nothing_else():
    # one module per flight stack, found by discovery: the fleet file's names are exactly those modules
    import pkgutil

    import gcs.fly.dialects as package

    modules = {m.name for m in pkgutil.iter_modules(package.__path__)}
    assert set(dialect.names()) == modules == {"px4", "ardupilot"}
    assert dialect.for_heartbeat("ardupilot") == "ardupilot" and dialect.for_heartbeat("generic") == "px4"
    with pytest.raises(ValueError, match="unknown autopilot 'inav'; expected ardupilot or px4"):
        dialect.get("inav")


def test_fleet_file_autopilot_is_checked_against_the_registry(tmp_path):
    from gcs.config import load_fleet
    from gcs.errors import InputError

    src = (Path(__file__).parent.parent / "fleet_configs" / "sim-3.yaml").read_text()
    bad = tmp_path / "f.yaml"
    bad.write_text(src.replace("    system_id: 1\n", "    system_id: 1\n    autopilot: inav\n", 1))
    with pytest.raises(InputError, match="autopilot") as e:
        load_fleet(bad)
    assert "\n" not in str(e.value) and "inav" in str(e.value)
    ok = tmp_path / "g.yaml"
    ok.write_text(src.replace("    system_id: 1\n", "    system_id: 1\n    autopilot: ardupilot\n", 1))
    assert load_fleet(ok).vehicles[0].autopilot == "ardupilot"
