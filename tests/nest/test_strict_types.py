"""What robots write is typed strictly: a JSON number where a number is due and a whole number
where one is due. `"seq": true` used to be stored as 1 and `"x": "0"` as 0.0."""

from __future__ import annotations

import json
import sqlite3

import pytest

from nest_helpers import Tokens, start_run

A = Tokens.auth
POSE = {"seq": 0, "x": 0.5, "y": 0.5, "heading_deg": 1.0, "state": "search"}
EVENT = {"seq": 0, "kind": "note", "data": {}}
CLAIM = {"tag": "T001", "request_id": "q1", "x": 0.5, "y": 0.5}
PHEROMONE = {"x": 0.5, "y": 0.5, "count": 2, "request_id": "p1"}
LAX = [True, False, "0", "1", "1.5", None]


def _cases():
    tel = "/api/v1/runs/t1/robots/r1/telemetry"
    for key in ("seq", "x", "y", "heading_deg"):
        for v in LAX + ([1.0] if key == "seq" else []):
            yield tel, {"poses": [{**POSE, key: v}]}, f"poses.0.{key}"
    for v in LAX + [1.0]:
        yield tel, {"events": [{**EVENT, "seq": v}]}, "events.0.seq"
    for key in ("x", "y"):
        for v in LAX:
            yield "/api/v1/runs/t1/robots/r1/claims", {**CLAIM, key: v}, key
    for key in ("x", "y", "count"):
        for v in LAX + ([2.0] if key == "count" else []):
            yield "/api/v1/runs/t1/robots/r1/pheromones", {**PHEROMONE, key: v}, key
    yield "/api/v1/runs/t1/robots/r1/claims", {**CLAIM, "tag": 1}, "tag"


@pytest.mark.parametrize("path, body, field", list(_cases()), ids=lambda v: json.dumps(v) if isinstance(v, dict) else str(v))
def test_bool_and_string_numbers_are_refused_with_422_naming_the_field(client, tokens, path, body, field):
    start_run(client, tokens)
    r = client.post(path, json=body, headers=A(tokens.robots["r1"]))
    assert r.status_code == 422, r.text
    assert field.split(".")[-1] in r.text
    with sqlite3.connect(tokens.path) as conn:
        stored = sum(conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                     for t in ("poses", "events", "claims", "pheromones"))
    assert stored == 0


def test_well_typed_records_are_still_taken(client, tokens):
    start_run(client, tokens)
    h = A(tokens.robots["r1"])
    r = client.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [{**POSE, "x": 0}], "events": [EVENT]},
                    headers=h)  # a whole number where a float is due is a number
    assert r.status_code == 200 and r.json()["poses_stored"] == 1 and r.json()["events_stored"] == 1
    assert client.post("/api/v1/runs/t1/robots/r1/claims", json=CLAIM, headers=h).status_code == 200
    assert client.post("/api/v1/runs/t1/robots/r1/pheromones", json=PHEROMONE, headers=h).status_code == 201
