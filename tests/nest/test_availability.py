"""The nest stays available: slow or unfinished requests cannot starve the robots.

Without a token, 1,100 requests that never finished sending held every connection of a server
(nothing timed them out: 3,000 were still held after 70 s), and every robot's telemetry with them."""

from __future__ import annotations

import resource
import select
import socket
import time

import httpx
import pytest

from nest_helpers import Tokens, make_db

A = Tokens.auth
SLOW = 1000
TIMEOUT = 2.0
POSE = {"seq": 0, "x": 0.5, "y": 0.5, "heading_deg": 1.0, "state": "search"}


def _room_for(n: int) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < n + 200 and hard >= n + 200:
        resource.setrlimit(resource.RLIMIT_NOFILE, (n + 200, hard))
    if resource.getrlimit(resource.RLIMIT_NOFILE)[0] < n + 200:
        pytest.skip(f"this test needs {n + 200} open files (ulimit -n)")


def _open_slow(port: int, i: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    if i % 3 == 0:
        s.sendall(b"POST /api/v1/runs HTTP/1.1\r\nHost: nest\r\nX-Slow: ")  # headers never end
    elif i % 3 == 1:
        s.sendall(b"POST /api/v1/runs HTTP/1.1\r\nHost: nest\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 1000\r\n\r\n{\"name\": ")  # the body never ends
    # else: connected, nothing sent
    return s


def _closed_by_server(s: socket.socket) -> bool:
    poller = select.poll()  # not select(): descriptors past 1023 are expected here
    poller.register(s, select.POLLIN | select.POLLHUP | select.POLLERR)
    if not poller.poll(0):
        return False
    try:
        return s.recv(4096) == b""
    except (ConnectionResetError, OSError):
        return True


@pytest.mark.slow
def test_a_thousand_unfinished_requests_do_not_starve_a_robot(tmp_path, server_factory):
    _room_for(SLOW)
    tokens = make_db(tmp_path / "nest.db")
    server = server_factory(tokens.path, "--request-timeout", str(TIMEOUT), "--max-connections", "400")
    r = httpx.post(server.url + "/api/v1/runs", json={"name": "t1", "rate_pheromone_decay": 0.1},
                   headers=A(tokens.operator), timeout=10)
    assert r.status_code == 201, r.text
    slow: list[socket.socket] = []
    try:
        with httpx.Client(base_url=server.url, headers=A(tokens.robots["r1"]), timeout=10) as robot:
            opened = time.monotonic()
            seq = 0
            for i in range(SLOW):
                try:
                    slow.append(_open_slow(server.port, i))
                except OSError:
                    pass  # refused or cut off while opening: the server defending itself
                if i % 100 == 99:  # the robot posts between the slow clients' attempts
                    r = robot.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [{**POSE, "seq": seq}]})
                    assert r.status_code == 200, r.text
                    seq += 1
            assert time.monotonic() - opened < TIMEOUT * 10  # opening them was not itself blocked
            for _ in range(10):  # while they are held: keep-alive and fresh connections both succeed
                r = robot.post("/api/v1/runs/t1/robots/r1/telemetry", json={"poses": [{**POSE, "seq": seq}]})
                assert r.status_code == 200, r.text
                fresh = httpx.post(server.url + "/api/v1/runs/t1/robots/r1/telemetry", timeout=10,
                                   json={"poses": [{**POSE, "seq": seq + 1000}]}, headers=A(tokens.robots["r1"]))
                assert fresh.status_code == 200, fresh.text
                seq += 1
        # Every unfinished request is cut off within the deadline (plus the machine's slack).
        deadline = time.monotonic() + TIMEOUT + 10
        open_ = list(slow)
        while open_ and time.monotonic() < deadline:
            open_ = [s for s in open_ if not _closed_by_server(s)]
            time.sleep(0.2)
        assert not open_, f"{len(open_)} of {len(slow)} unfinished requests still held"
        state = httpx.get(server.url + "/api/v1/runs/t1/state?track=1000", headers=A(tokens.viewer), timeout=10)
        (me,) = state.json()["robots"]
        assert len(me["track"]) == seq + 10  # every acknowledged pose is stored
    finally:
        for s in slow:
            s.close()


def test_serve_refuses_bad_availability_settings(tmp_path):
    import subprocess

    from nest_helpers import NEST
    for options, words in ((["--request-timeout", "nan"], "--request-timeout"),
                           (["--request-timeout", "0"], "--request-timeout"),
                           (["--max-connections", "3"], "--max-connections"),
                           (["--tls-cert", "/etc/passwd", "--tls-key", "/etc/passwd"], "not a usable certificate")):
        proc = subprocess.run([*NEST, "serve", "--db", str(tmp_path / "n.db"), "--port", "1", *options],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and words in proc.stderr, (options, proc.stderr)
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("http", ["h11", "httptools"])
def test_both_http_parsers_cut_off_a_slow_request_and_keep_a_fast_one(tmp_path, server_factory, http):
    tokens = make_db(tmp_path / "nest.db")
    server = server_factory(tokens.path, "--http", http, "--request-timeout", "1")
    slow = [_open_slow(server.port, i) for i in range(3)]
    try:
        with httpx.Client(base_url=server.url, timeout=10) as c:
            for _ in range(3):  # a keep-alive client answered within the deadline stays connected
                assert c.get("/api/v1/health").status_code == 200
                time.sleep(0.4)
        deadline = time.monotonic() + 10
        while slow and time.monotonic() < deadline:
            slow = [s for s in slow if not _closed_by_server(s)]
            time.sleep(0.1)
        assert not slow
    finally:
        for s in slow:
            s.close()
