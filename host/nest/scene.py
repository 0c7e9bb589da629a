"""A run as a Foxglove scene: the nest's record (and a virtual trial's ground truth) as messages
of Foxglove's well-known schemas, for an MCAP file (`trial export --format mcap`, `nest export
--format mcap`) or a live Foxglove WebSocket (`trial --virtual --foxglove PORT`).

The frame is the nest's, `nest`: metres from the beacon, x east, y north, z up (the plan's and the
nest's own axes). A compass bearing h (degrees clockwise from north) is the yaw 90° − h about z.

Times: every message is stamped on the run clock, placed at the run's start: the run's
`started_at` (unix seconds, the wall clock when the run began) plus the run-clock seconds since
then (tick × tick_seconds, and t_s of a virtual trial's ground truth). In a virtual trial those
are simulated seconds, so the file's times after its first are the start's wall time plus
simulated time; in a real run they are wall time.

Topics (TOPICS below): the field (beacon, fence, floor) and the tags, read and unread, as scene
entities; each robot's estimated pose (what it reported) and, in a virtual trial, its true
pose, as PoseInFrame and FrameTransform; the pheromone waypoints as scene entities that live as
long as the nest keeps them; claims, events, pheromone choices and faults as Log messages.
"""

from __future__ import annotations

import heapq
import json
import math
from collections.abc import Iterable, Iterator
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import atomic_file
from harvester_common.units import CELL_CM

from . import records

FRAME = "nest"
TAG_SIDE_M = 0.02  # the printed tag, 20 mm
CELL_M = CELL_CM / 100.0  # a tag's marker disc: the simulator's cell, so a 2 cm tag shows at the floor's scale
PHEROMONE_M = 0.12
BEACON_RADIUS_M = 0.089  # host.robot.render.BEACON_RADIUS_CM (not imported: it loads the renderer)
BEACON_HEIGHT_M = 0.33  # host.robot.render.BEACON_HEIGHT_CM
FENCE_M = 5.0  # host.robot.body.FENCE_CM
FLOOR_HALF_M = 5.0  # host.plan.layout.FLOOR_HALF_CM: the 10 m square the tags lie on
FENCE_SEGMENTS = 120

# topic → (its Foxglove schema, what it holds); NAME: each robot's name
TOPICS: dict[str, tuple[str, str]] = {
    "/field": ("SceneUpdate", "the beacon, the robots' fence and the floor, once at the start"),
    "/tags": ("SceneUpdate", "every tag of the plan unread at the start; each claim turns its tag read"),
    "/pheromones": ("SceneUpdate", "each waypoint as laid, living until it decays below the nest's floor"),
    "/robots/NAME/pose": ("PoseInFrame", "the robot's estimated pose, as it reported it"),
    "/robots/NAME/true_pose": ("PoseInFrame", "the robot's true pose (virtual trials; once a second)"),
    "/tf": ("FrameTransform", "nest → NAME (estimated) and nest → NAME/true (virtual trials)"),
    "/claims": ("Log", "each tag the nest granted, with the robot and where it read it"),
    "/events": ("Log", "each robot event (trip decisions, finds, pheromones laid, errors)"),
    "/pheromone_choices": ("Log", "each draw of a waypoint to follow"),
    "/faults": ("Log", "each fault's begin and end (virtual trials)"),
}

GREY = (0.8, 0.8, 0.8, 1.0)
GREEN = (0.1, 0.75, 0.25, 1.0)
MAGENTA = (0.85, 0.2, 0.85, 0.75)
GOLD = (1.0, 0.75, 0.1, 1.0)
RED = (0.9, 0.15, 0.15, 1.0)
FLOOR = (0.45, 0.45, 0.45, 1.0)


