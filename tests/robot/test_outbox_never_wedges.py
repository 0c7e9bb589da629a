"""The outbox never wedges: a record that can never be delivered is set aside, the rest flows.

One queued pose with a NaN (`robot --virtual --speed nan`) used to make every flush() raise,
for ever, even after a restart; a batch of good poses and one outside the arena was refused whole."""

import json
import logging
import math
import sqlite3

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host.robot.nest_client import NestClient, Outbox, invalid


def _client(server, tmp_path, robot="r1", **kw):
    return NestClient(server.url, server.robots[robot], tmp_path / f"{robot}-outbox.sqlite", timeout=10.0, **kw)


def _track(server):
    return next(r for r in server.state()["robots"] if r["name"] == "r1")["track"]


def test_a_nan_pose_is_set_aside_not_queued_and_everything_else_flows(nest_server, tmp_path, caplog):
    nest_server.start_run()
    client = _client(nest_server, tmp_path)
    client.connect()
    with caplog.at_level(logging.ERROR, logger="host.robot.nest_client"):
        client.pose(0.0, float("nan"), 0.0, 0.0, "search")
        client.pose(0.5, float("inf"), 0.0, 0.0, "search")
        assert client.claim("T001", float("nan"), 0.1) is None
    assert "not queued" in caplog.text and len(client.outbox) == 0
    client.pose(1.0, 0.1, 0.1, 0.0, "search")
    assert client.flush() == 1 and len(client.outbox) == 0
    aside = client.outbox.set_aside()
    assert [r["kind"] for r in aside] == ["pose", "pose", "claim"] and {r["status"] for r in aside} == {0}
    assert "finite" in aside[0]["answer"]["detail"]
    assert _track(nest_server) == [[0.1, 0.1]]
    client.close()


def _poison(path, body, kind="pose"):
    """What an older version queued: a record the server can never take, at the head."""
    Outbox(path).close()
    db = sqlite3.connect(path)
    db.execute("INSERT INTO outbox (kind, run, body, queued_at) VALUES (?, NULL, ?, 0)", (kind, json.dumps(body)))
    db.commit()
    db.close()


def test_a_poisoned_outbox_from_before_drains_after_a_restart(nest_server, tmp_path):
    nest_server.start_run()
    path = tmp_path / "r1-outbox.sqlite"
    _poison(path, {"seq": 0, "t": 0.0, "x": float("nan"), "y": 0.0, "heading_deg": 0.0, "state": "search"})
    client = _client(nest_server, tmp_path)
    client.outbox.next_counter("pose")
    for i in range(5):
        client.pose(float(i), 0.1 * i, 0.0, 0.0, "search")
    assert len(client.outbox) == 6
    assert client.flush() == 5 and len(client.outbox) == 0  # used to raise ValueError on every try
    assert len(_track(nest_server)) == 5 and len(client.outbox.set_aside()) == 1
    client.close()


def test_a_batch_with_a_pose_outside_the_arena_delivers_the_others(nest_server, tmp_path):
    nest_server.start_run()  # arena 10 × 10 m
    client = _client(nest_server, tmp_path)
    client.connect()
    for i in range(40):
        client.pose(float(i), 7.0 if i == 17 else 0.01 * i, 0.0, 0.0, "search")
    assert client.flush() == 40 and len(client.outbox) == 0
    assert len(_track(nest_server)) == 39
    (aside,) = client.outbox.set_aside()
    assert aside["status"] == 422 and aside["body"]["seq"] == 17 and "outside the arena" in aside["answer"]["detail"]
    client.close()


class Refuses(httpx.HTTPTransport):
    """A server that refuses some telemetry with a status, whole batches included."""

    def __init__(self, status, when):
        super().__init__()
        self.status, self.when, self.calls = status, when, 0

    def handle_request(self, request):
        if request.url.path.endswith("/telemetry"):
            self.calls += 1
            poses = json.loads(request.content).get("poses", [])
            if any(self.when(p) for p in poses):
                return httpx.Response(self.status, json={"detail": "refused"})
        return super().handle_request(request)


def test_a_batch_refused_whole_is_sent_again_one_by_one(nest_server, tmp_path):
    nest_server.start_run()
    client = _client(nest_server, tmp_path, transport=Refuses(422, lambda p: p["seq"] == 5))
    client.connect()
    for i in range(10):
        client.pose(float(i), 0.01 * i, 0.0, 0.0, "search")
    assert client.flush() == 10 and len(client.outbox) == 0
    assert len(_track(nest_server)) == 9
    assert [r["body"]["seq"] for r in client.outbox.set_aside()] == [5]
    client.close()


def test_429_waits_like_an_outage_and_loses_nothing(nest_server, tmp_path):
    nest_server.start_run()
    transport = Refuses(429, lambda p: True)
    client = _client(nest_server, tmp_path, transport=transport)
    client.connect()
    client.pose(0.0, 0.0, 0.0, 0.0, "search")
    assert client.flush() == 0 and len(client.outbox) == 1 and not client.outbox.set_aside()
    transport.when = lambda p: False
    assert client.flush(force=True) == 1 and len(client.outbox) == 0
    client.close()


_floats = st.one_of(st.floats(), st.floats(-6, 6))
_pose = st.tuples(_floats, _floats, _floats, _floats,
                  st.one_of(st.sampled_from(["search", "travel", "return"]), st.text(max_size=8)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(poses=st.lists(_pose, max_size=30))
def test_any_sequence_of_poses_drains_completely(nest_server, tmp_path_factory, poses):
    """Whatever the robot's numbers, one flush empties the outbox: every pose is either stored
    by the server or set aside, never stuck."""
    runs = nest_server.api("GET", "/runs", nest_server.operator).json()
    if not any(r["status"] == "running" for r in runs):
        nest_server.start_run()
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path_factory.mktemp("o") / "o.sqlite",
                        timeout=10.0)
    client.connect()
    for t, x, y, h, state in poses:
        client.pose(t, x, y, h, state)
    queued = len(client.outbox)
    assert client.flush() == queued and len(client.outbox) == 0
    valid = [p for p in poses if all(map(math.isfinite, p[:4])) and p[4] in ("search", "travel", "return")
             and abs(round(p[1], 4)) <= 1e4 and abs(round(p[2], 4)) <= 1e4]  # the API's Metres
    inside = [p for p in valid if abs(round(p[1], 4)) <= 5 and abs(round(p[2], 4)) <= 5]
    assert queued == len(valid)
    assert len(client.outbox.set_aside()) == len(poses) - len(inside)
    client.close()


@pytest.mark.parametrize("kind,body", [
    ("pose", {"seq": 0, "x": 0, "y": 0, "heading_deg": 0, "state": "search", "t": float("nan")}),
    ("event", {"seq": 0, "kind": "note", "data": {"v": float("inf")}}),
    ("claim", {"tag": "T\ud800", "request_id": "a", "x": 0, "y": 0}),
    ("pheromone", {"x": 0, "y": 0, "count": 0, "request_id": "a"}),
    ("nonsense", {})])
def test_records_are_checked_with_the_servers_models(kind, body):
    assert invalid(kind, body)
