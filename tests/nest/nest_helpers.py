"""Helpers of the nest's tests: a database with principals, a fake run clock, a real server process."""

from __future__ import annotations

import os
import signal
import socket
import ssl
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from host.nest import db, principals
from host.robot.nest_client import tls_context

ROOT = Path(__file__).resolve().parents[2]
NEST = [sys.executable, "-m", "host.nest"]  # the same commands as `harvester nest`


@dataclass
class Tokens:
    path: Path
    operator: str
    viewer: str
    robots: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def auth(token: str) -> dict:
        return {"Authorization": f"Bearer {token}"}


def make_db(path: Path, n_robots: int = 3) -> Tokens:
    conn = db.connect(path)
    conn.execute("BEGIN")
    tokens = Tokens(path, principals.add(conn, "op", "operator"), principals.add(conn, "wall", "viewer"))
    for i in range(1, n_robots + 1):
        tokens.robots[f"r{i}"] = principals.add(conn, f"r{i}", "robot")
    conn.execute("COMMIT")
    conn.close()
    return tokens


class FakeClock:
    """The run clock under the test's control (unix seconds)."""

    def __init__(self, start: float = 1_800_000_000.0):
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance_ticks(self, ticks: float, tick_seconds: float = 0.5) -> None:
        self.now += ticks * tick_seconds


def start_run(client, tokens, name="t1", **fields):
    body = {"name": name, "rate_pheromone_decay": 0.1, **fields}
    r = client.post("/api/v1/runs", json=body, headers=Tokens.auth(tokens.operator))
    assert r.status_code == 201, r.text
    return r.json()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`harvester nest serve` as a child process on 127.0.0.1."""

    def __init__(self, db_path: Path, *extra: str):
        self.db_path = db_path
        self.extra = extra
        self.port = free_port()
        tls = "--tls-cert" in extra  # then trust exactly that certificate
        self.verify = ssl.create_default_context(cafile=extra[extra.index("--tls-cert") + 1]) if tls else True
        self.url = f"{'https' if tls else 'http'}://127.0.0.1:{self.port}"
        self.proc = None
        self.log = db_path.with_suffix(f".{self.port}.log")

    def start(self, timeout: float = 60.0) -> "Server":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            NEST + ["serve", "--db", str(self.db_path), "--port", str(self.port), *self.extra],
            cwd=ROOT, env=env, stdout=open(self.log, "ab"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        # one client for every poll: each httpx.get would load the CA bundle again (40 ms of CPU)
        with httpx.Client(timeout=1.0, verify=self.verify if self.verify is not True else tls_context()) as client:
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"nest server exited with {self.proc.returncode}: {self.log.read_text()}")
                try:
                    if client.get(self.url + "/api/v1/health").status_code == 200:
                        return self
                except httpx.HTTPError:
                    pass
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"nest server did not answer within {timeout} s: {self.log.read_text()}")

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.kill()
