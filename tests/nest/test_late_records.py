"""Records made before a run's stop and delivered after it are the run's; those made after it
are refused with 409. A record says when it was made by its age (`age_s`: the seconds it
waited on the robot); the nest takes it as made that long before the request arrived."""

from __future__ import annotations

import json
import math
import sqlite3

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from host.nest.models import MAX_AGE_S
from nest_helpers import FakeClock, Tokens, make_db, start_run

A = Tokens.auth
TEL = "/api/v1/runs/t1/robots/{robot}/telemetry"
CLAIMS = "/api/v1/runs/t1/robots/{robot}/claims"
PHEROMONES = "/api/v1/runs/t1/robots/{robot}/pheromones"


def pose(seq, age=None, **kw):
    p = {"seq": seq, "t": float(seq), "x": 0.5, "y": 0.5, "heading_deg": 0.0, "state": "search", **kw}
    return p if age is None else {**p, "age_s": age}


def event(seq, age=None):
    e = {"seq": seq, "kind": "note", "data": {"n": seq}}
    return e if age is None else {**e, "age_s": age}


def claim(tag, request_id, age=None):
    c = {"tag": tag, "request_id": request_id, "x": 1.0, "y": 1.0}
    return c if age is None else {**c, "age_s": age}


def post(client, tokens, path, body, robot="r1"):
    return client.post(path.format(robot=robot), json=body, headers=A(tokens.robots[robot]))


def stop(client, tokens):
    r = client.post("/api/v1/runs/t1/stop", headers=A(tokens.operator))
    assert r.status_code == 200


def rows(tokens, sql):
    with sqlite3.connect(tokens.path) as conn:
        return conn.execute(sql).fetchall()


