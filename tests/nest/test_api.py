"""Every endpoint of the nest's API, with every refusal: 401, 403, 404, 409, 413, 422."""

from __future__ import annotations

import pytest

from harvester_common.params import NAMES, parameter_hash, as_vector

from nest_helpers import Tokens, start_run

A = Tokens.auth
POSE = {"seq": 0, "t": 1.5, "x": 0.5, "y": -0.25, "heading_deg": 90.0, "state": "search"}


def test_health_needs_no_token_and_reports_the_schema(client):
    r = client.get("/api/v1/health")
    assert r.status_code == 200
    from host.nest import db
    assert r.json()["status"] == "ok" and r.json()["schema_version"] == db.SCHEMA_VERSION == 3


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer nope"}, {"Authorization": "Basic eDp5"}])
def test_requests_without_a_valid_token_get_401(client, tokens, headers):
    start_run(client, tokens)
    for method, path, body in [("get", "/api/v1/whoami", None), ("get", "/api/v1/runs/current", None),
                               ("post", "/api/v1/runs", {"name": "x", "rate_pheromone_decay": 0.1}),
                               ("post", "/api/v1/runs/t1/robots/r1/telemetry", {"poses": [POSE]}),
                               ("post", "/api/v1/runs/t1/robots/r1/claims",
                                {"tag": "1", "request_id": "a", "x": 0, "y": 0}),
                               ("get", "/api/v1/runs/t1/state", None)]:
        r = client.request(method, path, json=body, headers=headers)
        assert r.status_code == 401, (path, r.text)
        assert r.headers["www-authenticate"] == "Bearer"


@pytest.mark.parametrize("caller", ["r1", "r2", "op", "wall", "none", "unknown"])
def test_the_telemetry_fast_path_and_the_routes_share_one_robot_self_check(client, tokens, caller):
    """Telemetry is answered by host.nest.fastpath, pheromone-choice by its FastAPI route: a
    caller writing as robot r1 gets the same status and reason from both."""
    start_run(client, tokens)
    token = {"op": tokens.operator, "wall": tokens.viewer, "unknown": "nope", **tokens.robots}.get(caller)
    headers = A(token) if token else {}
    fast = client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [POSE]}, headers=headers)
    route = client.post("/api/v1/runs/t1/robots/r1/pheromone-choice", headers=headers)
    assert fast.status_code == route.status_code == {"r1": 200, "none": 401, "unknown": 401}.get(caller, 403)
    if fast.status_code != 200:
        assert fast.json()["detail"] == route.json()["detail"]


def test_whoami_names_the_token_and_its_role(client, tokens):
    assert client.get("/api/v1/whoami", headers=A(tokens.robots["r2"])).json() == {"name": "r2", "role": "robot"}
    assert client.get("/api/v1/whoami", headers=A(tokens.operator)).json() == {"name": "op", "role": "operator"}


def test_a_revoked_token_is_refused(tokens, clock):
    from fastapi.testclient import TestClient

    from host.nest import app as nest_app, db, principals
    conn = db.connect(tokens.path)
    principals.revoke(conn, "r3")
    conn.close()
    with TestClient(nest_app.create_app(tokens.path, clock=clock)) as c:
        assert c.get("/api/v1/whoami", headers=A(tokens.robots["r3"])).status_code == 401
        assert c.get("/api/v1/whoami", headers=A(tokens.robots["r2"])).status_code == 200


def test_operator_adds_a_robot_whose_token_works_once_shown(client, tokens):
    r = client.post("/api/v1/robots", json={"name": "scout-7"}, headers=A(tokens.operator))
    assert r.status_code == 201
    body = r.json()
    assert body["name"] == "scout-7" and body["role"] == "robot" and len(body["token"]) >= 40
    assert client.get("/api/v1/whoami", headers=A(body["token"])).json()["name"] == "scout-7"
    listed = client.get("/api/v1/robots", headers=A(tokens.viewer)).json()
    assert [x["name"] for x in listed] == ["r1", "r2", "r3", "scout-7"]
    assert all("token" not in x for x in listed)
    again = client.post("/api/v1/robots", json={"name": "scout-7"}, headers=A(tokens.operator))
    assert again.status_code == 409


