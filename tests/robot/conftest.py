from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
QR_PHOTOS = ROOT.parent / "shared" / "testdata" / "qr-photos"


@pytest.fixture
def qr_photos() -> Path:
    if not QR_PHOTOS.is_dir():
        pytest.skip(f"real QR photos not present at {QR_PHOTOS} (../shared/testdata/qr-photos)")
    return QR_PHOTOS


class NestServer:
    """The real nest app (host/nest) served by uvicorn on a loopback port in this process;
    stop() and start() again on the same port make an outage the client sees as one. clock:
    the nest's (unix seconds; the wall clock by default)."""

    def __init__(self, db_path: Path, clock=None):
        from host.nest import db, principals
        from host.nest.inprocess import InProcessServer

        self.db_path = db_path
        conn = db.connect(db_path)
        conn.execute("BEGIN")
        self.operator = principals.add(conn, "op", "operator")
        self.viewer = principals.add(conn, "wall", "viewer")
        self.robots = {name: principals.add(conn, name, "robot") for name in ("r1", "r2")}
        conn.execute("COMMIT")
        conn.close()
        self._http = InProcessServer(db_path, clock=clock)
        self.port = self._http.port
        self.url = self._http.url

    def start(self) -> "NestServer":
        self._http.start(timeout=20)
        return self

    def stop(self) -> None:
        self._http.stop()

    def api(self, method: str, path: str, token: str, body=None):
        import httpx

        from host.robot.nest_client import tls_context

        return httpx.request(method, self.url + "/api/v1" + path, json=body, timeout=5, verify=tls_context(),
                             headers={"Authorization": f"Bearer {token}"})

    def start_run(self, name: str = "t1", **fields) -> dict:
        r = self.api("POST", "/runs", self.operator, {"name": name, "rate_pheromone_decay": 0.01, **fields})
        assert r.status_code == 201, r.text
        return r.json()

    def state(self, run: str = "t1") -> dict:
        r = self.api("GET", f"/runs/{run}/state?track=1000", self.viewer)
        assert r.status_code == 200, r.text
        return r.json()


@pytest.fixture
def nest_server(tmp_path):
    server = NestServer(tmp_path / "nest.db").start()
    try:
        yield server
    finally:
        server.stop()


TIMED_EPOCH = 1_800_000_000.0


@pytest.fixture
def timed_nest(tmp_path):
    """(server, now): the nest on a clock the test moves, now[0] seconds after TIMED_EPOCH (a
    robot's client given clock=lambda: now[0] then counts the same seconds)."""
    now = [0.0]
    server = NestServer(tmp_path / "nest.db", clock=lambda: TIMED_EPOCH + now[0]).start()
    try:
        yield server, now
    finally:
        server.stop()


@pytest.fixture
def virtual_robot():
    """virtual_robot(world=…, seed=…, params=…) → (robot, link): the stand-in firmware on a pty
    driving a simulated body, and the real link to it; all closed at the end."""
    import numpy as np

    from host.robot.link import Link
    from host.robot.virtual import VirtualRobot, World

    made = []

    def make(world=None, seed=0, params=None, **kw):
        rng = np.random.default_rng(seed)
        world = world or World.scattered(rng, 150)
        robot = VirtualRobot(world, rng, params, time_scale=200, **kw).start()
        link = Link(robot.path, reply_timeout=1.0)
        link.open()
        made.append((robot, link))
        return robot, link

    yield make
    for robot, link in made:
        link.close()
        robot.close()
