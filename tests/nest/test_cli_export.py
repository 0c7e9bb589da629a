"""The operator commands (`harvester nest …`), the schema migrations, and the export of a run."""

from __future__ import annotations

import csv
import json
import sqlite3
import subprocess
import sys
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from in_process import run_here
from nest_helpers import ROOT, FakeClock, Tokens, make_db, start_run

from host.nest import db
from host.nest.app import create_app

A = Tokens.auth


def harvester(*args, check=True):
    """`harvester nest …`; as `python -m host.nest` (the same commands without loading the
    simulator's), in this process, except where the test says real=True."""
    return run_cli(*args, check=check)


def run_cli(*args, check=True, real=False):
    assert args[0] == "nest"
    if real:  # the installed entry point, in a process of its own
        r = subprocess.run([sys.executable, "-m", "sim.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    else:  # host.nest's main as `python -m host.nest` runs it, from the checkout, its output captured
        from host.nest.__main__ import main

        r = run_here(main, [str(a) for a in args[1:]], cwd=ROOT)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def test_add_robot_prints_a_token_once_and_stores_only_its_hash(tmp_path):
    path = tmp_path / "nest.db"
    out = run_cli("nest", "add-robot", "scout-1", "--db", path, real=True).stdout  # the real `harvester`
    token = out.split("token ", 1)[1].split()[0]
    assert len(token) >= 40 and "shown once" in out
    raw = b"".join(p.read_bytes() for p in tmp_path.iterdir() if p.name.startswith("nest.db"))
    assert token.encode() not in raw
    from host.nest import principals
    assert principals.lookup(db.connect(path), token).name == "scout-1"
    listing = harvester("nest", "principals", "--db", path).stdout
    assert "robot" in listing and "scout-1" in listing and token not in listing


@pytest.mark.parametrize("args, words", [
    (["nest", "add-robot", "scout-1"], "already exists"),
    (["nest", "add-robot", "bad/name"], "not valid"),
    (["nest", "revoke", "nobody"], "no active principal"),
    (["nest", "export", "no-such-run"], "no run named"),
    (["nest", "stop-run", "no-such-run"], "no run named"),
    (["nest", "serve", "--port", "70000"], "not a TCP port"),
])
def test_bad_operator_commands_exit_2_with_a_plain_message(tmp_path, args, words):
    path = tmp_path / "nest.db"
    harvester("nest", "add-robot", "scout-1", "--db", path)
    r = harvester(*args, "--db", path, check=False)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_commands_on_a_missing_or_foreign_file_exit_2(tmp_path):
    r = harvester("nest", "runs", "--db", tmp_path / "absent.db", check=False)
    assert r.returncode == 2 and "no such nest database" in r.stderr
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not a database" * 100)
    r = harvester("nest", "principals", "--db", junk, check=False)
    assert r.returncode == 2 and "not a usable nest database" in r.stderr and "Traceback" not in r.stderr


def test_runs_start_and_stop_from_the_command_line(tmp_path):
    path = tmp_path / "nest.db"
    strategy = tmp_path / "strategy.json"
    from harvester_common.params import NAMES
    strategy.write_text(json.dumps({"parameters": {n: 0.25 for n in NAMES}}))
    harvester("nest", "start-run", "field-1", "--strategy", strategy, "--distribution", "clustered", "--db", path)
    again = harvester("nest", "start-run", "field-2", "--rate-pheromone-decay", "0.1", "--db", path, check=False)
    assert again.returncode == 2 and "still running" in again.stderr
    assert "field-1" in harvester("nest", "runs", "--db", path).stdout
    harvester("nest", "stop-run", "field-1", "--db", path)
    listing = harvester("nest", "runs", "--db", path).stdout
    assert "stopped" in listing and "λ_pd=0.25" in listing


def test_the_schema_is_migrated_once_and_a_newer_schema_is_refused(tmp_path):
    path = tmp_path / "nest.db"
    conn = db.connect(path)
    assert db.schema_version(conn) == db.SCHEMA_VERSION
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    assert db.schema_version(db.connect(path)) == db.SCHEMA_VERSION  # reopening changes nothing
    raw = sqlite3.connect(path)
    raw.execute(f"PRAGMA user_version = {db.SCHEMA_VERSION + 1}")
    raw.close()
    r = harvester("nest", "principals", "--db", path, check=False)
    assert r.returncode == 2 and "newer than this" in r.stderr


def test_a_revoked_robot_is_refused_by_a_running_server(tmp_path, server_factory):
    tokens = make_db(tmp_path / "nest.db", n_robots=2)
    server = server_factory(tokens.path)
    h1, h2 = A(tokens.robots["r1"]), A(tokens.robots["r2"])
    assert httpx.get(server.url + "/api/v1/whoami", headers=h1).status_code == 200
    harvester("nest", "revoke", "r1", "--db", tokens.path)
    deadline = time.monotonic() + 30
    while httpx.get(server.url + "/api/v1/whoami", headers=h1).status_code != 401:
        assert time.monotonic() < deadline, "the revoked token still works"
        time.sleep(0.2)
    assert httpx.get(server.url + "/api/v1/whoami", headers=h2).status_code == 200


def test_openapi_command_writes_the_schema(tmp_path):
    out = tmp_path / "openapi.json"
    harvester("nest", "openapi", "-o", out)
    schema = json.loads(out.read_text())
    assert "/api/v1/runs/{run}/robots/{robot}/telemetry" in schema["paths"]


def test_export_writes_every_record_and_the_simulator_draws_it(tmp_path):
    tokens = make_db(tmp_path / "nest.db", n_robots=2)
    clock = FakeClock()
    with TestClient(create_app(tokens.path, clock=clock)) as c:
        start_run(c, tokens, "field", distribution="powerlaw", rate_pheromone_decay=0.02)
        for step in range(10):
            clock.advance_ticks(1)
            for i, robot in enumerate(("r1", "r2")):
                pose = {"seq": step, "x": 0.2 * step * (1 if i else -1), "y": 0.1 * step,
                        "heading_deg": 45.0, "state": "search"}
                events = [{"seq": step, "kind": "note", "data": {"step": step}}] if step % 5 == 0 else []
                assert c.post(f"/api/v1/runs/field/robots/{robot}/telemetry", json={"poses": [pose], "events": events},
                              headers=A(tokens.robots[robot])).status_code == 200
        c.post("/api/v1/runs/field/robots/r1/claims", json={"tag": "7", "request_id": "a", "x": -1.8, "y": 0.9},
               headers=A(tokens.robots["r1"]))
        c.post("/api/v1/runs/field/robots/r1/pheromones", json={"x": -1.8, "y": 0.9, "count": 3, "request_id": "a"},
               headers=A(tokens.robots["r1"]))
        c.post("/api/v1/runs/field/robots/r2/pheromone-choice", json={}, headers=A(tokens.robots["r2"]))
        c.post("/api/v1/runs/field/stop", headers=A(tokens.operator))

    out = tmp_path / "export"
    printed = harvester("nest", "export", "field", "--db", tokens.path, "-o", out, "--png").stdout
    assert "run.png" in printed
    poses = list(csv.DictReader((out / "poses.csv").open()))
    assert len(poses) == 20 and {p["robot"] for p in poses} == {"r1", "r2"}
    assert poses[-1]["x_cell"] == str(62 + round(1.8 / 0.08))  # 8 cm cells, nest at cell 62
    log = [json.loads(line) for line in (out / "log.jsonl").open()]
    assert [r["tick"] for r in log] == sorted(r["tick"] for r in log)
    kinds = {r["type"] for r in log}
    assert kinds == {"pose", "event", "claim", "pheromone", "pheromone_choice"}
    assert sum(r["type"] == "event" for r in log) == 4 and len(log) == 20 + 4 + 3
    meta = json.loads((out / "run.json").read_text())
    assert meta["run"]["status"] == "stopped" and meta["robots"] == ["r1", "r2"]
    assert meta["counts"] == {"poses": 20, "events": 4, "claims": 1, "pheromones": 1, "pheromone_choices": 1}
    assert meta["grid"] == {"width": 125, "height": 125, "nest": [62, 62], "cell_m": 0.08}
    assert meta["clock"]["name"] == "wall"  # a real run's times are the nest's wall clock
    trace = list(csv.reader((out / "trace.csv").open()))
    from sim import kernel
    assert trace[0] == ["tick", "robot", "x", "y", "kind"]
    assert {int(r[4]) for r in trace[1:]} == {kernel.TR_STEP, kernel.TR_FIND, kernel.TR_PHEROMONE}
    from PIL import Image
    with Image.open(out / "run.png") as im:
        assert im.size[0] > 300 and len(im.convert("L").getcolors()) > 10  # a real picture


def test_a_new_migration_upgrades_an_existing_file_and_keeps_its_data(tmp_path, monkeypatch):
    path = tmp_path / "nest.db"
    tokens = make_db(path, n_robots=1)
    v = db.SCHEMA_VERSION
    monkeypatch.setattr(db, "MIGRATIONS", db.MIGRATIONS + ("ALTER TABLE poses ADD COLUMN battery_v REAL;",))
    monkeypatch.setattr(db, "SCHEMA_VERSION", v + 1)
    conn = db.connect(path)
    assert db.schema_version(conn) == v + 1
    assert "battery_v" in [r[1] for r in conn.execute("PRAGMA table_info(poses)")]
    from host.nest import principals
    assert principals.lookup(conn, tokens.robots["r1"]).name == "r1"


@pytest.mark.slow
def test_the_documented_operator_flow_works_end_to_end(tmp_path, server_factory):
    """README's quick start: tokens from the commands, a served run, the export."""
    path = tmp_path / "nest.db"

    def token_of(*args):
        return harvester(*args, "--db", path).stdout.split("token ", 1)[1].split()[0]
    operator = token_of("nest", "add-operator", "alice")
    robot = token_of("nest", "add-robot", "r1")
    viewer = token_of("nest", "add-viewer", "wall")
    server = server_factory(path)
    r = httpx.post(server.url + "/api/v1/runs", json={"name": "trial-1", "distribution": "powerlaw",
                                                     "rate_pheromone_decay": 0.05}, headers=A(operator))
    assert r.status_code == 201
    run = httpx.get(server.url + "/api/v1/runs/current", headers=A(robot)).json()["name"]
    r = httpx.post(f"{server.url}/api/v1/runs/{run}/robots/r1/telemetry", headers=A(robot),
                   json={"poses": [{"seq": 0, "x": 0.5, "y": 0.5, "heading_deg": 10.0, "state": "travel"}]})
    assert r.json()["poses_stored"] == 1
    assert httpx.get(f"{server.url}/api/v1/runs/{run}/state", headers=A(viewer)).json()["robots"][0]["name"] == "r1"
    harvester("nest", "stop-run", "trial-1", "--db", path)  # while the server runs
    assert httpx.get(f"{server.url}/api/v1/runs/{run}", headers=A(robot)).json()["status"] == "stopped"
    out = tmp_path / "trial-1"
    harvester("nest", "export", "trial-1", "--db", path, "-o", out)
    assert json.loads((out / "run.json").read_text())["counts"]["poses"] == 1


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs the openssl command")
def test_serve_over_tls_keeps_tokens_off_the_wire(tmp_path, server_factory):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", cert,
                    "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True, timeout=60)
    tokens = make_db(tmp_path / "nest.db", n_robots=1)
    server = server_factory(tokens.path, "--tls-cert", str(cert), "--tls-key", str(key))
    assert server.url.startswith("https://")
    r = httpx.get(server.url + "/api/v1/whoami", headers=A(tokens.robots["r1"]), verify=server.verify)
    assert r.json() == {"name": "r1", "role": "robot"}
    with pytest.raises(httpx.HTTPError):  # plain HTTP is not answered
        httpx.get(server.url.replace("https", "http") + "/api/v1/health", timeout=5)
    r = harvester("nest", "serve", "--db", tokens.path, "--tls-cert", cert, check=False)
    assert r.returncode == 2 and "go together" in r.stderr
