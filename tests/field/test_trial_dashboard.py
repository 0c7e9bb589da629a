"""The dashboard stays right live during a 6-robot virtual trial, in a real headless Chromium:
each robot's pheromone count follows what the nest holds, without a reload."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from host.field.trial import Trial, TrialOptions
from host.plan.layout import make_plan
from host.robot.nest_client import tls_context

pytestmark = pytest.mark.slow


def test_per_robot_pheromone_counts_follow_the_nest_during_a_trial(tmp_path, browser_page):
    started, page_live = threading.Event(), threading.Event()
    box = {}

    def on_start(trial):
        box["trial"] = trial
        started.set()
        page_live.wait(60)  # the robots start once the page shows the run live

    options = TrialOptions(robots=6, plan=make_plan("clustered", 8), seed=8, minutes=8.0, out=tmp_path,
                           speed=20.0, progress=False, prediction_runs=5, on_start=on_start)
    def run():
        try:
            box["record"] = Trial(options).run()
        except BaseException as exc:
            box["error"] = exc
            raise
    runner = threading.Thread(target=run, daemon=True)
    runner.start()
    assert started.wait(120)
    trial = box["trial"]
    page = browser_page
    page.goto(trial.dashboard)
    from playwright.sync_api import expect  # retries in its own world: the dashboard's CSP forbids eval

    expect(page.locator("#connection")).to_have_text("live", timeout=30_000)
    page_live.set()

    state_url = f"{trial.url}/api/v1/runs/{trial.run_name}/state"
    auth = {"Authorization": f"Bearer {trial.tokens['viewer']}"}
    matched = None
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline and runner.is_alive():
        try:
            state = httpx.get(state_url, headers=auth, timeout=5, verify=tls_context()).json()
        except httpx.HTTPError:
            break
        server = {r["name"]: r["pheromones"] for r in state["robots"]}
        rows = page.locator("#robot-table tr[data-robot]")
        shown = {rows.nth(k).get_attribute("data-robot"): int(rows.nth(k).locator("td").last.inner_text())
                 for k in range(rows.count())}
        if sum(server.values()) >= 1 and shown == server:  # laid after the page loaded
            matched = server
            break
        time.sleep(0.3)
    trial.clock.speed = None  # what is left of the trial is not watched: as fast as it goes
    runner.join(600)
    assert "error" not in box, box.get("error")
    assert matched is not None, "the dashboard's pheromone counts never caught up with the nest's"
    assert len(matched) == 6
    assert box["record"]["pheromones_laid"] >= sum(matched.values())
