"""Fixtures of the nest's tests: a database with principals, an in-process client on a fake
clock, and real `harvester nest serve` processes on loopback ports."""

from __future__ import annotations

from pathlib import Path

import pytest

from nest_helpers import FakeClock, Server, Tokens, make_db


@pytest.fixture
def tokens(tmp_path) -> Tokens:
    return make_db(tmp_path / "nest.db")


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def client(tokens, clock):
    from fastapi.testclient import TestClient

    from host.nest.app import create_app
    with TestClient(create_app(tokens.path, clock=clock, max_body=64 * 1024)) as c:
        yield c


@pytest.fixture
def server_factory():
    servers = []

    def make(db_path: Path, *extra: str) -> Server:
        s = Server(db_path, *extra)
        servers.append(s)
        return s.start()

    yield make
    for s in servers:
        s.stop()
