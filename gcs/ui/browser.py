"""A real headless browser on the operator view, for the benchmarks: Debian's ``chromium``, no driver needed.

``gcs bench fly --ui`` only needs a browser *connected* (rendering every record it is sent) while the
controller flies, so it runs ``chromium --headless`` as a plain subprocess. ``gcs bench ui`` needs to
read the page's timings, so it drives the same executable through Playwright (the ``test`` extra).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager

from ..errors import InputError


def chromium_path() -> str:
    exe = os.environ.get("GCS_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise InputError("no chromium on PATH: apt-get install chromium (or set GCS_CHROMIUM)")
    return exe


@contextmanager
def headless_chromium(url: str) -> Iterator[subprocess.Popen[bytes]]:
    """``chromium --headless`` showing ``url`` until the block ends (its own throw-away profile)."""
    with tempfile.TemporaryDirectory(prefix="gcs-chromium-") as profile:
        proc = subprocess.Popen(
            [
                chromium_path(),
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--window-size=1500,900",
                "--remote-debugging-port=0",  # keeps the headless browser running instead of printing the DOM
                url,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
        )
        try:
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
