"""The dashboard in a real headless Chromium (Debian's chromium, driven by Playwright): robots
posting telemetry appear and move on the map, a claimed tag shows as collected, a pheromone
is drawn, and the page refuses to show anything without a viewer token."""

from __future__ import annotations

import shutil

import httpx
import pytest

from nest_helpers import Tokens, make_db

pytestmark = pytest.mark.skipif(shutil.which("chromium") is None,
                                reason="Debian's chromium is not installed (tools/setup.sh test installs it as root)")


def post(server, path, token, body):
    r = httpx.post(server.url + path, json=body, headers=Tokens.auth(token), timeout=10)
    assert r.status_code in (200, 201), r.text
    return r.json()


@pytest.mark.slow
def test_robots_appear_move_and_collect_on_the_live_map(tmp_path, server_factory, browser_page):
    tokens = make_db(tmp_path / "nest.db", n_robots=2)
    server = server_factory(tokens.path)
    post(server, "/api/v1/runs", tokens.operator, {"name": "live", "rate_pheromone_decay": 0.001})
    r1, r2 = tokens.robots["r1"], tokens.robots["r2"]
    post(server, "/api/v1/runs/live/robots/r1/telemetry", r1,
         {"poses": [{"seq": 0, "x": 1.0, "y": 1.0, "heading_deg": 0.0, "state": "travel"}]})

    page = browser_page
    # The page runs under its Content-Security-Policy (the waits below use no eval, which it forbids).
    violations = []
    page.on("console", lambda m: violations.append(m.text) if "Content Security Policy" in m.text else None)
    page.goto(f"{server.url}/dashboard#token={tokens.viewer}")
    dot = 'circle.robot[data-robot="r1"]'
    page.wait_for_selector(dot, state="attached", timeout=20_000)
    assert (page.get_attribute(dot, "cx"), page.get_attribute(dot, "cy")) == ("1", "1")
    expect(page.locator("#connection")).to_have_text("live", timeout=20_000)

    # Live updates: r1 moves, r2 appears, both without reloading the page.
    post(server, "/api/v1/runs/live/robots/r1/telemetry", r1,
         {"poses": [{"seq": 1, "x": 2.0, "y": -1.5, "heading_deg": 90.0, "state": "search"}]})
    post(server, "/api/v1/runs/live/robots/r2/telemetry", r2,
         {"poses": [{"seq": 0, "x": -3.0, "y": 0.5, "heading_deg": 180.0, "state": "travel"}]})
    expect(page.locator(dot)).to_have_attribute("cx", "2", timeout=20_000)
    assert page.get_attribute(dot, "cy") == "-1.5"
    assert page.get_attribute('polyline.track[data-robot="r1"]', "points") == "1,1 2,-1.5"
    page.wait_for_selector('circle.robot[data-robot="r2"]', state="attached", timeout=20_000)
    assert page.get_attribute('circle.robot[data-robot="r2"]', "cx") == "-3"
    row = page.inner_text('#robot-table tr[data-robot="r1"]')
    assert "search" in row and "2.00" in row and "-1.50" in row

    # A claimed tag shows as collected; a laid pheromone is drawn; the chart counts the tag.
    post(server, "/api/v1/runs/live/robots/r1/claims", r1, {"tag": "Q7", "request_id": "c1", "x": 2.0, "y": -1.5})
    post(server, "/api/v1/runs/live/robots/r1/pheromones", r1, {"x": 2.0, "y": -1.5, "count": 3, "request_id": "p1"})
    page.wait_for_selector('rect.tag.collected[data-tag="Q7"]', state="attached", timeout=20_000)
    page.wait_for_selector("circle.pheromone", state="attached", timeout=20_000)
    expect(page.locator("#collected-count")).to_have_text("1", timeout=20_000)
    assert float(page.get_attribute('rect.tag.collected[data-tag="Q7"]', "x")) == pytest.approx(2.0, abs=0.1)
    assert page.get_attribute("circle.pheromone", "cx") == "2"

    # A reload rebuilds the same picture from the snapshot.
    page.reload()
    page.wait_for_selector('rect.tag.collected[data-tag="Q7"]', state="attached", timeout=20_000)
    assert page.get_attribute(dot, "cx") == "2"
    assert not violations, violations


@pytest.mark.slow
def test_the_dashboard_shows_nothing_without_a_viewer_token(tmp_path, server_factory, browser_page):
    tokens = make_db(tmp_path / "nest.db", n_robots=1)
    server = server_factory(tokens.path)
    post(server, "/api/v1/runs", tokens.operator, {"name": "closed", "rate_pheromone_decay": 0.001})
    post(server, "/api/v1/runs/closed/robots/r1/telemetry", tokens.robots["r1"],
         {"poses": [{"seq": 0, "x": 1.0, "y": 1.0, "heading_deg": 0.0, "state": "travel"}]})
    page = browser_page
    page.goto(f"{server.url}/dashboard")
    expect(page.locator("#message")).to_contain_text("401", timeout=20_000)
    assert page.query_selector("circle.robot") is None
    page.goto(f"{server.url}/dashboard#token={tokens.robots['r1']}")  # a robot is not a viewer
    page.reload()
    expect(page.locator("#message")).to_contain_text("403", timeout=20_000)
    assert page.query_selector("circle.robot") is None


def expect(locator):
    from playwright.sync_api import expect as playwright_expect  # retries, in its own world: no eval
    return playwright_expect(locator)