class Scene:
    """The channels of one run in one Foxglove context, and how each record becomes a message."""

    def __init__(self, context, started_at: float, tick_seconds: float, pheromone_lifetime_s: float = math.inf):
        # heavy: the Foxglove SDK (a compiled extension), only for the export and the live view
        import foxglove.channels as ch
        import foxglove.messages as m

        self.m = m
        self.ch = ch
        self.context = context
        self.started_ns = round(started_at * 1e9)
        self.tick_seconds = tick_seconds
        self.pheromone_lifetime_s = pheromone_lifetime_s
        self._channels: dict[str, object] = {}
        self.counts: dict[str, int] = {}  # messages logged, by topic

    # ------------------------------------------------------------------ time and geometry

    def time_ns(self, seconds: float) -> int:
        """The run clock's `seconds` since the start, as unix nanoseconds."""
        return self.started_ns + round(seconds * 1e9)

    def tick_ns(self, tick: float) -> int:
        return self.time_ns(tick * self.tick_seconds)

    def _stamp(self, ns: int):
        return self.m.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _pose(self, x: float, y: float, z: float = 0.0, bearing_deg: float = 90.0):
        return self.m.Pose(position=self.m.Vector3(x=x, y=y, z=z), orientation=self._rotation(bearing_deg))

    def _rotation(self, bearing_deg: float):
        """A compass bearing (degrees clockwise from north) as a rotation about z from east."""
        yaw = math.radians(90.0 - bearing_deg)
        return self.m.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def _color(self, rgba):
        r, g, b, a = rgba
        return self.m.Color(r=r, g=g, b=b, a=a)

    def _channel(self, topic: str, kind: str):
        c = self._channels.get(topic)
        if c is None:
            c = self._channels[topic] = getattr(self.ch, f"{kind}Channel")(topic, context=self.context)
        return c

    def _send(self, topic: str, kind: str, message, ns: int) -> None:
        """Logs `message` (a foxglove.KIND) on `topic` at unix ns; counts it."""
        self._channel(topic, kind).log(message, log_time=ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def advertise(self, robots: list[str]) -> None:
        """Opens every topic now, before its first message: a live viewer subscribes to a topic
        when it is advertised, and would miss the message that opened it."""
        for topic, (kind, _) in TOPICS.items():
            for name in robots if "NAME" in topic else [None]:
                self._channel(topic.replace("NAME", name) if name else topic, kind)

    def _log(self, topic: str, ns: int, level: str, name: str, message: str) -> None:
        self._send(topic, "Log", self.m.Log(timestamp=self._stamp(ns), level=getattr(self.m.LogLevel, level),
                                            name=name, message=message), ns)

    def _entity(self, ns: int, id: str, meta: dict, lifetime_s: float = 0.0, **primitives):
        life = self.m.Duration.from_secs(lifetime_s) if 0 < lifetime_s < math.inf else None
        return self.m.SceneEntity(timestamp=self._stamp(ns), frame_id=FRAME, id=id, lifetime=life,
                                  metadata=[self.m.KeyValuePair(key=k, value=str(v)) for k, v in meta.items()],
                                  **primitives)

    def _update(self, topic: str, ns: int, entities: list) -> None:
        self._send(topic, "SceneUpdate", self.m.SceneUpdate(entities=entities), ns)

    # ------------------------------------------------------------------ the records

    def field(self, at_s: float = 0.0) -> None:
        """The beacon, the fence and the floor (at the start; a live view sends them again)."""
        m, ns = self.m, self.time_ns(at_s)
        beacon = self._entity(ns, "beacon", {"radius_m": BEACON_RADIUS_M}, cylinders=[m.CylinderPrimitive(
            pose=self._pose(0.0, 0.0, BEACON_HEIGHT_M / 2),
            size=m.Vector3(x=2 * BEACON_RADIUS_M, y=2 * BEACON_RADIUS_M, z=BEACON_HEIGHT_M),
            bottom_scale=1.0, top_scale=1.0, color=self._color(GOLD))])
        ring = [m.Point3(x=FENCE_M * math.cos(a), y=FENCE_M * math.sin(a), z=0.0)
                for a in (2 * math.pi * i / FENCE_SEGMENTS for i in range(FENCE_SEGMENTS))]
        fence = self._entity(ns, "fence", {"radius_m": FENCE_M}, lines=[m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineLoop, pose=self._pose(0.0, 0.0), thickness=0.03, points=ring,
            color=self._color(RED))])
        h = FLOOR_HALF_M
        floor = self._entity(ns, "floor", {"side_m": 2 * h}, lines=[m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineLoop, pose=self._pose(0.0, 0.0), thickness=0.02,
            points=[m.Point3(x=px, y=py, z=0.0) for px, py in ((-h, -h), (h, -h), (h, h), (-h, h))],
            color=self._color(FLOOR))])
        self._update("/field", ns, [beacon, fence, floor])

    def _tag(self, ns: int, tag: str, x: float, y: float, read_by: str | None):
        m = self.m
        color = self._color(GREEN if read_by else GREY)
        meta = {"tag": tag, "state": "read" if read_by else "unread"} | ({"robot": read_by} if read_by else {})
        return self._entity(ns, f"tag/{tag}", meta, cylinders=[m.CylinderPrimitive(
            pose=self._pose(x, y, 0.001), size=m.Vector3(x=CELL_M, y=CELL_M, z=0.002), bottom_scale=1.0,
            top_scale=1.0, color=self._color((*(GREEN if read_by else GREY)[:3], 0.35)))],
            cubes=[m.CubePrimitive(pose=self._pose(x, y, 0.002), size=m.Vector3(x=TAG_SIDE_M, y=TAG_SIDE_M, z=0.004),
                                   color=color)])

    def tags(self, tags: Iterable[tuple[str, float, float]], at_s: float = 0.0,
             read: dict[str, str] | None = None) -> None:
        """The tags (name, x m, y m), unread but those in `read` (tag → the robot that read it):
        the plan's at the start, all unread; a live view sends their state again."""
        ns, read = self.time_ns(at_s), read or {}
        self._update("/tags", ns, [self._tag(ns, tag, x, y, read.get(tag)) for tag, x, y in tags])

    def claim(self, row, where: dict[str, tuple[float, float]]) -> None:
        """A granted claim: its tag turns read (at its planned place, else where the robot read it)."""
        ns = self.tick_ns(row["tick"])
        x, y = where.get(row["tag"], (row["x"], row["y"]))
        self._update("/tags", ns, [self._tag(ns, row["tag"], x, y, row["robot"])])
        self._log("/claims", ns, "Info", row["robot"],
                  f"{row['robot']} read {row['tag']} at ({row['x']:.2f}, {row['y']:.2f}) m")

    def pose(self, row) -> None:
        """A pose the robot reported (its own estimate)."""
        ns = self.tick_ns(row["tick"])
        self._robot_pose(ns, f"/robots/{row['robot']}/pose", row["robot"], row["x"], row["y"], row["heading_deg"])

    def true_pose(self, p) -> None:
        """A virtual trial's ground truth sample (host.field.record.TruePose)."""
        self._robot_pose(self.time_ns(p.t_s), f"/robots/{p.robot}/true_pose", f"{p.robot}/true",
                         p.x_cm / 100.0, p.y_cm / 100.0, p.facing_deg)

    def _robot_pose(self, ns: int, topic: str, child: str, x: float, y: float, bearing: float) -> None:
        m, stamp = self.m, self._stamp(ns)
        self._send(topic, "PoseInFrame", m.PoseInFrame(timestamp=stamp, frame_id=FRAME,
                                                       pose=self._pose(x, y, 0.0, bearing)), ns)
        self._send("/tf", "FrameTransform", m.FrameTransform(
            timestamp=stamp, parent_frame_id=FRAME, child_frame_id=child, translation=m.Vector3(x=x, y=y, z=0.0),
            rotation=self._rotation(bearing)), ns)

    def event(self, row) -> None:
        ns = self.tick_ns(row["tick"])
        kind = row["kind"]
        level = "Warning" if kind == "error" else "Info"
        self._log("/events", ns, level, row["robot"], f"{row['robot']} {kind} {row['data']}")

    def pheromone(self, row) -> None:
        ns = self.tick_ns(row["laid_tick"])
        m = self.m
        entity = self._entity(ns, f"pheromone/{row['id']}", {"robot": row["robot"], "count": row["count"]},
                              lifetime_s=self.pheromone_lifetime_s, spheres=[m.SpherePrimitive(
                                  pose=self._pose(row["x"], row["y"], PHEROMONE_M / 2),
                                  size=m.Vector3(x=PHEROMONE_M, y=PHEROMONE_M, z=PHEROMONE_M),
                                  color=self._color(MAGENTA))])
        self._update("/pheromones", ns, [entity])

    def pheromone_choice(self, row) -> None:
        ns = self.tick_ns(row["tick"])
        what = "none" if row["pheromone_id"] is None else f"waypoint {row['pheromone_id']}"
        self._log("/pheromone_choices", ns, "Info", row["robot"], f"{row['robot']} drew {what} (u = {row['u']:.4f})")

    def fault(self, f: dict) -> None:
        ns = self.time_ns(f["t"])
        who = f" of {f['robot']}" if f["robot"] else ""
        self._log("/faults", ns, "Warning", f["robot"] or "trial", f"{f['kind']}{who} {f['phase']}s")