def test_only_the_operator_adds_robots_and_starts_or_stops_runs(client, tokens):
    for who in (tokens.viewer, tokens.robots["r1"]):
        assert client.post("/api/v1/robots", json={"name": "x"}, headers=A(who)).status_code == 403
        assert client.post("/api/v1/runs", json={"name": "x", "rate_pheromone_decay": 0.1},
                           headers=A(who)).status_code == 403
    start_run(client, tokens)
    assert client.post("/api/v1/runs/t1/stop", headers=A(tokens.robots["r1"])).status_code == 403
    assert client.post("/api/v1/runs/t1/stop", headers=A(tokens.viewer)).status_code == 403


def test_a_run_starts_stops_and_keeps_its_clock(client, tokens, clock):
    params = {n: 0.5 for n in NAMES}
    run = start_run(client, tokens, "trial-1", distribution="powerlaw", parameters=params,
                    rate_pheromone_decay=None, arena={"width_m": 6, "height_m": 4}, seed=9)
    assert run["status"] == "running" and run["tick"] == 0
    assert run["rate_pheromone_decay"] == 0.5  # the strategy's λ_pd
    assert run["parameter_hash"] == parameter_hash(as_vector(params))
    clock.advance_ticks(10)
    cur = client.get("/api/v1/runs/current", headers=A(tokens.robots["r1"])).json()
    assert cur["name"] == "trial-1" and cur["tick"] == pytest.approx(10)
    stopped = client.post("/api/v1/runs/trial-1/stop", headers=A(tokens.operator))
    assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
    clock.advance_ticks(10)
    assert client.get("/api/v1/runs/trial-1", headers=A(tokens.robots["r1"])).json()["tick"] == pytest.approx(10)
    assert client.get("/api/v1/runs/current", headers=A(tokens.robots["r1"])).status_code == 404
    assert client.post("/api/v1/runs/trial-1/stop", headers=A(tokens.operator)).status_code == 409
    listed = client.get("/api/v1/runs", headers=A(tokens.viewer)).json()
    assert [r["name"] for r in listed] == ["trial-1"]


def test_run_conflicts_and_unknown_runs(client, tokens):
    start_run(client, tokens, "a")
    second = client.post("/api/v1/runs", json={"name": "b", "rate_pheromone_decay": 0.1}, headers=A(tokens.operator))
    assert second.status_code == 409 and "still running" in second.json()["detail"]
    client.post("/api/v1/runs/a/stop", headers=A(tokens.operator))
    again = client.post("/api/v1/runs", json={"name": "a", "rate_pheromone_decay": 0.1}, headers=A(tokens.operator))
    assert again.status_code == 409 and "already exists" in again.json()["detail"]
    for path in ("/api/v1/runs/nope", "/api/v1/runs/nope/state", "/api/v1/runs/nope/pheromones"):
        assert client.get(path, headers=A(tokens.operator)).status_code == 404, path
    assert client.post("/api/v1/runs/nope/stop", headers=A(tokens.operator)).status_code == 404
    assert client.post("/api/v1/runs/nope/robots/r1/telemetry", json={"poses": [POSE]},
                       headers=A(tokens.robots["r1"])).status_code == 404


@pytest.mark.parametrize("body, words", [
    ({"name": "bad name!", "rate_pheromone_decay": 0.1}, "name"),
    ({"name": "x"}, "rate_pheromone_decay"),
    ({"name": "x", "rate_pheromone_decay": -1}, "rate_pheromone_decay"),
    ({"name": "x", "parameters": {"probability_switch_to_search": 0.1}}, "missing"),
    ({"name": "x", "parameters": {**{n: 0.5 for n in NAMES}, "probability_switch_to_search": 3}}, "outside"),
    ({"name": "x", "parameters": {n: 0.5 for n in NAMES}, "rate_pheromone_decay": 0.2}, "disagrees"),
    ({"name": "x", "rate_pheromone_decay": 0.1, "arena": {"width_m": 0, "height_m": 4}}, "width_m"),
    ({"name": "x", "rate_pheromone_decay": 0.1, "surprise": 1}, "surprise"),
])
def test_bad_runs_get_422_saying_why(client, tokens, body, words):
    r = client.post("/api/v1/runs", json=body, headers=A(tokens.operator))
    assert r.status_code == 422, r.text
    assert words in r.text


