"""A crafted flight log opened with ``gcs view``, in real headless Chromium with the page's own CSP enforced.

Markup, a script, a ``<meta http-equiv=refresh>`` to another origin and 100 KB strings go into every string
field the page shows (a vehicle's role, a target's ``ues_covered``, command results and details, safety
records, preflight notes, plan notes, the exit results, the end reason). The page must show them as text:
no element, navigation or request it did not make itself. Two batteries, 10 % and 90 %, must draw bars
of different widths (the CSP refuses inline ``style=`` attributes, so the width goes through the CSSOM).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from test_ui_browser import start_gcs, wait_url

pytestmark = pytest.mark.sitl

EVIL = (
    '<a id="evil-a" href="http://127.0.0.2:9/">x</a><img id="evil-img" src="http://127.0.0.2:9/p.png">'
    '<meta id="evil-meta" http-equiv="refresh" content="0;url=http://127.0.0.2:9/">'
    "<script>window.pwned = 1</script><b id=\"evil-b\" onmouseover='window.pwned = 2'>b</b>"
)
HUGE = EVIL + "A" * 100_000
#: every element the page itself builds; anything else came from a log string
PAGE_TAGS = {
    "html", "head", "meta", "title", "link", "body", "header", "span", "b", "main", "section", "canvas", "div",
    "label", "input", "button", "aside", "h2", "table", "thead", "tbody", "tfoot", "tr", "th", "td", "small",
    "ol", "li", "i", "footer", "script",
}  # fmt: skip


def _hostile_log(tmp_path: Path, clean: Path, evil: str = EVIL, huge: str = HUGE) -> Path:
    """``clean`` with hostile strings put into it (still valid to the schema)."""
    EVIL, HUGE = evil, huge  # noqa: N806 - the module's payloads by default
    out: list[dict] = []
    for line in clean.read_text().splitlines():
        r = json.loads(line)
        t = r["type"]
        if t == "start":
            r["predictor"] = HUGE
        elif t == "preflight":
            r["vehicles"]["uav1"] = {"ok": False, "failed": EVIL, "note": HUGE}
        elif t == "plan":
            for tg in r["targets"]:
                tg["ues_covered"] = EVIL
            r["notes"] = [EVIL, HUGE]
        elif t == "command":
            r["result"] = EVIL
            r["detail"] = HUGE
        elif t == "end":
            r["reason"] = HUGE
        out.append(r)
        if t == "command" and r["uav"] == "uav3":  # after the period's repositions: telemetry, a refused command
            wall = r["wall_t"]
            vehicle = {"lat": 39.9845, "lon": 116.3160, "rel_alt_m": 30.0, "in_air": True}
            out.append(
                {
                    "type": "state",
                    "wall_t": wall,
                    "vehicles": {
                        "uav1": {**vehicle, "battery_pct": 50.0, "role": EVIL, "flight_mode": EVIL},
                        "uav2": {**vehicle, "battery_pct": 10.0, "role": "active"},
                        "uav3": {**vehicle, "battery_pct": 90.0, "role": "active"},
                    },
                }
            )
            out.append({"type": "safety", "wall_t": wall, "kind": EVIL, "uav": "uav1", "detail": HUGE})
            out.append({"type": "command", "wall_t": wall, "uav": "uav1", "cmd": EVIL, "ok": False, "result": EVIL})
    out.insert(
        -1,
        {
            "type": "exit",
            "wall_t": out[-1]["wall_t"],
            "action": "rtl",
            "results": {"uav1": {"ok": False, "result": HUGE}},
        },
    )
    path = tmp_path / "hostile.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in out))
    return path


class _View:
    """``gcs view LOG`` and a Chromium page on it with the page's CSP enforced; requests elsewhere aborted."""

    def __init__(self, browser, log: Path) -> None:
        self.proc, lines = start_gcs("view", str(log), "--ui", "127.0.0.1:0")
        self.ctx = browser.new_context(viewport={"width": 1500, "height": 900})  # no bypass_csp
        self.url = wait_url(self.proc, lines)
        self.origin = self.url.split("/", 3)[:3]
        self.requests: list[str] = []
        self.navigations: list[str] = []
        self.errors: list[str] = []
        pg = self.page = self.ctx.new_page()
        pg.on("pageerror", lambda e: self.errors.append(str(e)))
        pg.on("framenavigated", lambda f: self.navigations.append(f.url))
        pg.route("**/*", self._only_the_server)
        pg.goto(self.url)
        # (no wait_for_function: with the CSP enforced, Playwright's string predicates are refused as eval)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and len(self.navigations) < 2:
            if pg.locator("#period tbody tr").count() >= 3 and pg.locator("#fleet .batt").count() >= 2:
                break
            time.sleep(0.1)

    def _only_the_server(self, route) -> None:  # nothing reaches any other origin, whatever the page asks for
        self.requests.append(route.request.url)
        if route.request.url.split("/", 3)[:3] == self.origin:
            route.continue_()
        else:
            route.abort()

    def foreign_requests(self) -> list[str]:
        return [r for r in self.requests if r.split("/", 3)[:3] != self.origin]

    def close(self) -> None:
        self.ctx.close()
        self.proc.terminate()
        self.proc.wait(10)


@pytest.fixture(scope="module")
def view(browser, demo_dry_log, tmp_path_factory):
    """One ``gcs view`` of the hostile log (uav2's battery at 10 %, uav3's at 90 %) for both tests."""
    v = _View(browser, _hostile_log(tmp_path_factory.mktemp("hostile"), demo_dry_log))
    yield v
    v.close()


def test_hostile_log_strings_reach_the_page_as_text_only(view):
    pg = view.page
    pg.locator("#period tbody tr").first.hover(timeout=5000)
    time.sleep(1.0)  # a meta refresh of 0 s would have fired by now
    assert pg.url == view.url and view.navigations == [view.url], view.navigations
    assert view.foreign_requests() == []
    tags = set(pg.evaluate("[...document.querySelectorAll('*')].map(e => e.localName)"))
    assert tags <= PAGE_TAGS, tags - PAGE_TAGS
    assert pg.locator("[id^=evil], a, img, iframe, object, embed, form, base, meta[http-equiv]").count() == 0
    assert pg.locator("script").count() == 1 and pg.evaluate("window.pwned") is None
    # the hostile strings are there, as text, and cut short
    for panel in ("#fleet", "#period", "#events"):
        assert EVIL[:120] in pg.locator(panel).inner_text(), panel
    assert len(pg.locator("#events").inner_text()) < 50_000
    assert not view.errors, view.errors


def test_battery_bars_draw_their_level_under_the_csp(view):
    pg = view.page
    w = {u: pg.locator(f'#fleet tr[data-uav="{u}"] .batt > i').bounding_box()["width"] for u in ("uav2", "uav3")}
    assert w["uav2"] == pytest.approx(4.4, abs=1) and w["uav3"] == pytest.approx(39.6, abs=1), w  # of 44 px
    assert not view.errors, view.errors