# ----------------------------------------------------------------------------- the record in time order

def timeline(conn, run, scene: Scene, plan_tags: list[tuple[str, float, float]] | None = None,
             truth: list | None = None, faults: list[dict] | None = None) -> Iterator[tuple[int, object]]:
    """(unix ns, a call that logs it) for every record of the run, in time order (ties: the
    field, then the tags, claims, poses, truth, pheromones, choices, events, faults)."""
    where = {tag: (x, y) for tag, x, y in plan_tags or ()}
    rid = run.id

    def source(rows, time_of, log):
        for r in rows:
            yield time_of(r), (lambda r=r: log(r))

    start = scene.time_ns(0.0)
    head = [(start, scene.field)] + ([(start, lambda: scene.tags(plan_tags))] if plan_tags else [])
    streams = [
        iter(head),
        source(records.claims(conn, rid), lambda r: scene.tick_ns(r["tick"]), lambda r: scene.claim(r, where)),
        source(records.poses(conn, rid), lambda r: scene.tick_ns(r["tick"]), scene.pose),
        source(truth or (), lambda p: scene.time_ns(p.t_s), scene.true_pose),
        source(records.pheromones(conn, rid), lambda r: scene.tick_ns(r["laid_tick"]), scene.pheromone),
        source(records.pheromone_choices(conn, rid), lambda r: scene.tick_ns(r["tick"]), scene.pheromone_choice),
        source(records.events(conn, rid), lambda r: scene.tick_ns(r["tick"]), scene.event),
        source(faults or (), lambda f: scene.time_ns(f["t"]), scene.fault),
    ]
    return heapq.merge(*streams, key=lambda item: item[0])


