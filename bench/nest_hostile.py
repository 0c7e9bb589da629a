"""What the nest holds under hostile clients, measured on loopback (host/nest/README.md).

    .venv/bin/python bench/nest_hostile.py [--poses 500000] [--streams 100] [--slow 1000]

It starts `harvester nest serve` on a fresh database in a temporary folder and measures:
1. streams: a run with --poses poses; --streams event streams opened from after_pose=0 (13
   viewer tokens, the per-token limit is 8) and held for 10 s: the server's memory before and
   during, /health latency meanwhile, and the SQL cost of one poll on that run and on an empty one;
2. slow clients: --slow connections that never finish their request, while one robot posts
   telemetry twice a second: the robot's latency and failures, and how long until the server
   has cut every slow connection off.
"""

from __future__ import annotations

import argparse
import resource
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from host.nest import db, principals, records, store  # noqa: E402
from host.nest.inprocess import free_loopback_port  # noqa: E402


def serve(path: Path, port: int, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "host.nest", "serve", "--db", str(path), "--port", str(port),
                             *extra], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    for _ in range(300):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit("the server did not start")


def rss_mb(proc) -> float:
    return psutil.Process(proc.pid).memory_info().rss / 1e6


def poll(conn, now, name, after_pose, after_claim):
    """What one poll of /stream reads (the `changes` of host/nest/app.py's stream)."""
    r = store.get_run(conn, name)
    tick = r.tick(now)
    return (r.to_json(now), tick, store.poses_since(conn, r, after_pose), store.claims_since(conn, r, after_claim),
            [store.waypoint_json(w, r, tick, s) for w, s in store.live_pheromones(conn, r, tick)])


def vm_steps(conn, fn) -> int:
    count = [0]

    def tick():
        count[0] += 1
        return 0
    conn.set_progress_handler(tick, 1)
    conn.execute("BEGIN")
    fn()
    conn.execute("COMMIT")
    conn.set_progress_handler(None, 1)
    return count[0]


