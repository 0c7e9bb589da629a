"""Load benchmark of the nest server on loopback: N simulated robots each post telemetry at
R Hz for S seconds (default: 768 robots, the paper's largest swarm, at 2 Hz for 60 s).

    .venv/bin/python bench/nest_load.py [--robots 768] [--rate 2] [--seconds 60]

It starts `harvester nest serve` on a fresh database in a temporary folder on 127.0.0.1, gives
every robot its own token and keep-alive connection, and sends each robot's posts on a fixed
schedule (random phase). Reports: requests sent, acknowledged and stored (nothing may be lost),
the latency median / p90 / p99 / max measured from the moment each request was due (so a
backlog counts against the server), and the sustained request rate. The load generator is a
small asyncio HTTP/1.1 client, to keep the client's own CPU cost low on a 2-core machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from host.nest import db, principals, records  # noqa: E402
from host.nest.inprocess import free_loopback_port  # noqa: E402


def wait_healthy(port: int, proc, timeout: float = 60.0) -> None:
    import httpx
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"the nest server exited with {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.1)
    raise SystemExit("the nest server did not start")


class Robot:
    """One robot's keep-alive connection, posting a pose on its schedule."""

    def __init__(self, name: str, token: str, port: int, run: str):
        self.name, self.token, self.port = name, token, port
        self.path = f"/api/v1/runs/{run}/robots/{name}/telemetry"
        self.latencies: list[float] = []  # from when the request was due
        self.service: list[float] = []  # from when it was sent
        self.acked = 0
        self.sent = 0
        self.errors: list[str] = []

    def request(self, seq: int, x: float, y: float) -> bytes:
        body = json.dumps({"poses": [{"seq": seq, "t": seq * 0.5, "x": x, "y": y,
                                      "heading_deg": (seq * 13) % 360, "state": "search"}]}).encode()
        head = (f"POST {self.path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {self.token}\r\n"
                f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n").encode()
        return head + body

    async def run(self, start: float, period: float, count: int, rng: random.Random) -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", self.port)
        try:
            phase = rng.uniform(0, period)
            x, y = 0.0, 0.0
            for seq in range(count):
                due = start + phase + seq * period
                delay = due - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                x = min(4.9, max(-4.9, x + rng.uniform(-0.08, 0.08)))
                y = min(4.9, max(-4.9, y + rng.uniform(-0.08, 0.08)))
                sent_at = time.perf_counter()
                writer.write(self.request(seq, x, y))
                self.sent += 1
                status, body = await read_response(reader)
                done = time.perf_counter()
                if status == 200 and json.loads(body)["poses_stored"] == 1:
                    self.acked += 1
                    self.latencies.append(done - due)
                    self.service.append(done - sent_at)
                else:
                    self.errors.append(f"{status}: {body[:200]!r}")
        finally:
            writer.close()


async def read_response(reader) -> tuple[int, bytes]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split(" ", 2)[1])
    length = 0
    for line in lines[1:]:
        if line.lower().startswith("content-length:"):
            length = int(line.split(":", 1)[1])
    return status, await reader.readexactly(length)


def percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100 * (len(values) - 1))))]


