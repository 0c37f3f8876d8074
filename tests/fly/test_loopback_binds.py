"""Every built-in fleet listens for MAVLink on loopback only: the demo's and the shipped SITL fleet files.

A ground side bound to 0.0.0.0 takes MAVLink from anyone on the LAN (spoofed telemetry, a second source
for a system id). Checked on the parsed URLs and on the socket the service's router really binds.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path

import pytest

from gcs.config import load_fleet, parse_connection
from gcs.fly.demo import demo_fleet, free_udp_ports
from gcs.fly.router import UdpRouter

FLEETS = sorted(
    p for p in (Path(__file__).resolve().parents[2] / "fleet_configs").glob("*.yaml") if "field" not in p.name
)


def _hosts(fleet) -> list[str]:
    return [str(parse_connection(v.connection)[1]) for v in fleet.vehicles]


def test_demo_fleet_listens_on_loopback_only():
    fleet = demo_fleet(free_udp_ports(3))
    assert all(ipaddress.ip_address(h).is_loopback for h in _hosts(fleet)), _hosts(fleet)

    class _NoMavsdk:  # the router only registers its send callback at construction
        def subscribe_raw_bytes_to_be_sent(self, fn) -> None:
            pass

    for v in fleet.vehicles:
        _, host, port = parse_connection(v.connection)
        router = UdpRouter(_NoMavsdk(), str(host), int(port))
        try:
            assert router._sock.getsockname()[0] == "127.0.0.1"
        finally:
            router.close()


@pytest.mark.parametrize("path", FLEETS, ids=[p.name for p in FLEETS])
def test_shipped_sitl_fleets_listen_on_loopback_only(path):
    fleet = load_fleet(path)
    assert all(ipaddress.ip_address(h).is_loopback for h in _hosts(fleet)), _hosts(fleet)
    assert ipaddress.ip_address(fleet.feed.bind.rpartition(":")[0].strip("[]")).is_loopback
