"""The nest client against the real nest server app on loopback, through outages."""

import time

import httpx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.robot.nest_client import NestClient, NestRefused, NestUnavailable


def _client(server, tmp_path, robot="r1", **kw):
    # A generous timeout: the machine is shared, and a timed-out delivery (rightly) stays queued.
    return NestClient(server.url, server.robots[robot], tmp_path / f"{robot}-outbox.sqlite", timeout=10.0, **kw)


def test_claims_are_read_once_across_robots(nest_server, tmp_path):
    nest_server.start_run()
    r1, r2 = _client(nest_server, tmp_path, "r1"), _client(nest_server, tmp_path, "r2")
    assert r1.connect() == "r1" and r1.run == "t1"
    first = r1.claim("T017", 1.2, -0.35)
    assert first.granted and first.robot == "r1"
    second = r2.claim("T017", 1.2, -0.35)
    assert not second.granted and second.robot == "r1"  # the server's read-once rule
    assert len(r1.outbox) == len(r2.outbox) == 0
    r1.close(), r2.close()


def test_an_outage_queues_everything_on_disk_and_delivers_it_in_order(nest_server, tmp_path):
    nest_server.start_run()
    client = _client(nest_server, tmp_path)
    client.connect()
    client.pose(0.0, 0.0, 0.0, 0.0, "at_nest")
    assert client.flush() == 1
    nest_server.stop()  # the outage
    tags = ["T001", "T002", "T003"]
    for i, tag in enumerate(tags):
        # reads some time apart, as a robot's are: a tick comes from a record's age, good to a
        # request's travel time, which on a loaded machine reaches tens of milliseconds
        time.sleep(0.25)
        client.pose(1.0 + i, 0.1 * i, 0.2, 90.0, "search")
        assert client.claim(tag, 0.1 * i, 0.2) is None  # queued, not answered
        client.event(1.0 + i, "find", {"tag": tag, "count": 1})
    client.lay_pheromone(0.2, 0.2, 3)
    with pytest.raises(NestUnavailable):
        client.pheromone_choice()
    assert not client.reachable and len(client.outbox) == 10
    client.close()  # the app stops too: the outbox is a file

    nest_server.start()
    again = _client(nest_server, tmp_path)
    assert again.flush() == 10 and len(again.outbox) == 0
    state = nest_server.state()
    claimed = sorted(state["tags"], key=lambda t: t["tick"])
    assert [t["tag"] for t in claimed] == tags and {t["robot"] for t in claimed} == {"r1"}
    me = next(r for r in state["robots"] if r["name"] == "r1")
    assert me["claims"] == 3 and me["pheromones"] == 1 and len(me["track"]) == 4
    assert again.pheromone_choice()["count"] == 3
    # Counters survived the restart: the next pose is new to the server, not a duplicate.
    again.pose(9.0, 0.5, 0.5, 0.0, "return")
    assert again.flush() == 1
    me = next(r for r in nest_server.state()["robots"] if r["name"] == "r1")
    assert len(me["track"]) == 5
    again.close()


def test_a_tag_claimed_meanwhile_is_settled_by_the_server(nest_server, tmp_path):
    nest_server.start_run()
    r1, r2 = _client(nest_server, tmp_path, "r1"), _client(nest_server, tmp_path, "r2")
    r1.connect()
    r2.connect()
    nest_server.stop()
    assert r1.claim("T050", 0.5, 0.5) is None
    nest_server.start()
    assert r2.claim("T050", 0.5, 0.5).granted  # r2 reached the nest first
    r1.flush(force=True)
    outcome = r1.outbox.settled("claim")
    assert len(outcome) == 1 and outcome[0]["status"] == 409 and outcome[0]["answer"]["robot"] == "r2"
    assert r1.claims[-1].granted is False and len(r1.outbox) == 0  # settled, nothing lost or stuck
    r1.close(), r2.close()


class LosesAnswers(httpx.HTTPTransport):
    """Delivers the request, then loses the answer (as a dropped Wi-Fi link does)."""

    def __init__(self, lose: int):
        super().__init__()
        self.lose = lose

    def handle_request(self, request):
        response = super().handle_request(request)
        if self.lose and request.method == "POST":
            self.lose -= 1
            response.close()
            raise httpx.ReadTimeout("answer lost", request=request)
        return response


def test_a_lost_answer_is_repeated_without_a_second_effect(nest_server, tmp_path):
    nest_server.start_run()
    client = _client(nest_server, tmp_path, transport=LosesAnswers(lose=2))
    client.connect()
    assert client.claim("T100", 0.3, 0.3) is None  # the server stored it; the answer was lost
    client.lay_pheromone(0.3, 0.3, 2)  # queued behind the claim: order is kept
    assert len(client.outbox) == 2
    assert client.flush(force=True) == 0  # the claim again, and again its answer is lost
    assert client.flush(force=True) == 2
    assert client.claims[-1].granted  # the repeat got the first answer back
    state = nest_server.state()
    assert [t["tag"] for t in state["tags"]] == ["T100"] and len(state["pheromones"]) == 1
    client.close()