def test_robots_write_only_as_themselves(client, tokens):
    start_run(client, tokens)
    r = client.post("/api/v1/runs/t1/robots/r2/telemetry", json={"poses": [POSE]}, headers=A(tokens.robots["r1"]))
    assert r.status_code == 403 and "cannot write as robot r2" in r.json()["detail"]
    for who in (tokens.operator, tokens.viewer):
        assert client.post("/api/v1/runs/t1/robots/r1/claims", json={"tag": "1", "request_id": "a", "x": 0, "y": 0},
                           headers=A(who)).status_code == 403
    assert client.post("/api/v1/runs/t1/robots/r2/pheromones",
                       json={"x": 0, "y": 0, "count": 1, "request_id": "p"},
                       headers=A(tokens.robots["r1"])).status_code == 403
    assert client.post("/api/v1/runs/t1/robots/r2/pheromone-choice", json={},
                       headers=A(tokens.robots["r1"])).status_code == 403


def test_telemetry_is_stored_and_retries_are_not_duplicated(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(4)
    batch = {"poses": [POSE, {**POSE, "seq": 1, "x": 1.0}],
             "events": [{"seq": 0, "kind": "find", "data": {"tag": "9", "count": 2}}]}
    h = A(tokens.robots["r1"])
    first = client.post("/api/v1/runs/t1/robots/r1/telemetry", json=batch, headers=h).json()
    assert first == {"poses_stored": 2, "poses_duplicate": 0, "events_stored": 1, "events_duplicate": 0,
                     "tick": 4.0, "rejected": []}
    retry = client.post("/api/v1/runs/t1/robots/r1/telemetry", json=batch, headers=h).json()
    assert (retry["poses_stored"], retry["poses_duplicate"], retry["events_duplicate"]) == (0, 2, 1)
    state = client.get("/api/v1/runs/t1/state", headers=A(tokens.viewer)).json()
    (robot,) = state["robots"]
    assert robot["name"] == "r1" and robot["x"] == 1.0 and robot["track"] == [[0.5, -0.25], [1.0, -0.25]]


@pytest.mark.parametrize("pose_change, words", [
    ({"heading_deg": 360.5}, "heading_deg"),
    ({"heading_deg": -0.1}, "heading_deg"),
    ({"state": "dancing"}, "state"),
    ({"x": "NaN"}, "x"),
    ({"seq": -1}, "seq"),
])
def test_bad_telemetry_gets_422(client, tokens, pose_change, words):
    start_run(client, tokens)
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [{**POSE, **pose_change}]},
                    headers=A(tokens.robots["r1"]))
    assert r.status_code == 422, r.text
    assert words in r.text


@pytest.mark.parametrize("pose_change", [{"x": 5.5}, {"y": -5.01}])
def test_a_pose_outside_the_arena_is_rejected_and_the_rest_of_its_batch_stored(client, tokens, pose_change):
    start_run(client, tokens)
    batch = {"poses": [{**POSE, "seq": i} for i in range(599)] + [{**POSE, "seq": 599, **pose_change}],
             "events": [{"seq": 0, "kind": "note"}]}
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", json=batch, headers=A(tokens.robots["r1"]))
    assert r.status_code == 200, r.text  # was a 422 for the whole batch: 599 good poses lost
    answer = r.json()
    assert (answer["poses_stored"], answer["events_stored"]) == (599, 1)
    (bad,) = answer["rejected"]
    assert (bad["kind"], bad["index"], bad["seq"]) == ("pose", 599, 599) and "outside the arena" in bad["detail"]


