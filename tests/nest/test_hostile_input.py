"""The nest under hostile input: NaN, ±Infinity, 1e999, lone surrogates, deep JSON, anything its
own OpenAPI schema allows or not. 123 of 1,009 hostile requests used to get a 500."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nest_helpers import NEST, FakeClock, Tokens, make_db, start_run

A = Tokens.auth
POSE = '{"seq": 0, "x": 0.5, "y": 0.5, "heading_deg": 1.0, "state": "search"}'
BAD_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e999", "-1e999"]


def _post(client, path, text, token):
    return client.post(path, content=text.encode("utf-8", "surrogatepass"),
                       headers={**A(token), "content-type": "application/json"})


def _cases(tokens):
    run = "/api/v1/runs"
    tel = "/api/v1/runs/t1/robots/r1/telemetry"
    claim = "/api/v1/runs/t1/robots/r1/claims"
    pher = "/api/v1/runs/t1/robots/r1/pheromones"
    op, r1 = tokens.operator, tokens.robots["r1"]
    for bad in BAD_NUMBERS:
        yield run, '{"name": "x", "rate_pheromone_decay": %s}' % bad, op, "rate_pheromone_decay"
        yield run, '{"name": "x", "rate_pheromone_decay": 0.1, "tick_seconds": %s}' % bad, op, "tick_seconds"
        yield run, '{"name": "x", "rate_pheromone_decay": 0.1, "arena": {"width_m": %s}}' % bad, op, "arena.width_m"
        yield (run, '{"name": "x", "parameters": {"probability_switch_to_search": %s}}' % bad, op,
               "parameters.probability_switch_to_search")
        yield tel, '{"poses": [%s]}' % POSE.replace('"x": 0.5', f'"x": {bad}'), r1, "poses[0].x"
        yield tel, '{"poses": [%s]}' % POSE.replace('"seq": 0', '"seq": 0, "t": %s' % bad), r1, "poses[0].t"
        yield tel, '{"events": [{"seq": 0, "kind": "note", "data": {"v": [%s]}}]}' % bad, r1, "events[0].data.v[0]"
        yield claim, '{"tag": "T001", "request_id": "a", "x": %s, "y": 0}' % bad, r1, "x"
        yield pher, '{"x": 0, "y": %s, "count": 1, "request_id": "b"}' % bad, r1, "y"
    lone = "\ud800"
    yield run, '{"name": "x", "rate_pheromone_decay": 0.1, "notes": "%s"}' % lone, op, "notes"
    yield run, '{"name": "x%s", "rate_pheromone_decay": 0.1}' % lone, op, "name"
    yield tel, '{"events": [{"seq": 0, "kind": "note", "data": {"%s": 1}}]}' % lone, r1, "events[0].data"
    yield tel, '{"events": [{"seq": 0, "kind": "note", "data": {"k": "%s"}}]}' % lone, r1, "events[0].data.k"
    yield claim, '{"tag": "T%s", "request_id": "a", "x": 0, "y": 0}' % lone, r1, "tag"
    yield "/api/v1/robots", '{"name": "%s"}' % lone, op, "name"


def test_non_finite_numbers_and_lone_surrogates_get_422_naming_the_field(client, tokens):
    start_run(client, tokens)
    cases = list(_cases(tokens))
    assert len(cases) >= 50
    for path, text, token, field in cases:
        r = _post(client, path, text, token)
        assert r.status_code == 422, (path, text, r.status_code, r.text)
        assert field in r.text, (text, r.text)
        r.json()  # the reply itself is valid JSON
    assert client.get("/api/v1/runs", headers=A(tokens.viewer)).status_code == 200


def test_deeply_nested_json_is_refused_without_a_500(client, tokens):
    start_run(client, tokens)
    deep = '{"events": [{"seq": 0, "kind": "note", "data": %s}]}' % ("[" * 100_000 + "]" * 100_000)
    r = _post(client, "/api/v1/runs/t1/robots/r1/telemetry", deep, tokens.robots["r1"])
    assert 400 <= r.status_code < 500, r.text
    shallow = '{"events": [{"seq": 0, "kind": "note", "data": {"a": %s}}]}' % ("[" * 40 + "]" * 40)
    r = _post(client, "/api/v1/runs/t1/robots/r1/telemetry", shallow, tokens.robots["r1"])
    assert r.status_code == 422 and "nested" in r.text


@pytest.mark.parametrize("options, words", [
    (["--tick-seconds", "0"], "--tick-seconds"), (["--arena", "-5", "-5"], "--arena"),
    (["--arena", "nan", "inf"], "--arena"), (["--seed", "-1"], "--seed"),
    (["--tick-seconds", "nan"], "--tick-seconds"), (["--distribution", "a b"], "--distribution")])
def test_start_run_refuses_what_the_api_refuses(tmp_path, options, words):
    tokens = make_db(tmp_path / "nest.db")
    proc = subprocess.run([*NEST, "start-run", "x", "--rate-pheromone-decay", "0.1", "--db", str(tokens.path),
                           *options], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    conn = sqlite3.connect(tokens.path)
    assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 0


def test_a_run_from_before_the_checks_is_still_listable(tmp_path):
    from fastapi.testclient import TestClient

    from host.nest.app import create_app
    tokens = make_db(tmp_path / "nest.db")
    conn = sqlite3.connect(tokens.path)
    conn.execute("INSERT INTO runs (name, distribution, parameters, rate_pheromone_decay, arena, tick_seconds,"
                 " seed, notes, started_at, started_by) VALUES ('old', 'x', ?, 0.1, ?, 0, -1, '', ?, 'cli')",
                 (json.dumps({"probability_switch_to_search": 3}), json.dumps({"width_m": 10, "height_m": 10}),
                  time.time()))
    conn.commit()
    conn.close()
    with TestClient(create_app(tokens.path, clock=FakeClock())) as c:
        r = c.get("/api/v1/runs", headers=A(tokens.viewer))
        assert r.status_code == 200 and r.json()[0]["name"] == "old" and r.json()[0]["tick"] == 0
    proc = subprocess.run([*NEST, "runs", "--db", str(tokens.path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr and "old" in proc.stdout


# ---- fuzzing from the API's own OpenAPI schema ---------------------------------------------

schemathesis = pytest.importorskip("schemathesis")


@pytest.fixture(scope="module")
def fuzz_target(tmp_path_factory):
    from fastapi.testclient import TestClient

    from host.nest.app import create_app
    tokens = make_db(tmp_path_factory.mktemp("fuzz") / "nest.db")
    with TestClient(create_app(tokens.path, clock=FakeClock()), raise_server_exceptions=False) as c:
        start_run(c, tokens)
        yield c, tokens



def _schema():
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "host" / "nest" / "openapi.json"
    return schemathesis.openapi.from_dict(json.loads(path.read_text()))


OPERATIONS = [op.ok() for op in _schema().get_all_operations()]
# The event stream never ends by design: it has its own tests (test_stream).
OPERATIONS = [op for op in OPERATIONS if not op.path.endswith("/stream")]


@pytest.mark.parametrize("operation", OPERATIONS, ids=lambda op: f"{op.method.upper()} {op.path}")
def test_no_request_the_schema_describes_gets_a_500(fuzz_target, operation):
    client, tokens = fuzz_target
    who = [tokens.operator, tokens.viewer, tokens.robots["r1"], "nonsense"]

    @settings(max_examples=60, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(case=operation.as_strategy(), token=st.sampled_from(who), known=st.booleans())
    def check(case, token, known):
        if known and case.path_parameters:  # reach the handlers, not only the 404s
            case.path_parameters = {**case.path_parameters,
                                    **{k: v for k, v in (("run", "t1"), ("robot", "r1")) if k in case.path_parameters}}
        kwargs = case.as_transport_kwargs(base_url="http://testserver")
        kwargs["headers"] = {**{k: v for k, v in kwargs["headers"].items() if k.lower() != "authorization"},
                             **A(token)}
        r = client.request(**{k: v for k, v in kwargs.items() if k != "cookies"})
        assert r.status_code < 500, (kwargs, r.status_code, r.text[:300])

    check()
