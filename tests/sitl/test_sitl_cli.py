"""``gcs sim`` as a user runs it: a separate process, heartbeats on the port, clean exit on SIGTERM/SIGINT."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import pytest
from mavsdk_util import free_udp_ports
from pymavlink.dialects.v20 import common as mavlink

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def _gcs(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_gcs_sim_heartbeats_and_exits_cleanly(sig) -> None:
    base = free_udp_ports(1)[0]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", base))
    sock.settimeout(10)
    proc = _gcs("sim", "--count", "1", "--base-port", str(base), "--home", "39.9845,116.3155,50")
    try:
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        hb = None
        end = time.monotonic() + 15
        while hb is None and time.monotonic() < end:
            data, _ = sock.recvfrom(4096)
            for m in mav.parse_buffer(data) or ():
                if m.get_type() == "HEARTBEAT":
                    hb = m
        assert hb is not None and hb.get_srcSystem() == 1 and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err.decode()[-300:]
        assert b"stopped" in err
    finally:
        sock.close()
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize(
    "args, text",
    [
        (["--home", "1,2"], "--home"),
        (["--fleet", "no/such/fleet.yaml"], "no such fleet file"),
        (["--count", "0"], "--count"),
        (["--param", "NOPE=1"], "unknown parameter"),
        (["--count", "2", "--shared-port", "99999"], "--shared-port"),
        (["--fleet", "fleet_configs/sim-3.yaml", "--shared-port", "14549"], "--shared-port: not with --fleet"),
    ],
)
def test_gcs_sim_bad_input_is_one_line_exit_2(args, text, capsys) -> None:
    from gcs.cli import main

    rc = main(["sim", *args])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0]


def test_gcs_sim_shared_port_puts_every_vehicle_on_one_ground_port() -> None:
    import argparse

    from gcs.commands.sim import build_configs, register

    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    args = p.parse_args(["sim", "--count", "12", "--shared-port", "14549"])
    cfgs = build_configs(args)
    assert [c.port for c in cfgs] == [14549] * 12 and [c.system_id for c in cfgs] == list(range(1, 13))
    fleet_args = p.parse_args(["sim", "--fleet", "fleet_configs/px4-sitl-12.yaml"])
    ports = [c.port for c in build_configs(fleet_args)]
    assert ports == [14540 + i for i in range(9)] + [14549] * 3  # PX4 SITL: instances 9.. share 14549
