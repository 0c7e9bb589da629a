"""Crash safety: a server killed with SIGKILL in the middle of a write load, then restarted on
the same file, has every write it acknowledged (telemetry, claims, pheromones)."""

from __future__ import annotations

import asyncio
import sqlite3
import time

import httpx
import pytest

from nest_helpers import Tokens, make_db

ROBOTS = 16
BATCH = 5


@pytest.mark.slow
def test_every_acknowledged_write_survives_sigkill(tmp_path, server_factory):
    tokens = make_db(tmp_path / "nest.db", n_robots=ROBOTS)
    server = server_factory(tokens.path)
    assert httpx.post(server.url + "/api/v1/runs", json={"name": "crash", "rate_pheromone_decay": 0.01},
                      headers=Tokens.auth(tokens.operator)).status_code == 201
    acked = {"poses": set(), "claims": set(), "pheromones": set()}
    sent = {"poses": 0}

    async def robot(client, name, token, stop_at):
        h = Tokens.auth(token)
        seq, n = 0, 0
        while time.monotonic() < stop_at:
            try:
                poses = [{"seq": seq + i, "x": 0.01 * i, "y": 0.0, "heading_deg": 0.0, "state": "search"}
                         for i in range(BATCH)]
                sent["poses"] += BATCH
                r = await client.post(f"/api/v1/runs/crash/robots/{name}/telemetry", json={"poses": poses}, headers=h)
                if r.status_code == 200:
                    acked["poses"].update((name, seq + i) for i in range(BATCH))
                seq += BATCH
                n += 1
                if n % 3 == 0:
                    tag = f"{name}-{n}"
                    r = await client.post(f"/api/v1/runs/crash/robots/{name}/claims",
                                          json={"tag": tag, "request_id": tag, "x": 0, "y": 0}, headers=h)
                    if r.status_code == 200:
                        acked["claims"].add(tag)
                    r = await client.post(f"/api/v1/runs/crash/robots/{name}/pheromones",
                                          json={"x": 0.5, "y": 0.5, "count": 2, "request_id": tag}, headers=h)
                    if r.status_code == 201:
                        acked["pheromones"].add((name, tag))
            except httpx.HTTPError:  # the server died under us: that request was not acknowledged
                return

    async def load():
        async with httpx.AsyncClient(base_url=server.url, timeout=10) as client:
            stop_at = time.monotonic() + 30
            tasks = [asyncio.create_task(robot(client, n, t, stop_at)) for n, t in tokens.robots.items()]
            # Kill the server while the writes are in flight, once a good number are acknowledged.
            while len(acked["poses"]) < 2000 and time.monotonic() < stop_at:
                await asyncio.sleep(0.05)
            server.kill()
            await asyncio.gather(*tasks)

    asyncio.run(load())
    assert len(acked["poses"]) >= 2000 and acked["claims"] and acked["pheromones"]
    assert sent["poses"] > len(acked["poses"])  # some were in flight when it died

    conn = sqlite3.connect(tokens.path)
    assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    conn.close()
    restarted = server_factory(tokens.path)  # recovers the WAL on open
    conn = sqlite3.connect(tokens.path)
    stored = set(conn.execute("SELECT robot, seq FROM poses"))
    assert acked["poses"] <= stored, f"{len(acked['poses'] - stored)} acknowledged poses lost"
    assert acked["claims"] <= {t for (t,) in conn.execute("SELECT tag FROM claims")}
    assert acked["pheromones"] <= set(conn.execute("SELECT robot, request_id FROM pheromones"))
    # and the restarted server serves them
    state = httpx.get(restarted.url + "/api/v1/runs/crash/state?track=0", headers=Tokens.auth(tokens.viewer)).json()
    assert len(state["tags"]) >= len(acked["claims"])