async def drive(robots: list[Robot], rate: float, seconds: float, seed: int) -> float:
    start = time.perf_counter() + 1.0  # time for every connection to open first
    count = int(round(rate * seconds))
    rng = random.Random(seed)
    tasks = [asyncio.create_task(r.run(start, 1.0 / rate, count, random.Random(rng.random())))
             for r in robots]
    await asyncio.gather(*tasks)
    return time.perf_counter() - start


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=768)
    ap.add_argument("--rate", type=float, default=2.0, help="posts per robot per second")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--server-args", default="", help="extra options of `nest serve`, e.g. "
                                                      "'--loop asyncio --http h11'")
    args = ap.parse_args(argv)
    if not (1 <= args.robots <= 2000 and 0 < args.rate <= 20 and 0 < args.seconds <= 600):
        raise SystemExit("bounded benchmark: 1-2000 robots, rate ≤ 20 Hz, at most 600 s")

    with tempfile.TemporaryDirectory(prefix="nest-bench-") as tmp:
        path = Path(tmp) / "nest.db"
        conn = db.connect(path)
        conn.execute("BEGIN")
        op = principals.add(conn, "bench-operator", "operator")
        tokens = {f"r{i:03d}": principals.add(conn, f"r{i:03d}", "robot") for i in range(args.robots)}
        conn.execute("COMMIT")
        conn.close()
        port = free_loopback_port()
        proc = subprocess.Popen([sys.executable, "-m", "host.nest", "serve", "--db", str(path),
                                 "--port", str(port), *args.server_args.split()], cwd=ROOT, stdout=subprocess.DEVNULL)
        try:
            wait_healthy(port, proc)
            import httpx
            r = httpx.post(f"http://127.0.0.1:{port}/api/v1/runs",
                           json={"name": "bench", "rate_pheromone_decay": 0.05},
                           headers={"Authorization": f"Bearer {op}"})
            r.raise_for_status()
            robots = [Robot(n, t, port, "bench") for n, t in tokens.items()]
            server = psutil.Process(proc.pid)
            server_cpu0, cpu0 = sum(server.cpu_times()[:2]), os.times()
            load0 = os.getloadavg()[0]
            elapsed = asyncio.run(drive(robots, args.rate, args.seconds, args.seed))
            server_cpu, cpu1 = sum(server.cpu_times()[:2]) - server_cpu0, os.times()
            load1 = os.getloadavg()[0]
        finally:
            proc.terminate()
            proc.wait(timeout=30)
        reader = records.open_readonly(path)
        stored = records.counts(reader, records.run(reader, "bench").id)["poses"]
        reader.close()

    lat = [x for r in robots for x in r.latencies]
    svc = [x for r in robots for x in r.service]
    sent = sum(r.sent for r in robots)
    acked = sum(r.acked for r in robots)
    errors = [e for r in robots for e in r.errors]
    result = {
        "server_args": args.server_args, "robots": args.robots, "rate_hz": args.rate, "seconds": args.seconds, "cpus": os.cpu_count(),
        "sent": sent, "acknowledged": acked, "stored": stored, "errors": len(errors),
        "elapsed_s": round(elapsed, 2), "sustained_rps": round(acked / elapsed, 1),
        "latency_ms": {k: round(1000 * v, 2) for k, v in (
            ("median", statistics.median(lat)), ("p90", percentile(lat, 90)),
            ("p99", percentile(lat, 99)), ("max", max(lat)))} if lat else {},
        "service_ms": {k: round(1000 * v, 2) for k, v in (
            ("median", statistics.median(svc)), ("p99", percentile(svc, 99)))} if svc else {},
        "client_cpu_s": round((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system), 1),
        "server_cpu_s": round(server_cpu, 1),
        "server_cpu_ms_per_request": round(1000 * server_cpu / max(acked, 1), 3),
        "load_average_before_after": [round(load0, 2), round(load1, 2)],  # the machine is shared
    }
    print(json.dumps(result, indent=2))
    if errors:
        print("first errors:", errors[:5], file=sys.stderr)
    lost = acked - stored if stored < acked else 0
    print(f"{args.robots} robots × {args.rate:g} Hz × {args.seconds:g} s: {acked}/{sent} acknowledged, "
          f"{stored} stored ({'nothing lost' if not lost and acked == sent else f'{sent - stored} missing'}); "
          f"latency median {result['latency_ms'].get('median')} ms, p99 {result['latency_ms'].get('p99')} ms; "
          f"{result['sustained_rps']} requests/s; server CPU {result['server_cpu_ms_per_request']} ms/request; "
          f"load average {load0:.2f} → {load1:.2f}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if acked == sent == stored else 1


if __name__ == "__main__":
    sys.exit(main())
