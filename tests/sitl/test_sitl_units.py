"""Plain-data checks of the simulator's parts (no sockets): physics limits, mission protocol, params."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.geofence import VehicleFence
from sitl.mission import MissionServer
from sitl.params import ParamStore, decode_value, encode_value
from sitl.physics import Kinematics


def test_point_mass_time_and_distance_match_trapezoid_by_hand() -> None:
    """0 -> 10 m/s at 3 m/s^2 and back to 0 over 500 m: t = 500/10 + 10/3 = 53.33 s (continuous ideal)."""
    k = Kinematics(z_m=10.0)
    t, dt, vmax = 0.0, 0.02, 0.0
    while not (abs(k.x_m - 500.0) < 1e-3 and k.ground_speed_m_s < 1e-3) and t < 120:
        k.step(dt, 500.0, 0.0, 10.0, 10.0, 3.0, 1.5, 3.0)
        t += dt
        vmax = max(vmax, k.ground_speed_m_s)
    assert vmax == pytest.approx(10.0)
    assert t == pytest.approx(500.0 / 10.0 + 10.0 / 3.0, abs=0.3)
    assert k.odometer_m == pytest.approx(500.0, abs=0.01)  # no overshoot


def test_climb_and_descent_rates_are_capped() -> None:
    k = Kinematics()
    k.step(1.0, 0.0, 0.0, 100.0, 5.0, 3.0, 1.5, 3.0)
    assert k.z_m == pytest.approx(3.0)
    k.z_m = 100.0
    k.step(1.0, 0.0, 0.0, 0.0, 5.0, 3.0, 1.5, 3.0)
    assert k.z_m == pytest.approx(98.5)


def test_int_params_travel_bytewise() -> None:
    raw = encode_value(3, True)
    assert struct.unpack("<i", struct.pack("<f", raw))[0] == 3
    assert decode_value(raw, 6, True) == 3
    assert decode_value(2.5, 9, False) == 2.5
    ps = ParamStore({"GF_ACTION": 5})
    assert ps["GF_ACTION"] == 5 and isinstance(ps["GF_ACTION"], int)
    with pytest.raises(KeyError):
        ps.set("NOT_A_PARAM", 1)


class _Msg:
    def __init__(self, type_: str, **fields) -> None:
        self._type = type_
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return 245

    def get_srcComponent(self) -> int:
        return 190


def _server():
    sent: list = []
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    fence = VehicleFence()
    return MissionServer(fence, sent.append, mav), fence, sent


def _item(seq: int, cmd: int, p1: float, lat: float, lon: float):
    return _Msg(
        "MISSION_ITEM_INT",
        seq=seq,
        command=cmd,
        frame=5,
        param1=p1,
        param2=0.0,
        x=int(lat * 1e7),
        y=int(lon * 1e7),
        z=0.0,
        mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
    )


def test_fence_upload_requests_each_item_then_acks_and_rejects_bad_polygon() -> None:
    srv, fence, sent = _server()
    srv.handle(_Msg("MISSION_COUNT", count=3, mission_type=1), 0.0)
    assert sent[-1].get_type() == "MISSION_REQUEST_INT" and sent[-1].seq == 0
    pts = [(40.0, 116.0), (40.0, 116.01), (40.01, 116.0)]
    for i, (la, lo) in enumerate(pts):
        srv.handle(_item(i, 5001, 3, la, lo), 0.1)
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == mavlink.MAV_MISSION_ACCEPTED
    assert fence.active and fence.contains(40.002, 116.002) and not fence.contains(40.02, 116.02)
    # a polygon that claims 4 vertices but carries 3: MAV_MISSION_INVALID, old fence kept
    srv.handle(_Msg("MISSION_COUNT", count=3, mission_type=1), 1.0)
    for i, (la, lo) in enumerate(pts):
        srv.handle(_item(i, 5001, 4, la, lo), 1.1)
    assert sent[-1].type == mavlink.MAV_MISSION_INVALID
    assert fence.contains(40.002, 116.002) and len(fence.items) == 3


def test_lost_item_is_rerequested_and_plain_missions_unsupported() -> None:
    srv, fence, sent = _server()
    srv.handle(_Msg("MISSION_COUNT", count=1, mission_type=1), 0.0)
    n = len(sent)
    srv.tick(0.1)
    assert len(sent) == n  # not yet
    srv.tick(0.3)
    assert sent[-1].get_type() == "MISSION_REQUEST_INT" and sent[-1].seq == 0
    srv.handle(_Msg("MISSION_COUNT", count=2, mission_type=0), 0.4)
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == mavlink.MAV_MISSION_UNSUPPORTED
    srv.handle(_Msg("MISSION_REQUEST_LIST", mission_type=0), 0.5)
    assert sent[-1].get_type() == "MISSION_COUNT" and sent[-1].count == 0