def test_telemetry_size_limits(client, tokens):
    start_run(client, tokens)
    h = A(tokens.robots["r1"])
    too_many = {"events": [{"seq": i, "kind": "note"} for i in range(1001)]}  # about 30 KiB
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", json=too_many, headers=h)
    assert r.status_code == 422 and "1000" in r.text
    big_data = {"events": [{"seq": 0, "kind": "note", "data": {"text": "x" * 5000}}]}
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", json=big_data, headers=h)
    assert r.status_code == 422 and "4096 bytes" in r.text
    exactly = {"events": [{"seq": i, "kind": "note"} for i in range(1000)]}
    assert client.post("/api/v1/runs/t1/robots/r1/telemetry", json=exactly, headers=h).json()["events_stored"] == 1000


def test_bodies_over_the_limit_get_413_declared_or_chunked(client, tokens):
    start_run(client, tokens)
    h = A(tokens.robots["r1"])
    big = b'{"poses": [' + b" " * (65 * 1024) + b"]}"
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", content=big, headers={**h, "content-type": "application/json"})
    assert r.status_code == 413 and "limit" in r.json()["detail"]

    def chunks():  # no Content-Length: the limit still holds
        for _ in range(70):
            yield b" " * 1024
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", content=chunks(),
                    headers={**h, "content-type": "application/json"})
    assert r.status_code == 413


def test_writes_to_a_stopped_run_get_409(client, tokens):
    start_run(client, tokens)
    client.post("/api/v1/runs/t1/stop", headers=A(tokens.operator))
    h = A(tokens.robots["r1"])
    assert client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [POSE]}, headers=h).status_code == 409
    assert client.post("/api/v1/runs/t1/robots/r1/claims", json={"tag": "1", "request_id": "a", "x": 0, "y": 0},
                       headers=h).status_code == 409
    assert client.post("/api/v1/runs/t1/robots/r1/pheromones", json={"x": 0, "y": 0, "count": 1, "request_id": "p"},
                       headers=h).status_code == 409
    assert client.post("/api/v1/runs/t1/robots/r1/pheromone-choice", json={}, headers=h).status_code == 409


