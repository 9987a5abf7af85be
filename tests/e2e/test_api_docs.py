"""The API reference (/docs) in real Chromium: Swagger UI from the app's own origin, under the
dashboard's Content-Security-Policy, with nothing fetched from anywhere else."""

from __future__ import annotations

from playwright.sync_api import Page, expect

from tests.e2e.conftest import api_headers, shot
from tests.serving import Server


def test_the_api_reference_loads_offline_from_this_origin_under_its_csp(
    page: Page, server: Server
) -> None:
    asked: list[str] = []
    refused: list[str] = []
    page.on("request", lambda r: asked.append(r.url))
    page.on(
        "console",
        lambda m: refused.append(m.text) if "Content Security Policy" in m.text else None,
    )
    # anything not from this origin would have to come from the network: there is none
    page.route(
        lambda url: not url.startswith(server.base), lambda route: route.abort("blockedbyclient")
    )
    r = page.goto("/docs")
    assert r is not None and r.status == 200
    csp = r.headers["content-security-policy"]
    script_src = next(d for d in csp.split(";") if d.strip().startswith("script-src"))
    assert script_src.split()[1:] == ["'self'"], csp  # no WebAssembly: the viewer runs in its frame
    expect(page.locator(".swagger-ui .info .title")).to_contain_text("ReachAssist")
    # an operation opens, with its responses; "Authorize" takes a token in the page's memory
    page.get_by_text("/api/v1/health", exact=True).first.click()
    expect(page.locator(".responses-wrapper").first).to_be_visible()
    shot(page, "api-docs")
    assert asked and all(u.startswith(server.base) for u in asked), [
        u for u in asked if not u.startswith(server.base)
    ]
    assert refused == []
    stored = page.evaluate("JSON.stringify(Object.keys(localStorage))")
    assert "authorized" not in stored
    assert api_headers(server)  # the service answered the whole while
