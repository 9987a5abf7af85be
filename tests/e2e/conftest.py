"""Browser tests: the real server (``reachassist serve --demo``, its own process) and Debian's
Chromium driven by Playwright (no ``playwright install``). Screenshots of every page go to
``test-artifacts/screenshots/``."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser, FrameLocator, Page, expect, sync_playwright

from tests.databases import fresh_database
from tests.serving import Server

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "test-artifacts" / "screenshots"
CHROMIUM = "/usr/bin/chromium"
DEMO_EMAIL, DEMO_PASSWORD = "demo.therapist@reachassist.example", "reachassist-demo"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Every browser test runs against the embedded SQLite database (what ``make run`` serves);
    those marked ``both_databases`` (a whole session from the form to its results, the
    e-stop's path) against PostgreSQL too. What differs between the databases below
    the API is tested on both by the API, DB and runtime suites."""
    if "server" in metafunc.fixturenames:
        both = metafunc.definition.get_closest_marker("both_databases") is not None
        dbs = ["sqlite", "postgresql"] if both else ["sqlite"]
        metafunc.parametrize("server", dbs, indirect=True, scope="module")


@pytest.fixture(scope="module")
def server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Server]:
    """The real server on the test's database (``sqlite`` or ``postgresql``)."""
    dist = ROOT / "frontend" / "dist" / "index.html"
    assert dist.exists(), "frontend/dist is not built: make test builds it (npm run build)"
    tmp = tmp_path_factory.mktemp("browser")
    with fresh_database(request.param, tmp) as url:
        env = {
            "DATA_DIR": str(tmp),
            "DATABASE_URL": url,
        }
        s = Server(tmp, env, args=["--demo"])
        try:
            s.wait_healthy()
            yield s
        finally:
            s.stop()


#: how much lower the browser's scheduling priority is than the server's (nice)
BROWSER_NICE = 10


@pytest.fixture(scope="session")
def chromium(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Debian's Chromium, started at a lower priority than the server under test.

    In a clinic the therapist's browser runs on another machine than the service. Here both
    share two cores, and the live view drawn through SwiftShader (no GPU) takes all the CPU it
    is given: the server then answered the viewer's request late and its heartbeats went out
    late (measured: 251 ms without a heartbeat, 413 ms without a worker's beat). At nice 10 the
    browser still has every cycle the server does not use."""
    wrapper = tmp_path_factory.mktemp("chromium") / "chromium"
    wrapper.write_text(f'#!/bin/sh\nexec nice -n {BROWSER_NICE} {CHROMIUM} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


@pytest.fixture(scope="module")
def browser(chromium: str) -> Iterator[Browser]:
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Browser, server: Server) -> Iterator[Page]:
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=server.base)
    pg = ctx.new_page()
    pg.set_default_timeout(20_000)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    try:
        yield pg
    finally:
        ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def viewer_frame(page: Page) -> FrameLocator:
    """The Rerun viewer's own document: the frame it runs in (sandboxed, a process of its own)."""
    return page.frame_locator(".rerun-viewer iframe")


def shot(page: Page, name: str) -> None:
    """A screenshot of the whole page. It waits for the page's next frame: up to a minute, as a
    viewer that has just opened a recording draws through SwiftShader here (no GPU) and holds
    the page's main thread for seconds (how quickly a therapist sees it is measured apart)."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True, timeout=60_000)


def login(page: Page, email: str = DEMO_EMAIL, password: str = DEMO_PASSWORD) -> None:
    page.goto("/login")
    page.get_by_label("E-mail").fill(email)
    page.get_by_label("Password").fill(password)
    page.get_by_role("button", name="Log in").click()
    expect(page).not_to_have_url(re.compile(r"/login"))  # logged in and moved on


def api_headers(server: Server) -> dict[str, str]:
    return server.login(DEMO_EMAIL, DEMO_PASSWORD)


def api(server: Server) -> httpx.Client:
    return httpx.Client(base_url=f"{server.base}/api/v1", headers=api_headers(server), timeout=30)
