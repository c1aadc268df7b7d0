"""The dashboard in a real browser: Debian's Chromium, headless, driven by Playwright, against `pendulum serve`
owning a `pendulum sim` board.

# Real time: real processes on a real pty and a real browser.
"""

from __future__ import annotations

import json
import shutil

import pytest

from test_e2e import pendulum
from test_serve_e2e import served  # noqa: F401  (the fixture: a simulated board and a server on it)
from waiting import wait_until

from benchmarks.dashboard_latency import CHROMIUM_ARGS

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    assert shutil.which("chromium"), "Debian's chromium is part of the set-up (tools/provision/setup.sh)"
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def _distinct_colours(png: bytes, box) -> int:
    import io
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").crop(box)
    return len(img.getcolors(maxcolors=1 << 24) or ())


def test_dashboard_streams_stops_and_tunes(served, browser, tmp_path):  # noqa: F811
    sim, srv = served
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))

    # without the token the page is refused; with it, it loads and the chart fills
    assert page.goto(srv.rec["http"]).status == 403
    page.goto(srv.rec["url"])
    wait_until(lambda: page.evaluate("window.__dash.frames") > 150, timeout=30, what="telemetry in the page")
    assert page.inner_text("[data-testid=rate]").endswith("Hz")

    # ARM from the browser (the board must be referenced first: a command-line zero through the same server)
    page.click("#clear")
    pendulum("zero", "--port", sim.port)
    page.click("#arm")
    wait_until(lambda: page.inner_text("[data-testid=state]") == "RUNNING", timeout=30, what="RUNNING")

    # a LIVE gain: the firmware's read-back is shown; a refusal shows the firmware's reason
    page.fill("[data-testid=param-k_x]", "-60")
    page.click("[data-testid=set-k_x]")
    wait_until(
        lambda: "board has -60" in page.inner_text("[data-testid=answer-k_x]"), timeout=10, what="the read-back of k_x"
    )
    page.fill("[data-testid=param-u_max]", "1000000")
    page.click("[data-testid=set-u_max]")
    wait_until(
        lambda: "OUT_OF_RANGE" in page.inner_text("[data-testid=answer-u_max]"), timeout=10, what="the refusal of u_max"
    )
    st = json.loads(pendulum("status", "--port", sim.port, "--json").stdout)
    assert st["state"] == "RUNNING", st
    got = pendulum("get", "--port", sim.port, "k_x", "u_max").stdout
    assert "-60" in got and "30" in got

    # a log from the browser, then the screenshot the docs show (non-blank chart, the state in words)
    page.click("#log-start")
    wait_until(lambda: "recording" in page.inner_text("[data-testid=log-status]"), timeout=10, what="log start")
    page.wait_for_timeout(1500)
    shot = page.screenshot(path=str(tmp_path / "dashboard.png"))
    box = page.locator("#chart-theta canvas").bounding_box()
    assert box is not None
    assert (
        _distinct_colours(
            shot, (int(box["x"]), int(box["y"]), int(box["x"] + box["width"]), int(box["y"] + box["height"]))
        )
        > 20
    )
    page.click("#log-stop")
    wait_until(lambda: "saved" in page.inner_text("[data-testid=log-status]"), timeout=10, what="log saved")
    wait_until(
        lambda: page.evaluate("document.querySelector('[data-testid=log-plot]').naturalWidth") > 0,
        timeout=30,
        what="the log's plot",
    )

    # STOP, from the fixed button: the board brakes and latches STOP_REQUESTED, and the page says so
    page.click("[data-testid=stop]")
    wait_until(lambda: page.inner_text("[data-testid=state]") == "FAULT", timeout=10, what="FAULT in the page")
    assert "STOP_REQUESTED" in page.inner_text("[data-testid=fault]")
    events = page.inner_text("[data-testid=events]")
    assert "SET_PARAM k_x" in events and "STOP" in events
    assert not errors, errors
