"""`trial --virtual --foxglove PORT`: the trial as it runs, on a Foxglove WebSocket server, with
the same topics and messages as its MCAP export (host.nest.scene).

The trial's conductor calls step() at each sample of the ground truth (each simulated second):
what the nest's database gained since the last step (read through host.nest.records, by row id),
the new true poses and faults. A viewer that connects late misses what was sent before it
subscribed, so the field and the tags' state are sent again every REPEAT_S simulated seconds.
"""

from __future__ import annotations

from pathlib import Path

from harvester_common.errors import UserError
from host.nest import records
from host.nest.scene import Scene

from .record import TruePose

REPEAT_S = 5.0
TABLES = ("claims", "poses", "pheromones", "pheromone_choices", "events")  # the order a step logs them in


class LiveView:
    def __init__(self, port: int, host: str, db_path: Path, run_name: str, robots: list[str],
                 plan_tags: list[tuple[str, float, float]]):
        # heavy: the Foxglove SDK (its WebSocket server)
        import foxglove

        from sim.decisions import pheromone_lifetime  # heavy: the simulator's rules compile with numba

        self.records = records
        self.db_path = Path(db_path)
        self.conn = records.open_readonly(self.db_path)
        self.run = records.run(self.conn, run_name)
        self.context = foxglove.Context()
        self.scene = Scene(self.context, self.run.started_at, self.run.tick_seconds,
                           pheromone_lifetime(self.run.rate_pheromone_decay) * self.run.tick_seconds)
        self.scene.advertise(robots)
        try:
            self.server = foxglove.start_server(name=f"harvester {run_name}", host=host, port=port,
                                                context=self.context)
        except Exception as exc:  # the SDK's own error type for a port it cannot bind
            self.conn.close()
            raise UserError(f"--foxglove {port}: cannot serve on {host}:{port} ({exc})") from None
        self.host = host
        self.tags = list(plan_tags)
        self.where = {tag: (x, y) for tag, x, y in self.tags}
        self.read: dict[str, str] = {}  # tag → the robot that read it
        self.unplanned: dict[str, tuple[float, float]] = {}  # tags read that the plan lacks: where read
        self.cursor = {table: 0 for table in TABLES}  # the last row id sent, by table
        self.truth_sent: dict[str, int] = {}
        self.faults_sent = 0
        self.next_repeat = 0.0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.server.port}"

    def _claim(self, row) -> None:
        self.read[row["tag"]] = row["robot"]
        if row["tag"] not in self.where:
            self.unplanned[row["tag"]] = (row["x"], row["y"])
        self.scene.claim(row, self.where)

    def step(self, now: float, truth: dict, facing: dict, faults: list[dict]) -> None:
        """Sends what is new at simulated second `now`, in time order."""
        scene, rid = self.scene, self.run.id
        if now >= self.next_repeat:
            scene.field(now)
            scene.tags(self.tags + [(t, x, y) for t, (x, y) in self.unplanned.items()], now, self.read)
            self.next_repeat = now + REPEAT_S
        new = []  # (unix ns, order, the call that sends it)
        send = {"claims": (self._claim, "tick"), "poses": (scene.pose, "tick"),
                "pheromones": (scene.pheromone, "laid_tick"), "pheromone_choices": (scene.pheromone_choice, "tick"),
                "events": (scene.event, "tick")}
        with self.records.snapshot(self.conn, self.db_path):
            for table, (fn, tick) in send.items():
                for row in getattr(self.records, table)(self.conn, rid, self.cursor[table]):
                    self.cursor[table] = max(self.cursor[table], row["id"])
                    new.append((scene.tick_ns(row[tick]), len(new), lambda fn=fn, row=row: fn(row)))
        for name, pts in truth.items():
            sent = self.truth_sent.get(name, 0)
            for (t, x, y), f in zip(pts[sent:], facing[name][sent:]):
                p = TruePose(t, name, x, y, f)
                new.append((scene.time_ns(t), len(new), lambda p=p: scene.true_pose(p)))
            self.truth_sent[name] = len(pts)
        for f in faults[self.faults_sent:]:
            f = {"kind": f["kind"], "phase": f["phase"], "t": f["t"], "robot": f["robot"]}
            new.append((scene.time_ns(f["t"]), len(new), lambda f=f: scene.fault(f)))
        self.faults_sent = len(faults)
        for _, _, fn in sorted(new, key=lambda item: item[:2]):
            fn()

    def close(self) -> None:
        self.server.stop()
        self.conn.close()