def export_mcap(db_path: Path, out: Path, run_name: str | None = None,
                plan_tags: list[tuple[str, float, float]] | None = None, truth: list | None = None,
                faults: list[dict] | None = None, source: str = "nest") -> dict:
    """Writes the run as one MCAP file at `out` (atomically: a temporary file renamed at the end);
    returns what it holds: messages per topic."""
    # heavy: the Foxglove SDK's MCAP writer
    import foxglove
    from foxglove.mcap import MCAPWriteOptions

    from harvester_common.rules import pheromone_lifetime  # heavy: the shared rules compile with numba

    out = Path(out)
    conn = records.open_readonly(db_path)
    try:
        with records.snapshot(conn, db_path):
            run = records.run(conn, run_name)
            lifetime = pheromone_lifetime(run.rate_pheromone_decay) * run.tick_seconds
            context = foxglove.Context()
            scene = Scene(context, run.started_at, run.tick_seconds, lifetime)
            try:
                with atomic_file(out, "wb") as f:
                    writer = foxglove.open_mcap(f, context=context,
                                                writer_options=MCAPWriteOptions(compression_threads=0))
                    try:
                        for _, log in timeline(conn, run, scene, plan_tags, truth, faults):
                            log()
                        writer.write_metadata("harvester.run", {
                            "run": run.name, "source": source, "distribution": run.distribution,
                            "started_at_unix_s": repr(run.started_at), "tick_seconds": repr(run.tick_seconds),
                            "clock": f"started_at plus {clock_of(run)} seconds of the run clock",
                            "frame": f"{FRAME}: metres from the beacon, x east, y north, z up",
                            "topics": json.dumps({t: f"foxglove.{k}: {what}" for t, (k, what) in TOPICS.items()},
                                                 ensure_ascii=False)})
                    finally:
                        writer.close()
            except OSError as exc:
                raise UserError(f"{out}: {exc.strerror or exc}") from None
    finally:
        conn.close()
    return {"run": run.name, "path": out, "clock": clock_of(run), "messages": dict(sorted(scene.counts.items()))}


def summary(result: dict) -> str:
    """What export_mcap wrote, for the terminal: the file, the clock, the messages per topic."""
    n = sum(result["messages"].values())
    return "\n".join([f"wrote {result['path']}: run {result['run']!r}, {n} messages on {len(result['messages'])} "
                      f"topics (times: the run's start plus {result['clock']} seconds)"]
                     + [f"  {topic:28} {count}" for topic, count in result["messages"].items()])


def clock_of(run) -> str:
    """The clock a run's ticks count: a virtual trial's run (started by the trial) runs on its
    simulated clock, any other on the wall clock."""
    return "simulated" if run.started_by == "trial" else "wall"