def streams(tmp: Path, poses: int, n: int) -> None:
    path = tmp / "streams.db"
    conn = db.connect(path)
    conn.execute("BEGIN")
    op = principals.add(conn, "op", "operator")
    viewers = [principals.add(conn, f"wall{i}", "viewer") for i in range((n + 7) // 8)]
    store.start_run(conn, time.time(), name="empty", started_by="op", rate_pheromone_decay=0.1)
    store.stop_run(conn, time.time(), "empty")
    # the big run began long enough ago for its poses, six robots' a tick (pose i at tick i / 6),
    # stored through the nest's own telemetry write, 500 of a robot's at a time
    now = time.time()
    start = now - poses / 6 * store.DEFAULT_TICK_SECONDS - 1.0
    run = store.start_run(conn, start, name="big", started_by="op", rate_pheromone_decay=0.1)
    for first in range(0, poses, 6 * 500):
        for robot in range(6):
            batch = [{"seq": i // 6, "x": 0.5, "y": 0.5, "heading_deg": 0.0, "state": "search",
                      "age_s": now - (start + i / 6 * store.DEFAULT_TICK_SECONDS)}
                     for i in range(first + robot, min(poses, first + 6 * 500), 6)]
            store.add_telemetry(conn, now, "big", f"r{robot}", batch, [])
    conn.execute("COMMIT")
    last = records.last_id(conn, "poses", run.id)
    now = time.time()
    print(f"SQL cost of one poll (VM steps): empty run {vm_steps(conn, lambda: poll(conn, now, 'empty', 0, 0))}, "
          f"{poses:,}-pose run idle {vm_steps(conn, lambda: poll(conn, now, 'big', last, 0))}, "
          f"from after_pose=0 {vm_steps(conn, lambda: poll(conn, now, 'big', 0, 0))}")
    t0 = time.perf_counter()
    for _ in range(20):
        conn.execute("BEGIN")
        poll(conn, now, "big", last, 0)
        conn.execute("COMMIT")
    idle_ms = (time.perf_counter() - t0) / 20 * 1e3
    print(f"time of an idle poll on the {poses:,}-pose run: {idle_ms:.3f} ms")
    conn.close()
    port = free_loopback_port()
    proc = serve(path, port)
    try:
        before = rss_mb(proc)
        stop = threading.Event()
        first = []

        def follow(token):
            try:
                with httpx.stream("GET", f"http://127.0.0.1:{port}/api/v1/runs/big/stream?after_pose=0",
                                  headers={"Authorization": f"Bearer {token}"}, timeout=30) as r:
                    for line in r.iter_lines():
                        if line.startswith("data:"):
                            first.append(len(line))
                        if stop.is_set():
                            return
            except httpx.HTTPError:
                return  # the server stopped
        threads = [threading.Thread(target=follow, args=(viewers[i // 8],), daemon=True) for i in range(n)]
        for t in threads:
            t.start()
        peak, health = before, []
        end = time.monotonic() + 10
        while time.monotonic() < end:
            t0 = time.perf_counter()
            httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=30)
            health.append((time.perf_counter() - t0) * 1e3)
            peak = max(peak, rss_mb(proc))
            time.sleep(0.25)
        cpu = psutil.Process(proc.pid).cpu_percent(interval=2.0)
        print(f"{n} streams from after_pose=0 on {poses:,} poses: {len(first)} first updates, server memory "
              f"{before:.0f} MB before, {peak:.0f} MB at most while held; /health median "
              f"{statistics.median(health):.1f} ms, max {max(health):.1f} ms; server CPU with {n} idle streams "
              f"{cpu:.0f} % of a core")
        stop.set()
    finally:
        proc.terminate()
        proc.wait(30)


def slow_clients(tmp: Path, n: int) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, max(soft, n + 500)), hard))
    path = tmp / "slow.db"
    conn = db.connect(path)
    conn.execute("BEGIN")
    op = principals.add(conn, "op", "operator")
    robot = principals.add(conn, "r1", "robot")
    conn.execute("COMMIT")
    conn.close()
    port = free_loopback_port()
    proc = serve(path, port)
    try:
        httpx.post(f"http://127.0.0.1:{port}/api/v1/runs", json={"name": "t1", "rate_pheromone_decay": 0.1},
                   headers={"Authorization": f"Bearer {op}"}, timeout=10)
        held, opened_at = [], {}
        poller = select.poll()
        for i in range(n):
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=5)
                s.sendall(b"POST /api/v1/runs HTTP/1.1\r\nHost: nest\r\nX-Slow: ")
                held.append(s)
                opened_at[s.fileno()] = time.monotonic()
                poller.register(s, select.POLLIN | select.POLLHUP)
            except OSError:
                pass
        closed = {}

        def watch(timeout_ms):
            for fd, _ in poller.poll(timeout_ms):
                closed[fd] = time.monotonic() - opened_at[fd]
                poller.unregister(fd)
        latencies, failures = [], 0
        with httpx.Client(headers={"Authorization": f"Bearer {robot}"}, timeout=10) as c:
            for seq in range(20):
                watch(0)
                t0 = time.perf_counter()
                try:
                    r = c.post(f"http://127.0.0.1:{port}/api/v1/runs/t1/robots/r1/telemetry",
                               json={"poses": [{"seq": seq, "x": 0, "y": 0, "heading_deg": 0, "state": "search"}]})
                    failures += r.status_code != 200
                except httpx.HTTPError:
                    failures += 1
                latencies.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.5)
        end = time.monotonic() + 60
        while len(closed) < len(held) and time.monotonic() < end:
            watch(200)
        print(f"{len(held)} unfinished requests held open: robot telemetry {20 - failures} of 20 acknowledged, "
              f"latency median {statistics.median(latencies):.1f} ms, max {max(latencies):.1f} ms; "
              f"{len(closed)} of {len(held)} cut off by the server, each {min(closed.values()):.1f} to "
              f"{max(closed.values()):.1f} s after it opened")
        for s in held:
            s.close()
    finally:
        proc.terminate()
        proc.wait(30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=500_000)
    ap.add_argument("--streams", type=int, default=100)
    ap.add_argument("--slow", type=int, default=1000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        streams(Path(tmp), args.poses, args.streams)
        slow_clients(Path(tmp), args.slow)


if __name__ == "__main__":
    main()
