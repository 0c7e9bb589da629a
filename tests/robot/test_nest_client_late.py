"""The robot's records made before a run's stop reach the run when a gap in the network delays
them past it; those made after the stop are refused (409) and set aside. The real nest app on
loopback and the real client share one fake clock (conftest's timed_nest)."""

from __future__ import annotations

import json
import math
import sqlite3

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host.nest.models import MAX_AGE_S
from host.robot.nest_client import NestClient, Outbox


def _client(server, tmp_path, now, robot="r1"):
    return NestClient(server.url, server.robots[robot], tmp_path / f"{robot}.sqlite", timeout=10.0,
                      clock=lambda: now[0])


def _rows(server, sql):
    with sqlite3.connect(server.db_path) as conn:
        return conn.execute(sql).fetchall()


def test_records_made_before_the_stop_and_sent_after_it_are_stored_later_ones_refused(timed_nest, tmp_path):
    server, now = timed_nest
    server.start_run()
    client = _client(server, tmp_path, now)
    client.connect()
    server.stop()  # the robot's Wi-Fi drops near the end of the run
    now[0] = 10.0
    client.pose(10.0, 0.5, 0.5, 90.0, "search")
    assert client.claim("T1", 0.5, 0.5) is None  # queued
    client.event(10.0, "find", {"tag": "T1", "count": 2})
    client.lay_pheromone(0.5, 0.5, 2)
    now[0] = 20.0
    server.start()
    assert server.api("POST", "/runs/t1/stop", server.operator).json()["status"] == "stopped"
    now[0] = 25.0  # after the stop, and the link is back
    client.pose(25.0, 0.6, 0.5, 90.0, "return")
    late = client.claim("T2", 0.6, 0.5)  # this flush delivers everything, oldest first
    assert late is not None and late.granted is False and late.robot is None
    assert len(client.outbox) == 0
    assert client.claims[0].granted and client.claims[0].tick == 20.0  # T1, read at 10 s: tick 20
    # made at 10 s: stored at the tick it was made at
    assert _rows(server, "SELECT seq, tick FROM poses") == [(0, 20.0)]
    assert _rows(server, "SELECT tag, robot, tick FROM claims") == [("T1", "r1", 20.0)]
    assert _rows(server, "SELECT kind, tick FROM events") == [("find", 20.0)]
    assert _rows(server, "SELECT count, laid_tick FROM pheromones") == [(2, 20.0)]
    # made at 25 s: refused, kept in the settled log with the nest's reason
    refused = client.outbox.set_aside()
    assert [(r["kind"], r["status"]) for r in refused] == [("pose", 409), ("claim", 409)]
    assert all("is stopped" in r["answer"]["detail"] for r in refused)
    assert refused[1]["answer"].get("granted") is None  # not an "already read": a loss
    client.close()


def test_a_batch_straddling_the_stop_keeps_what_was_made_before_it(timed_nest, tmp_path):
    server, now = timed_nest
    server.start_run()
    client = _client(server, tmp_path, now)
    client.connect()
    for i in range(6):  # poses at 0, 2, …, 10 s; the run stops at 5 s
        now[0] = 2.0 * i
        client.pose(now[0], 0.1 * i, 0.0, 0.0, "search")
        if i == 2:
            now[0] = 5.0
            server.api("POST", "/runs/t1/stop", server.operator)
    now[0] = 12.0
    assert client.flush() == 6 and len(client.outbox) == 0
    assert _rows(server, "SELECT seq, tick FROM poses ORDER BY seq") == [(0, 0.0), (1, 4.0), (2, 8.0)]
    refused = client.outbox.set_aside()
    assert [(r["body"]["seq"], r["status"]) for r in refused] == [(3, 409), (4, 409), (5, 409)]
    client.close()