def test_a_tag_is_read_once_and_a_retry_gets_the_same_answer(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(3)
    claim = {"tag": "QR-17", "request_id": "r1-1", "x": 1.0, "y": 2.0}
    first = client.post("/api/v1/runs/t1/robots/r1/claims", json=claim, headers=A(tokens.robots["r1"]))
    assert first.status_code == 200
    assert first.json() == {"tag": "QR-17", "granted": True, "robot": "r1", "tick": 3.0}
    clock.advance_ticks(3)
    other = client.post("/api/v1/runs/t1/robots/r2/claims", json={**claim, "request_id": "r2-1"},
                        headers=A(tokens.robots["r2"]))
    assert other.status_code == 409
    assert other.json() == {"detail": "tag QR-17 was already read", "tag": "QR-17", "granted": False,
                            "robot": "r1", "tick": 3.0}
    for who, req, status in (("r1", "r1-1", 200), ("r2", "r2-1", 409)):  # retries: same answers
        again = client.post(f"/api/v1/runs/t1/robots/{who}/claims", json={**claim, "request_id": req},
                            headers=A(tokens.robots[who]))
        assert again.status_code == status
    mine_again = client.post("/api/v1/runs/t1/robots/r1/claims", json={**claim, "request_id": "r1-2"},
                             headers=A(tokens.robots["r1"]))
    assert mine_again.status_code == 409  # a later claim, even by the reader, is refused
    reused = client.post("/api/v1/runs/t1/robots/r1/claims", json={**claim, "tag": "QR-18"},
                         headers=A(tokens.robots["r1"]))
    assert reused.status_code == 409 and "was used for tag" in reused.json()["detail"]
    state = client.get("/api/v1/runs/t1/state", headers=A(tokens.viewer)).json()
    assert [t["tag"] for t in state["tags"]] == ["QR-17"] and state["collected"] == [[3.0, 1]]
    # a retry of an answered claim still gets its answer after the run stopped
    client.post("/api/v1/runs/t1/stop", headers=A(tokens.operator))
    assert client.post("/api/v1/runs/t1/robots/r1/claims", json=claim,
                       headers=A(tokens.robots["r1"])).status_code == 200


@pytest.mark.parametrize("claim_change", [{"tag": "has space"}, {"tag": ""}, {"request_id": "x" * 65},
                                          {"x": 100.0}, {"y": None}])
def test_bad_claims_get_422(client, tokens, claim_change):
    start_run(client, tokens)
    claim = {"tag": "1", "request_id": "a", "x": 0.0, "y": 0.0, **claim_change}
    r = client.post("/api/v1/runs/t1/robots/r1/claims", json=claim, headers=A(tokens.robots["r1"]))
    assert r.status_code == 422, r.text


def test_pheromones_are_laid_listed_chosen_and_retry_safe(client, tokens, clock):
    start_run(client, tokens)
    h = A(tokens.robots["r1"])
    none = client.post("/api/v1/runs/t1/robots/r1/pheromone-choice", json={}, headers=h)
    assert none.status_code == 200 and none.json()["waypoint"] is None
    lay = {"x": 1.5, "y": -2.0, "count": 4, "request_id": "p1"}
    r = client.post("/api/v1/runs/t1/robots/r1/pheromones", json=lay, headers=h)
    assert r.status_code == 201
    w = r.json()
    assert (w["x"], w["y"], w["count"], w["strength"], w["laid_tick"]) == (1.5, -2.0, 4, 1.0, 0.0)
    assert client.post("/api/v1/runs/t1/robots/r1/pheromones", json=lay, headers=h).json()["id"] == w["id"]
    assert client.post("/api/v1/runs/t1/robots/r1/pheromones", json={**lay, "x": 0.0},
                       headers=h).status_code == 409
    listed = client.get("/api/v1/runs/t1/pheromones", headers=A(tokens.viewer)).json()
    assert [x["id"] for x in listed["waypoints"]] == [w["id"]]
    chosen = client.post("/api/v1/runs/t1/robots/r1/pheromone-choice", headers=h).json()  # no body is fine
    assert chosen["waypoint"]["id"] == w["id"]
    for bad in ({**lay, "count": 0}, {**lay, "count": 256}, {**lay, "x": 9.0}):
        assert client.post("/api/v1/runs/t1/robots/r1/pheromones", json={**bad, "request_id": "p2"},
                           headers=h).status_code == 422


def test_viewer_endpoints_need_a_viewer_unless_open_view(tokens, clock):
    from fastapi.testclient import TestClient

    from host.nest.app import create_app
    with TestClient(create_app(tokens.path, clock=clock)) as c:
        start_run(c, tokens)
        for path in ("/api/v1/runs", "/api/v1/robots", "/api/v1/runs/t1/state", "/api/v1/runs/t1/pheromones"):
            assert c.get(path).status_code == 401
            assert c.get(path, headers=A(tokens.robots["r1"])).status_code == 403
            assert c.get(path, headers=A(tokens.viewer)).status_code == 200
            assert c.get(path, headers=A(tokens.operator)).status_code == 200
    with TestClient(create_app(tokens.path, clock=clock, open_view=True)) as c:
        assert c.get("/api/v1/runs/t1/state").status_code == 200
        assert c.get("/api/v1/runs").status_code == 200
        assert c.post("/api/v1/runs/t1/stop").status_code == 401  # open view is read-only


def test_the_stream_sends_updates_and_the_dashboard_page_is_served(client, tokens):
    start_run(client, tokens)
    client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [POSE]}, headers=A(tokens.robots["r1"]))
    assert client.get("/api/v1/runs/t1/stream").status_code == 401
    with client.stream("GET", "/api/v1/runs/t1/stream", headers=A(tokens.viewer)) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        lines = []
        for line in r.iter_lines():
            lines.append(line)
            if line.startswith("data:"):
                break
    import json
    update = json.loads(lines[-1][5:])
    assert "event: update" in lines and update["poses"][0]["robot"] == "r1" and update["poses"][0]["x"] == 0.5
    page = client.get("/dashboard")
    assert page.status_code == 200 and "dashboard.js" in page.text
    assert client.get("/static/dashboard.js").status_code == 200


