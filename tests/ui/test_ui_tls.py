"""The operator view over TLS (``--ui-cert``/``--ui-key``), and a non-loopback bind refused without it.

A self-signed certificate for 127.0.0.1 (made with the openssl command); the page loads and streams in
real headless Chromium over https, a plain-HTTP request to the same port gets no page, and the token
cookie is ``Secure``.
"""

from __future__ import annotations

import json
import shutil
import socket
import ssl
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.ui.server import ui_options

pytestmark = pytest.mark.sitl


@pytest.fixture(scope="module")
def cert(tmp_path_factory) -> tuple[Path, Path]:
    if shutil.which("openssl") is None:
        pytest.skip("no openssl command to make a test certificate")
    tmp = tmp_path_factory.mktemp("cert")
    crt, key = tmp / "gcs.crt", tmp / "gcs.key"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1"]
        + ["-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(crt)],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return crt, key


def test_non_loopback_without_tls_is_refused_unless_insecure_is_said(demo_dry_log, tmp_path, capsys):
    def refused(*ui: str) -> str:
        assert main(["view", str(demo_dry_log), *ui]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        return err[0]

    assert "needs TLS (--ui-cert FILE --ui-key FILE), or --ui-insecure" in refused(
        "--ui", "0.0.0.0:0", "--ui-token", "auto"
    )
    missing = tmp_path / "missing.crt"
    assert refused("--ui-cert", str(missing), "--ui-key", "k") == f"error: {missing}: no such --ui-cert"
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate\n")
    assert "not a PEM certificate and its key" in refused("--ui-cert", str(junk), "--ui-key", str(junk))
    assert "go together" in refused("--ui-cert", str(junk))
    assert ui_options("0.0.0.0:0", "auto", None, insecure=True).tls is None  # said so: plain HTTP


def test_view_over_tls_in_chromium(demo_dry_log, cert, browser):
    crt, key = cert
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "view", str(demo_dry_log), "--ui", "127.0.0.1:0", "--ui-token", "auto"]
        + ["--ui-cert", str(crt), "--ui-key", str(key), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    try:
        url = json.loads(proc.stdout.readline())["url"]
        assert url.startswith("https://127.0.0.1:") and "?token=" in url
        port = int(url.split(":")[2].split("/")[0])
        trust = ssl.create_default_context(cafile=str(crt))
        with urllib.request.urlopen(url, context=trust, timeout=10) as r:
            assert r.status == 200 and b"operator view" in r.read()
            cookie = r.headers["Set-Cookie"]
            assert "Secure" in cookie and "HttpOnly" in cookie
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:  # plain HTTP: no page comes back
            s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            try:
                reply = s.recv(200)
            except (ConnectionResetError, TimeoutError):
                reply = b""
            assert b"operator view" not in reply and not reply.startswith(b"HTTP/1.1 200")
        ctx = browser.new_context(ignore_https_errors=True, bypass_csp=True)  # the self-signed certificate
        try:
            pg = ctx.new_page()
            pg.goto(url)
            pg.wait_for_function("gcsui.snapshot().synced && gcsui.snapshot().stats.targetsDrawn === 3", timeout=20_000)
            assert pg.url.startswith("https://")
        finally:
            ctx.close()
    finally:
        proc.terminate()
        proc.wait(10)