def test_no_active_run_keeps_records_until_one_starts(nest_server, tmp_path):
    client = _client(nest_server, tmp_path)
    client.connect()
    assert client.run is None
    client.pose(0.0, 0.0, 0.0, 0.0, "idle")
    assert client.flush() == 0 and len(client.outbox) == 1
    nest_server.start_run("t2")
    assert client.flush(force=True) == 1 and client.run == "t2"
    client.close()


def test_a_bad_token_is_a_clear_error(nest_server, tmp_path):
    client = NestClient(nest_server.url, "not-a-token", tmp_path / "o.sqlite")
    with pytest.raises(NestRefused, match="refused this robot's token"):
        client.connect()
    viewer = NestClient(nest_server.url, nest_server.viewer, tmp_path / "v.sqlite")
    with pytest.raises(NestRefused, match="not a robot's"):
        viewer.connect()
    client.close(), viewer.close()


class CountsRequests(httpx.HTTPTransport):
    def __init__(self):
        super().__init__()
        self.requests = 0

    def handle_request(self, request):
        self.requests += 1
        return super().handle_request(request)


def test_after_a_failure_it_waits_before_trying_again(nest_server, tmp_path):
    nest_server.start_run()
    now = [0.0]
    counter = CountsRequests()
    client = _client(nest_server, tmp_path, transport=counter, clock=lambda: now[0], backoff_s=2.0)
    client.connect()
    nest_server.stop()
    client.pose(0.0, 0.0, 0.0, 0.0, "search")
    tries = counter.requests
    assert client.flush() == 0 and counter.requests == tries + 1  # one failed try
    for _ in range(5):
        assert client.flush() == 0  # within the back-off: no request at all
    assert counter.requests == tries + 1
    now[0] = 2.5
    client.flush()
    assert counter.requests == tries + 2  # tried again, failed again: now 4 s to wait
    now[0] = 5.0
    client.flush()
    assert counter.requests == tries + 2
    nest_server.start()
    assert client.flush(force=True) == 1 and len(client.outbox) == 0
    client.close()


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
                           max_leaves=12)


@settings(max_examples=80, deadline=None)
@given(method=st.sampled_from(["GET", "POST"]), path=st.sampled_from(["/whoami", "/runs/r/robots/r1/telemetry"]),
       body=st.none() | st.dictionaries(st.text(max_size=8), json_values, max_size=4))
def test_a_given_transport_gets_the_request_the_http_client_would_send(tmp_path_factory, method, path, body):
    """With a transport given (the virtual field's in-process hop) the client hands each request to it
    without httpx.Client's layers: the same method, URL, headers, body and timeouts."""
    seen = []

    def record(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(200, json={"ok": True})

    folder = tmp_path_factory.mktemp("direct")
    client = NestClient("http://nest.local:8000/", "tok-1", folder / "o.sqlite", timeout=3.5,
                        transport=httpx.MockTransport(record))
    via_client = client._http.request(method, "/api/v1" + path, json=body)
    direct = client._call(method, path, body)
    client.close()
    a, b = seen
    assert (a.method, str(a.url), a.read()) == (b.method, str(b.url), b.read())
    assert sorted(a.headers.multi_items()) == sorted(b.headers.multi_items())
    assert a.extensions["timeout"] == b.extensions["timeout"]
    assert via_client.json() == direct.json() == {"ok": True}


def test_a_body_json_cannot_carry_is_refused_by_either_path(tmp_path):
    client = NestClient("http://nest.local:8000", "tok-1", tmp_path / "o.sqlite",
                        transport=httpx.MockTransport(lambda request: httpx.Response(200)))
    for value in (float("inf"), float("nan")):
        with pytest.raises(ValueError):
            client._http.request("POST", "/api/v1/x", json={"x": value})
        with pytest.raises(ValueError):
            client._call("POST", "/x", {"x": value})
    client.close()


def test_clients_share_one_tls_context_that_still_verifies(tmp_path):
    """The CA bundle is loaded once for the process, not once a client; the context checks
    certificates and host names as httpx's own default does."""
    import ssl

    from host.robot.nest_client import tls_context

    a = NestClient("https://nest.example:8765", "t", tmp_path / "a.sqlite")
    b = NestClient("https://nest.example:8765", "t", tmp_path / "b.sqlite")
    try:
        ctx = tls_context()
        assert tls_context() is ctx
        # (httpx's transport keeps the context in its httpcore pool)
        assert a._http._transport._pool._ssl_context is b._http._transport._pool._ssl_context is ctx
        assert ctx.verify_mode == ssl.CERT_REQUIRED and ctx.check_hostname
        assert ctx.cert_store_stats()["x509_ca"] > 0  # the roots are loaded
        default = httpx.create_ssl_context()
        assert ctx.cert_store_stats() == default.cert_store_stats() and ctx.minimum_version == default.minimum_version
    finally:
        a.close(), b.close()
