"""Browser tests of the operator view: Debian's chromium driven by Playwright through its own executable.

No browser is downloaded: Playwright drives the system ``chromium`` (``.ci/run`` installs it when it is
missing). The tests skip, saying why, only when no chromium executable exists at all.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

# the SITL-in-a-thread harness the fault tests use
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "faults"))


def chromium_path() -> str | None:
    return os.environ.get("GCS_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    """Module-scoped: Playwright's sync API keeps an event loop running in this thread while it is open."""
    exe = chromium_path()
    if exe is None:
        pytest.skip("no chromium executable on PATH (apt-get install chromium; .ci/run does it)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright for Python is not installed (pip install -e '.[test]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser):
    # bypass_csp: the page's own Content-Security-Policy forbids eval, which Playwright's evaluate uses
    ctx = browser.new_context(viewport={"width": 1500, "height": 900}, bypass_csp=True)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors
    yield pg
    ctx.close()


@pytest.fixture(scope="session")
def demo_dry_log(tmp_path_factory) -> Path:
    """A real dry-run log of the demo's 3-vehicle fleet, one period (constant velocity: a second or two)."""
    import subprocess

    from harness import loopback_fleet_dict, write_fleet

    tmp = tmp_path_factory.mktemp("demo-dry")
    fleet, _ = write_fleet(tmp, loopback_fleet_dict(3))
    path = tmp / "dry.jsonl"
    cmd = ["fly", "--fleet", str(fleet), "--dry-run", "--periods", "1", "--log", str(path), "--json"]
    subprocess.run([sys.executable, "-m", "gcs.cli", *cmd], check=True, stdout=subprocess.DEVNULL, timeout=120)
    return path
