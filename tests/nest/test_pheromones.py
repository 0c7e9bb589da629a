"""Pheromone waypoints on the run clock: e^(−λ_pd·t) decay, removal below 0.001, and the
strength-weighted choice (the simulator's weighted_choice), checked statistically."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from host.nest.app import create_app
from nest_helpers import FakeClock, Tokens, make_db, start_run

A = Tokens.auth
LAMBDA = 0.1  # λ_pd per tick: a waypoint lives ln(1000)/0.1 ≈ 69.08 ticks


def lay(client, tokens, x, y, request_id, robot="r1", count=2):
    r = client.post(f"/api/v1/runs/t1/robots/{robot}/pheromones",
                    json={"x": x, "y": y, "count": count, "request_id": request_id},
                    headers=A(tokens.robots[robot]))
    assert r.status_code == 201, r.text
    return r.json()


def live(client, tokens):
    return client.get("/api/v1/runs/t1/pheromones", headers=A(tokens.viewer)).json()["waypoints"]


def choose(client, tokens, robot="r2"):
    r = client.post(f"/api/v1/runs/t1/robots/{robot}/pheromone-choice", json={}, headers=A(tokens.robots[robot]))
    assert r.status_code == 200
    return r.json()["waypoint"]


@pytest.mark.parametrize("tick_seconds", [0.5, 2.0])
def test_strength_decays_on_the_run_clock_and_the_waypoint_goes_below_the_floor(client, tokens, clock,
                                                                                 tick_seconds):
    start_run(client, tokens, rate_pheromone_decay=LAMBDA, tick_seconds=tick_seconds)
    clock.advance_ticks(5, tick_seconds)
    w = lay(client, tokens, 1.0, 1.0, "p1")
    assert w["laid_tick"] == pytest.approx(5) and w["strength"] == 1.0
    for age in (1, 10, 30, 69):
        clock.now = 1_800_000_000.0 + (5 + age) * tick_seconds
        (seen,) = live(client, tokens)
        assert seen["strength"] == pytest.approx(math.exp(-LAMBDA * age), rel=1e-5)
        assert choose(client, tokens)["id"] == w["id"]  # the only one: always chosen while alive
    lifetime = math.log(1000) / LAMBDA
    clock.now = 1_800_000_000.0 + (5 + lifetime + 0.01) * tick_seconds
    assert live(client, tokens) == []
    assert choose(client, tokens) is None
    state = client.get("/api/v1/runs/t1/state", headers=A(tokens.viewer)).json()
    assert state["pheromones"] == []


def test_only_live_waypoints_are_listed_as_older_ones_expire(client, tokens, clock):
    start_run(client, tokens, rate_pheromone_decay=LAMBDA)
    ids = []
    for i in range(4):  # laid 20 ticks apart
        ids.append(lay(client, tokens, 0.1 * i, 0, f"p{i}")["id"])
        clock.advance_ticks(20)
    # now = tick 80: ages 80, 60, 40, 20 → the first (age 80 > 69.08) is gone
    assert [w["id"] for w in live(client, tokens)] == ids[1:]
    clock.advance_ticks(20)  # ages 100, 80, 60, 40
    assert [w["id"] for w in live(client, tokens)] == ids[2:]


@pytest.mark.slow
def test_choice_frequencies_follow_strength(client, tokens, clock):
    """N choices among waypoints of strengths s_i: each count within 4.5 binomial sd of N·s_i/Σs."""
    start_run(client, tokens, rate_pheromone_decay=LAMBDA, seed=42)
    ages = [25, 12, 5, 0]  # at the time of the choices: laid at ticks 0, 13, 20 and 25
    for i, age in enumerate(ages):
        lay(client, tokens, 0.5 * i, 0.5, f"p{i}")
        clock.advance_ticks(age - (ages[i + 1] if i + 1 < len(ages) else 0))
    waypoints = live(client, tokens)
    strengths = {w["id"]: w["strength"] for w in waypoints}
    assert sorted(strengths.values()) == pytest.approx(sorted(math.exp(-LAMBDA * a) for a in ages), rel=1e-5)
    n = 1500
    counts = dict.fromkeys(strengths, 0)
    # Concurrent requests share the writer's commits (sequential ones would each wait for an
    # fsync); the k-th choice's draw depends only on k, so the counts do not depend on the order.
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(16) as pool:
        for chosen in pool.map(lambda _: choose(client, tokens), range(n)):
            counts[chosen["id"]] += 1
    total = sum(strengths.values())
    chi2 = 0.0
    for wid, s in strengths.items():
        p = s / total
        sd = math.sqrt(n * p * (1 - p))
        assert abs(counts[wid] - n * p) <= 4.5 * sd, (wid, counts, p)
        chi2 += (counts[wid] - n * p) ** 2 / (n * p)
    from scipy.stats import chi2 as chi2_dist
    assert chi2_dist.sf(chi2, df=len(ages) - 1) > 1e-4  # and jointly consistent


def test_choices_are_reproducible_from_the_run_seed(tmp_path):
    picks = []
    for attempt in range(2):
        tokens = make_db(tmp_path / f"n{attempt}.db")
        clock = FakeClock()
        with TestClient(create_app(tokens.path, clock=clock)) as c:
            start_run(c, tokens, rate_pheromone_decay=LAMBDA, seed=7)
            for i in range(3):
                lay(c, tokens, 0.2 * i, 0, f"p{i}")
                clock.advance_ticks(3)
            picks.append([choose(c, tokens)["id"] for _ in range(30)])
    assert picks[0] == picks[1]
    assert len(set(picks[0])) > 1  # and it is a random choice, not always the strongest


def test_a_zero_decay_rate_keeps_waypoints_forever(client, tokens, clock):
    start_run(client, tokens, rate_pheromone_decay=0.0)
    w = lay(client, tokens, 1.0, 1.0, "p1")
    clock.advance_ticks(1e6)
    (seen,) = live(client, tokens)
    assert seen["id"] == w["id"] and seen["strength"] == 1.0