def test_after_the_stop_the_robot_that_read_a_tag_first_gets_it_whichever_outbox_drains_first(timed_nest, tmp_path):
    server, now = timed_nest
    server.start_run()
    r1, r2 = _client(server, tmp_path, now, "r1"), _client(server, tmp_path, now, "r2")
    r1.connect(), r2.connect()
    server.stop()
    now[0] = 3.0
    r1.claim("T9", 1.0, 1.0)  # r1 reads T9 first
    now[0] = 4.0
    r2.claim("T9", 1.0, 1.0)
    now[0] = 6.0
    server.start()
    server.api("POST", "/runs/t1/stop", server.operator)
    now[0] = 8.0
    assert r2.flush(force=True) == 1 and r2.claims[-1].granted  # granted after the stop …
    assert r1.flush(force=True) == 1 and r1.claims[-1].granted  # … until the earlier read came in
    assert _rows(server, "SELECT tag, robot, tick FROM claims") == [("T9", "r1", 6.0)]
    r1.close(), r2.close()


def test_an_outbox_from_before_ages_still_delivers_its_records_as_made_on_arrival(timed_nest, tmp_path):
    server, now = timed_nest
    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as db:  # the outbox table as it was, with one pose in it
        db.execute("CREATE TABLE outbox (id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT NOT NULL, run TEXT,"
                   " body TEXT NOT NULL, queued_at REAL NOT NULL)")
        db.execute("INSERT INTO outbox (kind, run, body, queued_at) VALUES ('pose', 't1', ?, 0)",
                   (json.dumps({"seq": 0, "t": 1.0, "x": 0.0, "y": 0.0, "heading_deg": 0.0, "state": "idle"}),))
    server.start_run()
    now[0] = 3.0
    client = NestClient(server.url, server.robots["r1"], path, timeout=10.0, clock=lambda: now[0])
    assert client.outbox.head(1)[0][4] is None  # made_at: unknown
    assert client.flush() == 1 and client.outbox.set_aside() == []
    assert _rows(server, "SELECT seq, tick FROM poses") == [(0, 6.0)]  # the tick it arrived at
    client.close()


def test_a_record_queued_before_any_run_goes_without_an_age(timed_nest, tmp_path):
    """It joins the run current at its delivery, which began after it was made: as made on arrival."""
    server, now = timed_nest
    client = _client(server, tmp_path, now)
    client.connect()
    client.event(0.0, "strategy", {"hash": "abc"})
    now[0] = 30.0
    server.start_run("t2")
    now[0] = 31.0
    assert client.flush(force=True) == 1 and client.outbox.set_aside() == []
    assert _rows(server, "SELECT kind, tick FROM events") == [("strategy", 2.0)]  # its arrival, 1 s in
    client.close()


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(made=st.floats(-1e12, 1e12), now=st.floats(-1e12, 1e12))
@pytest.mark.slow
def test_the_age_sent_is_never_negative_never_longer_than_the_wait_and_always_valid(tmp_path_factory, made, now):
    """A clock that went back (a reboot) gives age 0; an age is never more than the clock's own
    difference, so a record is never taken as made earlier than it was; the models accept it."""
    from host.nest.models import Pose

    clock = [now]
    client = NestClient("http://127.0.0.1:9", "t", tmp_path_factory.mktemp("o") / "o.sqlite", clock=lambda: clock[0])
    try:
        body = {"seq": 0, "x": 0.0, "y": 0.0, "heading_deg": 0.0, "state": "idle"}
        sent = client._stamped(body, made, "t1")
        age = sent["age_s"]
        assert 0.0 <= age <= MAX_AGE_S and math.isfinite(age)
        assert age <= max(0.0, now - made)
        assert Pose.model_validate(sent).age_s == age
        assert client._stamped(body, None, "t1") == body and client._stamped(body, made, None) == body
    finally:
        client.close()


def test_the_outbox_keeps_when_each_record_was_made(tmp_path):
    ob = Outbox(tmp_path / "o.sqlite")
    ob.put("event", "t1", {"seq": 0, "kind": "note", "data": {}}, 12.5)
    ob.put("event", "t1", {"seq": 1, "kind": "note", "data": {}})
    assert [row[4] for row in ob.head(10)] == [12.5, None]
    ob.close()