def test_telemetry_made_before_the_stop_is_stored_after_it_and_later_records_are_refused(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(20)  # the stop at tick 20
    stop(client, tokens)
    clock.advance_ticks(10)  # delivered 5 s after the stop
    r = post(client, tokens, TEL, {"poses": [pose(0, age=7.5), pose(1, age=4.0)],
                                   "events": [event(0, age=5.0), event(1, age=4.999)]})
    assert r.status_code == 200, r.text
    a = r.json()
    assert (a["poses_stored"], a["events_stored"]) == (1, 1)  # made at the stop counts as before it
    assert [(x["kind"], x["seq"], x["status"]) for x in a["rejected"]] == [("pose", 1, 409), ("event", 1, 409)]
    assert "is stopped: this was made 1.000 s after its stop" in a["rejected"][0]["detail"]
    # stored at the ticks they were made at, not the tick they arrived at
    assert rows(tokens, "SELECT seq, tick FROM poses") == [(0, 15.0)]
    assert rows(tokens, "SELECT seq, tick FROM events") == [(0, 20.0)]
    # nothing made before the stop: refused whole, as every write to a stopped run was
    late = post(client, tokens, TEL, {"poses": [pose(2, age=1.0)], "events": [event(2)]})
    assert late.status_code == 409 and late.json()["detail"].startswith("run 't1' is stopped")
    assert post(client, tokens, TEL, {"poses": [pose(3)]}).status_code == 409  # no age: made on arrival
    # a retry of what was stored is a duplicate, not a refusal
    again = post(client, tokens, TEL, {"poses": [pose(0, age=9.0)]}).json()
    assert (again["poses_stored"], again["poses_duplicate"], again["rejected"]) == (0, 1, [])


def test_a_batch_mixes_records_outside_the_arena_with_records_after_the_stop(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(4)
    stop(client, tokens)
    clock.advance_ticks(2)
    a = post(client, tokens, TEL, {"poses": [pose(0, age=2.0), pose(1, age=2.0, x=9.0), pose(2, age=0.5)]}).json()
    assert a["poses_stored"] == 1
    assert [(x["seq"], x["status"]) for x in a["rejected"]] == [(1, 422), (2, 409)]


def test_a_record_made_before_the_run_began_is_refused(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(2)  # 1 s into the run
    a = post(client, tokens, TEL, {"poses": [pose(0, age=1.0), pose(1, age=1.5)]}).json()
    assert a["poses_stored"] == 1 and [(x["seq"], x["status"]) for x in a["rejected"]] == [(1, 409)]
    assert "began 0.500 s after this was made" in a["rejected"][0]["detail"]
    r = post(client, tokens, CLAIMS, claim("T1", "q1", age=30.0))
    assert r.status_code == 409 and "began" in r.json()["detail"]
    assert post(client, tokens, PHEROMONES, {"x": 0, "y": 0, "count": 1, "request_id": "p", "age_s": 2.0}
                ).status_code == 409
    assert rows(tokens, "SELECT COUNT(*) FROM claims") == [(0,)]


def test_a_claim_and_a_pheromone_made_before_the_stop_are_taken_after_it(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(20)
    stop(client, tokens)
    clock.advance_ticks(6)  # 3 s after the stop
    r = post(client, tokens, CLAIMS, claim("T7", "q1", age=8.0))
    assert r.status_code == 200 and r.json() == {"tag": "T7", "granted": True, "robot": "r1", "tick": 10.0}
    late = post(client, tokens, CLAIMS, claim("T8", "q2", age=2.0))
    assert late.status_code == 409 and "made 1.000 s after its stop" in late.json()["detail"]
    assert post(client, tokens, CLAIMS, claim("T8", "q3")).status_code == 409  # no age: on arrival
    w = post(client, tokens, PHEROMONES, {"x": 0.5, "y": 0.5, "count": 2, "request_id": "p1", "age_s": 5.0})
    assert w.status_code == 201 and w.json()["laid_tick"] == 16.0
    assert w.json()["strength"] == pytest.approx(math.exp(-0.1 * 4), rel=1e-5)  # decayed to the stop
    assert post(client, tokens, PHEROMONES, {"x": 0.5, "y": 0.5, "count": 2, "request_id": "p2", "age_s": 2.5}
                ).status_code == 409
    state = client.get("/api/v1/runs/t1/state", headers=A(tokens.viewer)).json()
    assert state["tags"][0]["tag"] == "T7" and state["collected"] == [[10.0, 1]]


def test_the_age_counts_from_the_requests_arrival_not_from_its_write(tokens):
    """The nest reads its clock as a request comes in: a write that waits behind others (here
    the writer's clock runs 1 s ahead of the door's) does not make the record younger."""
    import threading

    from fastapi.testclient import TestClient

    from host.nest.app import create_app

    clock = FakeClock()

    def nest_clock():
        in_writer = threading.current_thread().name == "nest-writer"
        return clock.now + (1.0 if in_writer else 0.0)
    with TestClient(create_app(tokens.path, clock=nest_clock)) as c:
        start_run(c, tokens)  # started at +1 s (the writer's time)
        clock.advance_ticks(20)
        stop(c, tokens)  # stopped at +11 s
        clock.advance_ticks(4)  # comes in at +12 s, written at +13 s
        r = post(c, tokens, CLAIMS, claim("T1", "q1", age=1.0))
        assert r.status_code == 200, r.text  # made at +11 s, at the stop: 1 s later by the write's clock
        assert r.json()["tick"] == 20.0
        assert post(c, tokens, CLAIMS, claim("T2", "q2", age=0.999)).status_code == 409


def test_a_grant_given_while_the_run_runs_is_final(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(30)
    assert post(client, tokens, CLAIMS, claim("T1", "b1"), robot="r2").status_code == 200  # read at tick 30
    clock.advance_ticks(10)
    stop(client, tokens)
    clock.advance_ticks(10)
    early = post(client, tokens, CLAIMS, claim("T1", "a1", age=20.0))  # r1 read it at tick 10, told late
    assert early.status_code == 409 and early.json()["robot"] == "r2" and early.json()["tick"] == 30.0


def test_after_the_stop_the_claim_made_first_gets_the_tag_whatever_arrives_first(client, tokens, clock):
    start_run(client, tokens)
    clock.advance_ticks(40)
    stop(client, tokens)
    clock.advance_ticks(10)  # 5 s after the stop; r2 read T1 at tick 30, r1 at tick 20, r3 at tick 25
    assert post(client, tokens, CLAIMS, claim("T1", "b1", age=10.0), robot="r2").status_code == 200
    first = post(client, tokens, CLAIMS, claim("T1", "a1", age=15.0), robot="r1")
    assert first.status_code == 200 and first.json()["tick"] == 20.0
    third = post(client, tokens, CLAIMS, claim("T1", "c1", age=12.5), robot="r3")
    assert third.status_code == 409 and third.json()["robot"] == "r1"
    for robot, rid, status in (("r2", "b1", 409), ("r1", "a1", 200), ("r3", "c1", 409)):  # retries
        again = post(client, tokens, CLAIMS, claim("T1", rid, age=99.0), robot=robot)
        assert again.status_code == status and again.json()["robot"] == "r1"
    assert rows(tokens, "SELECT tag, robot, tick FROM claims") == [("T1", "r1", 20.0)]
    assert rows(tokens, "SELECT robot, granted FROM claim_requests ORDER BY robot") == \
        [("r1", 1), ("r2", 0), ("r3", 0)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(reads=st.lists(st.tuples(st.sampled_from(["r1", "r2", "r3"]), st.integers(0, 40)), min_size=1, max_size=8),
       order=st.randoms(use_true_random=False))
@pytest.mark.slow
def test_the_record_after_the_stop_does_not_depend_on_the_order_of_delivery(tmp_path_factory, reads, order):
    """Claims of one tag, read at ticks 0…40 of a run stopped at tick 40, delivered after the
    stop in any order: the tag is the earliest reader's (the first delivered among equals), at
    its tick, and every retry afterwards gets the same, final answer."""
    from fastapi.testclient import TestClient

    from host.nest.app import create_app

    tokens = make_db(tmp_path_factory.mktemp("n") / "nest.db")
    clock = FakeClock()
    with TestClient(create_app(tokens.path, clock=clock)) as c:
        start_run(c, tokens)
        clock.advance_ticks(40)
        stop(c, tokens)
        clock.advance_ticks(6)
        sent = [(robot, f"{robot}-{i}", tick) for i, (robot, tick) in enumerate(reads)]
        order.shuffle(sent)
        for robot, rid, tick in sent:
            age = (46 - tick) * 0.5
            assert post(c, tokens, CLAIMS, claim("T1", rid, age=age), robot=robot).status_code in (200, 409)
        earliest = min(tick for _, _, tick in sent)
        winner = next((robot, rid) for robot, rid, tick in sent if tick == earliest)
        assert rows(tokens, "SELECT robot, request_id, tick FROM claims") == [(*winner, float(earliest))]
        answers = [post(c, tokens, CLAIMS, claim("T1", rid), robot=robot) for robot, rid, _ in sent]
        assert [a.status_code for a in answers].count(200) == 1
        assert {(a.json()["robot"], a.json()["tick"]) for a in answers} == {(winner[0], float(earliest))}


# ---- the age's validation ------------------------------------------------------------------

_bad_types = st.one_of(st.booleans(), st.text(max_size=6), st.lists(st.integers(), max_size=2),
                       st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
_bad_numbers = st.one_of(st.floats(max_value=-1e-9), st.integers(max_value=-1),
                         st.floats(min_value=MAX_AGE_S, exclude_min=True, allow_infinity=False),
                         st.integers(min_value=int(MAX_AGE_S) + 1, max_value=10**30))
_good = st.one_of(st.floats(0, MAX_AGE_S), st.integers(0, int(MAX_AGE_S)))


_ids = iter(range(10**9))


def _bodies(age):
    """A new record of each kind (new seq, tag and request id: never a retry's replayed answer)."""
    n = next(_ids)
    yield "telemetry", {"poses": [pose(n, age=age)]}
    yield "telemetry", {"events": [event(n, age=age)]}
    yield "claims", claim(f"T{n}", f"q{n}", age=age)
    yield "pheromones", {"x": 0.0, "y": 0.0, "count": 1, "request_id": f"p{n}", "age_s": age}


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """A nest with run t1 running for 100 s (module-wide: hypothesis calls it many times)."""
    from fastapi.testclient import TestClient

    from host.nest.app import create_app

    tokens = make_db(tmp_path_factory.mktemp("v") / "nest.db")
    clock = FakeClock()
    with TestClient(create_app(tokens.path, clock=clock)) as c:
        start_run(c, tokens)
        clock.advance_ticks(200)
        yield c, tokens


def _raw(c, tokens, path, text):
    return c.post(f"/api/v1/runs/t1/robots/r1/{path}", content=text.encode(),
                  headers={**A(tokens.robots["r1"]), "content-type": "application/json"})


def _stored(tokens) -> int:
    return sum(n for (n,) in rows(tokens, "SELECT (SELECT COUNT(*) FROM poses) + (SELECT COUNT(*) FROM events)"
                                          " + (SELECT COUNT(*) FROM claims) + (SELECT COUNT(*) FROM pheromones)"))


@settings(max_examples=60, deadline=None)
@given(age=st.one_of(_bad_types, _bad_numbers))
def test_an_age_that_is_not_a_number_of_seconds_in_range_is_refused_with_422(running, age):
    c, tokens = running
    before = _stored(tokens)
    for path, body in _bodies(age):
        r = _raw(c, tokens, path, json.dumps(body))
        assert r.status_code == 422, (path, body, r.text)
        assert "age_s" in r.text
    assert _stored(tokens) == before


@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity", "1e999", "-1e999"])
def test_a_non_finite_age_is_refused_with_422(running, bad):
    c, tokens = running
    for path, body in _bodies(0.0):
        text = json.dumps(body).replace('"age_s": 0.0', f'"age_s": {bad}')
        r = _raw(c, tokens, path, text)
        assert r.status_code == 422 and "age_s" in r.text, (path, text, r.text)


@settings(max_examples=60, deadline=None)
@given(age=_good)
def test_an_age_in_range_is_taken_or_refused_for_the_run_never_invalid(running, age):
    """100 s into the run: a record up to 100 s old is the run's (stored), an older one was made
    before the run began (409, named in `rejected` for telemetry); nothing else."""
    c, tokens = running
    slack = 0.01  # store.START_SLACK_S
    assume(abs(age - (100.0 + slack)) > 1e-4)  # unix seconds as floats blur the very edge
    inside = age <= 100.0 + slack
    for path, body in _bodies(age):
        r = _raw(c, tokens, path, json.dumps(body))
        if path == "telemetry":
            a = r.json()
            assert r.status_code == 200, r.text
            assert a["poses_stored"] + a["events_stored"] == int(inside)
            assert [x["status"] for x in a["rejected"]] == ([] if inside else [409])
        else:
            assert r.status_code == ({"claims": 200, "pheromones": 201}[path] if inside else 409), (path, age, r.text)
            if not inside:
                assert "began" in r.json()["detail"]


def test_the_models_take_an_absent_or_null_age_as_made_on_arrival():
    from host.nest.models import Claim, Event, NewPheromone, Pose

    assert Pose.model_validate(pose(0)).age_s is None
    assert Event.model_validate({**event(0), "age_s": None}).age_s is None
    assert Claim.model_validate(claim("T1", "q", age=0)).age_s == 0.0
    assert NewPheromone.model_validate({"x": 0, "y": 0, "count": 1, "request_id": "p", "age_s": 1.25}).age_s == 1.25
