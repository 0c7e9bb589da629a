"""The in-process hop to the nest (host.nest.inprocess.InProcessTransport) answers as the server
over loopback TCP does, refuses while the server is down, and carries the robot client's work."""

import asyncio
import threading
from types import SimpleNamespace

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host.nest.inprocess import InProcessTransport
from host.robot.nest_client import NestClient, NestUnavailable, tls_context


def _both(server):
    """Clients of the same server: over its TCP port, and in process."""
    tcp = httpx.Client(base_url=server.url, timeout=10, verify=tls_context())
    inproc = httpx.Client(base_url=server.url, timeout=10, transport=server._http.transport())
    return tcp, inproc


def _same(a: httpx.Response, b: httpx.Response):
    assert a.status_code == b.status_code, (a.text, b.text)
    assert a.headers.get("content-type") == b.headers.get("content-type")
    if a.headers.get("content-type", "").startswith("application/json"):
        ja, jb = a.json(), b.json()
        if isinstance(ja, dict) and isinstance(jb, dict):  # the run's tick is the nest's clock, now
            ja.pop("tick", None), jb.pop("tick", None)
        assert ja == jb
    else:
        assert a.content == b.content


def test_it_answers_what_the_socket_answers(nest_server):
    nest_server.start_run()
    tcp, inproc = _both(nest_server)
    robot = {"Authorization": f"Bearer {nest_server.robots['r1']}"}
    viewer = {"Authorization": f"Bearer {nest_server.viewer}"}
    cases = [
        ("GET", "/api/v1/runs/t1", viewer, None),
        ("GET", "/api/v1/runs/t1/pheromones", robot, None),
        ("GET", "/api/v1/runs/t1?x=1&y=%20", viewer, None),  # a query string passes as it is
        ("GET", "/api/v1/runs/nope", viewer, None),  # 404
        ("GET", "/api/v1/runs/t1", {}, None),  # no token: 401
        ("POST", "/api/v1/runs/t1/robots/r2/telemetry", robot, b'{"poses": [], "events": []}'),  # not its own: 403
        ("POST", "/api/v1/runs/t1/robots/r1/telemetry", robot, b"{not json"),  # 422
        ("POST", "/api/v1/runs/t1/robots/r1/telemetry", robot, b"x" * 3_000_000),  # beyond the body limit
        ("GET", "/no/such/path", viewer, None),
    ]
    for method, path, headers, body in cases:
        _same(tcp.request(method, path, headers=headers, content=body),
              inproc.request(method, path, headers=headers, content=body))
    tcp.close(), inproc.close()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.one_of(st.binary(max_size=300), st.text(max_size=200).map(str.encode),
                      st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
                                   lambda c: st.lists(c, max_size=4) | st.dictionaries(st.sampled_from(
                                       ["poses", "events", "seq", "t", "x", "y", "state", "kind"]), c, max_size=4),
                                   max_leaves=12).map(lambda v: __import__("json").dumps(v).encode())))
def test_any_body_the_nest_refuses_is_refused_alike(nest_server, body):
    """Untrusted bodies: whatever the app answers over the socket, it answers in process."""
    if not hasattr(nest_server, "_run_started"):
        nest_server.start_run()
        nest_server._run_started = True
    tcp, inproc = _both(nest_server)
    headers = {"Authorization": f"Bearer {nest_server.robots['r2']}", "content-type": "application/json"}
    path = "/api/v1/runs/t1/robots/r1/telemetry"  # r2's token on r1's path: refused whatever the body
    _same(tcp.post(path, headers=headers, content=body), inproc.post(path, headers=headers, content=body))
    tcp.close(), inproc.close()


def test_the_robot_client_over_it_through_an_outage(nest_server, tmp_path):
    nest_server.start_run()
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path / "outbox.sqlite", timeout=10.0,
                        transport=nest_server._http.transport(), backoff_s=0.0)
    assert client.connect() == "r1"
    assert client.claim("T017", 1.0, 0.5).granted
    nest_server.stop()
    client.pose(1.0, 0.0, 0.0, 0.0, "search")
    with pytest.raises(NestUnavailable):
        client.connect()
    assert client.flush() == 0 and len(client.outbox) == 1  # kept on disk while the nest is down
    nest_server.start()
    assert client.flush(force=True) == 1 and len(client.outbox) == 0
    me = next(r for r in nest_server.state()["robots"] if r["name"] == "r1")
    assert me["claims"] == 1 and len(me["track"]) == 1  # the pose made during the outage, once
    client.close()


def test_an_exception_in_the_app_is_a_500_as_uvicorn_gives():
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    async def failing(scope, receive, send):
        raise RuntimeError("a bug in a route")

    served = SimpleNamespace(loop=loop, started=True, should_exit=False, config=SimpleNamespace(loaded_app=failing))
    transport = InProcessTransport(lambda: SimpleNamespace(_server=served, port=1))
    with httpx.Client(base_url="http://127.0.0.1:1", transport=transport) as c:
        r = c.get("/anything")
        assert r.status_code == 500 and r.text == "Internal Server Error"
        served.should_exit = True  # the server is going down: refused as a closed port
        with pytest.raises(httpx.ConnectError):
            c.get("/anything")
    loop.call_soon_threadsafe(loop.stop)
    thread.join(5)


def test_a_server_on_any_port_holds_it_from_when_it_is_made_and_serves_on_it(tmp_path):
    """Between the free port being found and the server listening on it, nothing else can take it
    (a trial starting beside this one, or a client's ephemeral port): it stays bound from the
    moment the server is made. A start after a stop listens on the same port again."""
    import errno
    import socket

    from host.nest import db
    from host.nest.inprocess import InProcessServer

    db.connect(tmp_path / "nest.db").close()
    server = InProcessServer(tmp_path / "nest.db")
    try:
        with socket.socket() as other, pytest.raises(OSError) as taken:
            other.bind(("127.0.0.1", server.port))
        assert taken.value.errno == errno.EADDRINUSE
        for _ in range(2):
            server.start(timeout=20)
            assert httpx.get(server.url + "/api/v1/health", timeout=10).status_code == 200
            server.stop()
            with pytest.raises(httpx.ConnectError):
                httpx.get(server.url + "/api/v1/health", timeout=10)
    finally:
        server.stop()
    # one never started lets its port go
    idle = InProcessServer(tmp_path / "nest.db")
    idle.stop()
    with socket.socket() as other:
        other.bind(("127.0.0.1", idle.port))


def test_a_stop_ends_an_open_event_stream_and_the_server_with_it(nest_server):
    """A dashboard left open on a virtual trial's nest: the trial's end stops the server, whose
    stream must end then (uvicorn waits for every open response before it exits)."""
    nest_server.start_run()
    lines, opened = [], threading.Event()

    def listen():
        headers = {"Authorization": f"Bearer {nest_server.viewer}"}
        with httpx.stream("GET", f"{nest_server.url}/api/v1/runs/t1/stream", headers=headers, timeout=60) as r:
            for line in r.iter_lines():
                lines.append(line)
                opened.set()

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    assert opened.wait(20), "the stream did not open"
    serving = nest_server._http._thread
    nest_server.stop()
    assert not serving.is_alive()  # stop() gives up waiting for the server after 20 s: it was waiting on the stream
    listener.join(10)
    assert not listener.is_alive() and lines[0] == "retry: 2000"
