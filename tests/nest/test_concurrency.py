"""Against a real `harvester nest serve` process: 100 robots claim one tag at the same moment
and exactly one gets it; the answers agree on who."""

from __future__ import annotations

import asyncio
import sqlite3

import httpx
import pytest

from nest_helpers import Tokens, make_db


@pytest.mark.slow
def test_100_concurrent_claims_of_one_tag_have_exactly_one_winner(tmp_path, server_factory):
    tokens = make_db(tmp_path / "nest.db", n_robots=100)
    server = server_factory(tokens.path)
    r = httpx.post(server.url + "/api/v1/runs", json={"name": "race", "rate_pheromone_decay": 0.05},
                   headers=Tokens.auth(tokens.operator))
    assert r.status_code == 201, r.text

    async def race():
        limits = httpx.Limits(max_connections=200, max_keepalive_connections=200)
        async with httpx.AsyncClient(base_url=server.url, limits=limits, timeout=60) as client:
            # Every robot opens its connection first, so the claims really arrive together.
            await asyncio.gather(*(client.get("/api/v1/whoami", headers=Tokens.auth(t))
                                   for t in tokens.robots.values()))
            start = asyncio.Event()

            async def claim(name, token):
                await start.wait()
                return name, await client.post(f"/api/v1/runs/race/robots/{name}/claims",
                                               json={"tag": "T-1", "request_id": f"{name}-1", "x": 0.0, "y": 0.0},
                                               headers=Tokens.auth(token))
            tasks = [asyncio.create_task(claim(n, t)) for n, t in tokens.robots.items()]
            await asyncio.sleep(0.2)
            start.set()
            return await asyncio.gather(*tasks)

    results = asyncio.run(race())
    statuses = [resp.status_code for _, resp in results]
    assert sorted(set(statuses)) == [200, 409] and statuses.count(200) == 1, statuses
    (winner,) = [name for name, resp in results if resp.status_code == 200]
    assert all(resp.json()["robot"] == winner for _, resp in results)
    assert all(resp.json()["granted"] is False for _, resp in results if resp.status_code == 409)
    conn = sqlite3.connect(tokens.path)
    assert conn.execute("SELECT robot FROM claims WHERE tag = 'T-1'").fetchall() == [(winner,)]
    assert conn.execute("SELECT COUNT(*), SUM(granted) FROM claim_requests").fetchone() == (100, 1)