def test_the_openapi_schema_documents_every_endpoint(client):
    schema = client.get("/openapi.json").json()
    paths = schema["paths"]
    for path in ("/api/v1/runs", "/api/v1/runs/{run}/robots/{robot}/claims",
                 "/api/v1/runs/{run}/robots/{robot}/telemetry", "/api/v1/runs/{run}/robots/{robot}/pheromones",
                 "/api/v1/runs/{run}/robots/{robot}/pheromone-choice", "/api/v1/runs/{run}/stream"):
        assert path in paths, path
    assert "HTTPBearer" in schema["components"]["securitySchemes"]
    assert "Telemetry" in schema["components"]["schemas"]


def test_the_committed_openapi_file_is_current(tmp_path):
    """host/nest/openapi.json is what the robot app is written against: regenerate it with
    `python -m host.nest openapi -o host/nest/openapi.json` when the API changes. Compared as a
    contract (endpoints, their statuses and bodies, every model's fields), not byte for byte,
    so another FastAPI release's formatting does not count as a change."""
    import json
    from pathlib import Path

    from host.nest.app import create_app

    def contract(schema):
        paths = {(path, method): (sorted(op.get("responses", {})),
                                  json.dumps(op.get("requestBody", {}).get("content", {}), sort_keys=True))
                 for path, ops in schema["paths"].items() for method, op in ops.items()}
        models = {name: (sorted(m.get("properties", {})), sorted(m.get("required", [])))
                  for name, m in schema["components"]["schemas"].items()}
        return paths, models
    committed = json.loads((Path(__file__).resolve().parents[2] / "host/nest/openapi.json").read_text())
    assert contract(committed) == contract(create_app(tmp_path / "s.db").openapi())



@pytest.mark.parametrize("path, body", [
    ("/api/v1/runs/t1/robots/r1/telemetry", {"poses": [POSE]}),  # the fast path
    ("/api/v1/runs/t1/robots/r1/claims", {"tag": "1", "request_id": "a", "x": 0, "y": 0}),
])
def test_a_database_failure_is_a_503_that_stored_nothing(client, tokens, monkeypatch, path, body):
    import sqlite3

    from host.nest import store
    start_run(client, tokens)

    def broken(*args, **kwargs):
        raise sqlite3.OperationalError("disk I/O error")
    monkeypatch.setattr(store, "add_telemetry", broken)
    monkeypatch.setattr(store, "claim_tag", broken)
    r = client.post(path, json=body, headers=A(tokens.robots["r1"]))
    assert r.status_code == 503 and "retry later" in r.json()["detail"]
    monkeypatch.undo()
    state = client.get("/api/v1/runs/t1/state", headers=A(tokens.viewer)).json()
    assert state["robots"] == [] and state["tags"] == []


def test_hostile_strings_in_paths_are_only_data(client, tokens):
    start_run(client, tokens)
    hostile = "t1' OR '1'='1"
    from urllib.parse import quote
    for path in (f"/api/v1/runs/{quote(hostile)}", f"/api/v1/runs/{quote(hostile)}/state",
                 f"/api/v1/runs/{quote('x; DROP TABLE poses; --')}/pheromones"):
        assert client.get(path, headers=A(tokens.operator)).status_code == 404, path
    r = client.post(f"/api/v1/runs/{quote(hostile)}/robots/r1/telemetry", json={"poses": [POSE]},
                    headers=A(tokens.robots["r1"]))
    assert r.status_code == 404
    assert client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [POSE]},
                       headers=A(tokens.robots["r1"])).json()["poses_stored"] == 1
