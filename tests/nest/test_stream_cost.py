"""An event stream's poll costs what it returns, not the run's size, and its memory is bounded.

The stream used to re-scan the run's whole pose table every 0.5 s (index (run_id, robot, seq)
plus a temp B-tree: 38-58 ms a poll at 551k poses), and a stream from after_pose=0 read up to
50,000 poses a poll (100 of them took a server from 0.69 to 3.97 GB). The cost here is counted
in SQLite virtual-machine steps, which do not depend on how busy the machine is."""

from __future__ import annotations

import statistics

import pytest

from host.nest import db, store
from nest_helpers import FakeClock, Tokens, make_db

A = Tokens.auth
BIG = 500_000


def poll(conn, now, name, after_pose, after_claim):
    """What one poll of /stream reads (the `changes` of host/nest/app.py's stream)."""
    r = store.get_run(conn, name)
    tick = r.tick(now)
    return (r.to_json(now), tick, store.poses_since(conn, r, after_pose), store.claims_since(conn, r, after_claim),
            [store.waypoint_json(w, r, tick, s) for w, s in store.live_pheromones(conn, r, tick)])


def _steps(conn, fn):
    count = [0]

    def tick():
        count[0] += 1
        return 0
    conn.set_progress_handler(tick, 1)
    try:
        conn.execute("BEGIN")
        result = fn()
        conn.execute("COMMIT")
    finally:
        conn.set_progress_handler(None, 1)
    return count[0], result


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An empty run (stopped) and a running one with 500k poses of 6 robots."""
    tokens = make_db(tmp_path_factory.mktemp("stream") / "nest.db")
    conn = db.connect(tokens.path)
    now = 1_800_000_000.0
    conn.execute("BEGIN")
    store.start_run(conn, now, name="empty", started_by="op", rate_pheromone_decay=0.1)
    store.stop_run(conn, now + 1, "empty")
    big = store.start_run(conn, now + 2, name="big", started_by="op", rate_pheromone_decay=0.1)
    conn.executemany("INSERT INTO poses (run_id, robot, seq, t, tick, x, y, heading_deg, state)"
                     " VALUES (?, ?, ?, NULL, ?, 0.5, 0.5, 0.0, 'search')",
                     ((big.id, f"r{i % 6}", i // 6, i / 6) for i in range(BIG)))
    conn.execute("COMMIT")
    yield tokens, conn, now + 3
    conn.close()


def test_an_idle_dashboards_poll_costs_the_same_on_a_500k_pose_run_as_on_an_empty_one(runs):
    tokens, conn, now = runs
    last = conn.execute("SELECT MAX(id) FROM poses").fetchone()[0]
    empty = [_steps(conn, lambda: poll(conn, now, "empty", 0, 0))[0] for _ in range(3)]
    idle = [_steps(conn, lambda: poll(conn, now, "big", last, 0))[0] for _ in range(3)]
    print(f"VM steps a poll: empty run {statistics.median(empty)}, 500k-pose run {statistics.median(idle)}")
    assert statistics.median(idle) <= 2 * statistics.median(empty)


def test_a_stream_from_the_start_reads_a_bounded_batch(runs):
    tokens, conn, now = runs
    steps, (_, _, poses, _, _) = _steps(conn, lambda: poll(conn, now, "big", 0, 0))
    empty, _ = _steps(conn, lambda: poll(conn, now, "empty", 0, 0))
    last = conn.execute("SELECT MAX(id) FROM poses").fetchone()[0]
    assert len(poses) == store.STREAM_POSES and poses[-1]["id"] == last  # the newest, in order
    assert [p["id"] for p in poses] == sorted(p["id"] for p in poses)
    per_row = (steps - empty) / len(poses)
    print(f"a stream from after_pose=0: {steps} VM steps, {per_row:.0f} a pose returned")
    assert per_row < 100  # the rows it returns, not the 500k it passes over (old: > 500k steps)


def test_the_stream_query_walks_its_index(runs):
    tokens, conn, now = runs
    plan = " ".join(r[3] for r in conn.execute(
        "EXPLAIN QUERY PLAN SELECT id, robot, x, y, heading_deg, state, tick FROM poses"
        " INDEXED BY poses_by_run WHERE run_id = 2 AND id > 0 ORDER BY id DESC LIMIT 1000"))
    assert "poses_by_run" in plan and "TEMP B-TREE" not in plan


def test_each_token_has_a_limit_of_streams_and_the_dashboard_a_csp(tmp_path):
    from fastapi.testclient import TestClient

    from host.nest import app as nest_app
    from host.nest.routes import views
    tokens = make_db(tmp_path / "nest.db")
    with TestClient(nest_app.create_app(tokens.path, clock=FakeClock())) as client:
        client.post("/api/v1/runs", json={"name": "t1", "rate_pheromone_decay": 0.1}, headers=A(tokens.operator))
        nest = client.app.state.nest
        nest.streams[f"viewer:wall"] = views.STREAMS_PER_TOKEN  # as if that many were open
        r = client.get("/api/v1/runs/t1/stream", headers=A(tokens.viewer))
        assert r.status_code == 429 and "already open" in r.json()["detail"]
        nest.streams.clear()
        with client.stream("GET", "/api/v1/runs/t1/stream", headers=A(tokens.viewer)) as r:
            assert r.status_code == 200
            assert nest.streams == {"viewer:wall": 1}
        page = client.get("/dashboard")
        csp = page.headers["content-security-policy"]
        assert "script-src 'self'" in csp and "default-src 'none'" in csp and "unsafe" not in csp
