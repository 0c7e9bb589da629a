"""A virtual field trial: N robots, each the unmodified robot app driving its own firmware over its
own serial port, on one floor of tags (a field plan), against one real nest server — the paper's
physical experiment (spec §7) rehearsed without hardware.

Everything runs on one simulated clock (host.field.clock): the world, every robot's app and its
firmware, and the nest's run clock (the in-process server's clock is the trial's, so pheromones
decay and ticks count in simulated time). The result depends on the seed only, never on
`speed` or the machine's load.

The record (trial.json), the nest's export and the report (report.md, host.field.report) go to
the trial's folder, beside the nest's database file (nest.db), so `harvester nest export` and
`harvester trial report` work on a virtual trial exactly as on a real one.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harvester_common.bounds import check_port_free
from harvester_common.errors import UserError
from harvester_common.params import as_dict
from harvester_common.storage import write_json_atomic
from host.calibration.virtual import VirtualCalibration
from host.nest import db, principals, records, store
from host.nest.inprocess import InProcessServer, InProcessTransport
from host.nest.principals import NAME_PATTERN
from host.plan.folder import write_plan
from host.plan.layout import Plan, plan_tags_of
from host.robot.app import AppOptions, RobotApp
from host.robot.beacon import virtual_calibration
from host.robot.localisation import Pose
from host.robot.nest_client import NestClient
from sim.field_effects import field_reading
from sim.progress import quiet
from sim.strategy import DEFAULT_STRATEGY, Strategy, load_strategy
from tqdm import tqdm

from .clock import Killed, SimClock
from .emulated import EmulatedField, build
from .fence import FenceWatch
from .live import LiveView
from .profile import DEFAULT_PROFILE, IDEAL, RobotProfile, load_profile
from .record import write_truth
from .report import clock_words, plan_words, write_trial_outputs
from .world import Field, FieldRobot

log = logging.getLogger(__name__)

START_RING_CM = 50.0  # robots start on a ring this far from the beacon, facing out
TRUTH_EVERY_S = 1.0  # how often the ground truth (true poses) is sampled
PREDICTION_RUNS = 100
FAULT_KINDS = ("kill-app", "kill-nest", "unplug", "hide-beacon")
MAX_ROBOTS = 64
# The positions a robot reports are its estimates, which err by metres far out (README: the virtual
# iAnt): the run takes them on three times the floor, not only on the 10 m square the tags lie on.
RUN_ARENA = {"width_m": 30.0, "height_m": 30.0}
MIN_TRIAL_S = 30.0  # the shortest trial: the report's clock counts whole 0.5 s ticks, a robot's first trip takes ~10 s
DURABILITY = {"power-loss": "full", "crash": "normal"}  # → the SQLite files' sync (host.nest.db.connect)
DRAIN_TRIES = 3  # flushes of a robot's outbox at the trial's end before what is left counts as lost


@dataclass(frozen=True)
class Fault:
    """Something a real trial meets, at `at` simulated seconds, lasting `duration` seconds (the
    restart delay of a killed app or nest, an unplugged cable, a hidden beacon)."""
    kind: str
    at: float
    duration: float
    robot: int | None = None  # 0-based, for kill-app and unplug

    @classmethod
    def parse(cls, text: str, robots: int) -> "Fault":
        """KIND@SECONDS+DURATION[:ROBOT], e.g. kill-app@120+30:2 (robot 2 is the second robot)."""
        try:
            kind, rest = text.split("@", 1)
            robot = None
            if ":" in rest:
                rest, r = rest.split(":", 1)
                robot = int(r) - 1
            at, duration = (float(v) for v in rest.split("+", 1))
        except ValueError:
            raise UserError(f"--fault {text!r}: write KIND@SECONDS+DURATION[:ROBOT], e.g. kill-app@120+30:2") from None
        fault = cls(kind, at, duration, robot)
        fault.check(robots)
        return fault

    def check(self, robots: int) -> None:
        if self.kind not in FAULT_KINDS:
            raise UserError(f"fault {self.kind!r}: choose from {', '.join(FAULT_KINDS)}")
        if not (math.isfinite(self.at) and math.isfinite(self.duration) and self.at >= 0 and self.duration > 0):
            raise UserError(f"fault {self.kind}: the time and duration must be finite, the duration positive")
        needs_robot = self.kind in ("kill-app", "unplug")
        if needs_robot and (self.robot is None or not 0 <= self.robot < robots):
            raise UserError(f"fault {self.kind}: name a robot 1…{robots} (…:ROBOT)")
        if not needs_robot and self.robot is not None:
            raise UserError(f"fault {self.kind}: concerns no single robot")

    @property
    def target(self) -> tuple:
        """What the fault takes away: a robot (its app or its cable), the nest, the beacon."""
        return ("robot", self.robot) if self.kind in ("kill-app", "unplug") else (self.kind,)

    def overlaps(self, other: "Fault") -> bool:
        return self.target == other.target and self.at < other.at + other.duration and other.at < self.at + self.duration

    def describe(self) -> str:
        return f"{self.kind}@{self.at:g}+{self.duration:g}" + ("" if self.robot is None else f":{self.robot + 1}")


def check_faults(faults: list[Fault]) -> None:
    """Two faults on one thing at once (two nest outages, an app killed while its cable is out)
    have no single meaning: the second begin or end would act on a state the first changed."""
    for i, a in enumerate(faults):
        for b in faults[i + 1:]:
            if a.overlaps(b):
                raise UserError(f"--fault {a.describe()} and --fault {b.describe()} overlap in time on the same "
                                f"{'robot' if a.target[0] == 'robot' else a.target[0].split('-')[-1]}: "
                                "give them one after the other")


@dataclass
class TrialOptions:
    robots: int
    plan: Plan
    seed: int
    minutes: float
    out: Path
    speed: float | None = None  # simulated seconds per wall second; None: as fast as the machine goes
    strategy_path: Path | None = None
    faults: list[Fault] = field(default_factory=list)
    progress: bool = True
    prediction_runs: int = PREDICTION_RUNS
    # the prediction's model (host.field.report.prediction_model): auto, the profile's field reading
    # when it was measured (else paper); paper: the `iant` error and none of the field's effects; or a profile's reading
    prediction_model: str = "auto"
    port: int = 0  # the nest server's loopback port (0: any free one)
    on_start: object = None  # callable(trial) once the nest serves (tests, the dashboard)
    firmware: str = "standin"  # or "emulated": the real Uno image in simavr, one harness per robot
    profile: RobotProfile | None = None  # the virtual robots' physical error (host.field.profile);
    # None: iant-2015 with the stand-in firmware, ideal with the emulated one (whose motion is simavr's)
    calibration: bool = False  # the calibration rounds (host.calibration) instead of foraging
    hold_s: float = 0.0  # a calibrating robot's pause at each stop (the virtual operator marks at once)
    calibration_rounds: int | None = 20  # per robot (the paper's 20 trials); None: until `minutes`
    foxglove: int | None = None  # a port: stream the trial live on a Foxglove WebSocket (host.field.live)
    foxglove_host: str = "127.0.0.1"  # loopback only, unless asked
    run_name: str | None = None  # the run's name in the nest and the report; None: --out's folder name
    decode_every_frame: bool = False  # the down cameras' bare frames decoded too (host.robot.virtual.DownView)
    # What the robots' outboxes and the nest's database survive: "power-loss" (fsynced commits, as a real
    # robot's and a real nest's) or "crash" (a commit reaches the operating system: it survives a killed
    # app or nest, the faults a trial applies, but not the power loss of the trial's machine)
    durability: str = "power-loss"
    # An ablation, virtual only: the robots' rangers do not see one another, so they never meet or
    # avoid one another (the field without its congestion; the beacon is still seen)
    robots_pass_through: bool = False
    # The robots' apps reach the nest over its loopback TCP port (HTTP/1.1 through uvicorn), not by
    # calling its app in this process (host.nest.inprocess.InProcessTransport): the same records,
    # a millisecond more a request (bench/field_trial.py --compare-hop measures both)
    robots_over_tcp: bool = False

    def check(self) -> None:
        if not 1 <= self.robots <= MAX_ROBOTS:
            raise UserError(f"--robots must be 1…{MAX_ROBOTS}, got {self.robots}")
        if not (math.isfinite(self.minutes) and MIN_TRIAL_S / 60.0 <= self.minutes <= 24 * 60):
            raise UserError(f"--minutes must be {MIN_TRIAL_S / 60.0:g}…1440 (half a minute to a day)")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise UserError("--speed must be a positive number or max")
        if not 0 <= self.seed < 2**63:
            raise UserError("--seed must be a non-negative integer")
        if self.prediction_model not in ("auto", "paper"):
            field_reading(self.prediction_model)  # a profile without a field reading is refused here
        if not 0 <= self.port <= 65535:
            raise UserError(f"--port must be 0 (any free one) or 1…65535, got {self.port}")
        if self.firmware not in ("standin", "emulated"):
            raise UserError(f"--firmware {self.firmware!r}: standin or emulated")
        if self.calibration and self.faults:
            raise UserError("--calibration takes no --fault: a restarted robot would number its rounds again")
        if self.profile is None:
            self.profile = load_profile(DEFAULT_PROFILE) if self.firmware == "standin" else IDEAL
        if self.firmware == "emulated" and not self.profile.moves_exactly:
            raise UserError(f"--robot-profile {self.profile.name}: its wheel, drive and compass errors need the "
                            "stand-in firmware (the emulated robot's motion is simavr's); use --robot-profile ideal")
        if self.durability not in DURABILITY:
            raise UserError(f"--durability {self.durability!r}: {' or '.join(DURABILITY)}")
        if self.calibration_rounds is not None and not 1 <= self.calibration_rounds <= 10_000:
            raise UserError("--calibration-rounds must be 1…10000")
        if not (math.isfinite(self.hold_s) and 0 <= self.hold_s <= 600):
            raise UserError("--hold-seconds must be 0…600")
        if self.foxglove is not None and not 1 <= self.foxglove <= 65535:
            raise UserError(f"--foxglove must be a TCP port 1…65535, got {self.foxglove}")
        for f in self.faults:
            f.check(self.robots)
            if self.firmware == "emulated" and f.kind == "unplug":
                raise UserError("fault unplug: needs the stand-in firmware (the emulator's pty cannot be pulled)")
        for f in self.faults:
            if f.at >= self.minutes * 60.0:
                raise UserError(f"--fault {f.describe()}: begins at or after the trial's end ({self.minutes * 60.0:g} s)")
        check_faults(self.faults)


class Trial:
    def __init__(self, options: TrialOptions):
        options.check()
        self.o = options
        self.out = Path(options.out)
        self.strategy: Strategy = load_strategy(options.strategy_path or DEFAULT_STRATEGY)
        self.names = [f"r{i + 1}" for i in range(options.robots)]
        self.clock = SimClock(speed=options.speed)
        self.seeds = np.random.SeedSequence(options.seed).spawn(options.robots + 1)
        self.field = Field(options.plan.world_tags(options.seed), pass_through=options.robots_pass_through)
        self.robots: list[FieldRobot] = []
        self.parts: dict[int, object] = {}
        self.apps: dict[int, object] = {}
        self.restarts = [0] * options.robots
        self.errors: list[str] = []
        self.truth: dict[str, list[tuple[float, float, float]]] = {n: [] for n in self.names}
        self.truth_facing: dict[str, list[float]] = {n: [] for n in self.names}  # where each truth sample faced
        self.fence: FenceWatch | None = None  # every crossing of the fence, from the true poses
        self.fault_log: list[dict] = []
        self.server = None
        self.tokens: dict[str, str] = {}
        self.epoch = float(int(time.time()))  # whole seconds: run-clock ticks come out the same at any epoch
        self.run_name = run_name(options)
        self.wall_seconds = None
        self.lost: dict[str, int] | None = None  # records that never reached the nest, by kind (set at the end)
        self.emulated = None
        self.calibration = None  # the calibration rounds' (host.calibration), with --calibration
        self.live = None  # the live Foxglove view (--foxglove), once the nest serves
        if options.calibration:
            self.calibration = VirtualCalibration(options.plan, options.seed, options.hold_s,
                                                  options.calibration_rounds, options.minutes)

    # ------------------------------------------------------------------ the nest

    def _prepare_nest(self) -> None:
        self.db_path = self.out / "nest.db"
        if self.db_path.exists():
            raise UserError(f"{self.out}: holds a trial already (nest.db); choose another --out")
        conn = db.connect(self.db_path)
        try:
            conn.execute("BEGIN IMMEDIATE")
            self.tokens["operator"] = principals.add(conn, "operator", "operator")
            self.tokens["viewer"] = principals.add(conn, "viewer", "viewer")
            for name in self.names:
                self.tokens[name] = principals.add(conn, name, "robot")
            conditions = self.strategy.conditions
            store.start_run(conn, self.epoch, name=self.run_name, started_by="trial",
                            distribution=_run_distribution(self.o.plan.distribution),
                            parameters=as_dict(self.strategy.vector), seed=self.o.seed, arena=RUN_ARENA,
                            notes=f"harvester trial --virtual: {self.o.robots} robots, {self.o.minutes:g} min; "
                                  f"strategy {self.strategy.hash} evolved for "
                                  f"{conditions.get('distribution', '?')}, {conditions.get('robots', '?')} robots")
            conn.execute("COMMIT")
        finally:
            conn.close()

    @property
    def sync(self) -> str:
        """The robots' outboxes' and the nest's commits (TrialOptions.durability)."""
        return DURABILITY[self.o.durability]

    def nest_clock(self) -> float:
        return self.epoch + self.clock.now

    def _nest_transport(self):
        """How a robot's app reaches the nest: in process (the trial's current server), or None (TCP)."""
        return None if self.o.robots_over_tcp else InProcessTransport(lambda: self.server)

    def _start_server(self) -> None:
        port = self.server.port if self.server is not None else self.o.port
        self.server = InProcessServer(self.db_path, port, clock=self.nest_clock, sync=self.sync).start()

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def dashboard(self) -> str:
        return f"{self.url}/dashboard#token={self.tokens['viewer']}"

    # ------------------------------------------------------------------ the robots

    def _make_robots(self) -> None:
        params = as_dict(self.strategy.vector)
        for i, name in enumerate(self.names):
            a = 360.0 * i / self.o.robots
            start = (START_RING_CM * math.sin(math.radians(a)), START_RING_CM * math.cos(math.radians(a)), a)
            rng = np.random.default_rng(self.seeds[i].spawn(1)[0])
            noise_rng = np.random.default_rng(np.random.SeedSequence(self.o.seed, spawn_key=(2, i)))
            sample_rng = np.random.default_rng(np.random.SeedSequence(self.o.seed, spawn_key=(5, i)))
            # the stand-in's banner carries the header's hash, as the flashed firmware's does
            robot = FieldRobot(name, self.field, self.clock, rng, params, self.strategy.header_hash, start,
                               profile=self.o.profile, noise_rng=noise_rng, standin=self.o.firmware == "standin",
                               sample_rng=sample_rng, decode_every_frame=self.o.decode_every_frame)
            self.robots.append(robot)
        if self.o.firmware == "emulated":
            harness, elf = build()
            self.emulated = EmulatedField(self.field, self.clock, self.robots, harness, elf, self.out / "robots")

    def _app_part(self, i: int, start_pose):
        name = self.names[i]
        robot = self.robots[i]
        # each start of robot i's app draws from its own stream, spawned from the trial's seed
        seed = int(np.random.SeedSequence(self.o.seed, spawn_key=(1, i, self.restarts[i])).generate_state(1, np.uint64)[0])
        port = robot.port.url if robot.port is not None else self.emulated.ports[i].url
        options = AppOptions(port=port, down=robot.down, front=robot.front,
                             calibration=virtual_calibration(), nest_url=self.url, token=self.tokens[name],
                             outbox=self.out / "robots" / name / "outbox.sqlite", seed=seed,
                             clock=self.clock, start_pose=start_pose, outbox_sync=self.sync,
                             nest_transport=self._nest_transport())
        lines: list[str] = []

        def part():
            app = RobotApp(options, out=lines.append)
            self.apps[i] = app
            try:
                app.open()
                if self.calibration is not None:  # the same rounds as `harvester robot --calibration-plan`
                    self.calibration.run_robot(app, name, robot, seed)
                else:
                    app.forage(minutes=max(0.0, self.o.minutes - self.clock.now / 60.0) + 10.0)
            except Killed:
                # The process died: the OS closes its port and files; nothing is sent or stopped.
                if app.link is not None:
                    app.link.close()
                if app.client is not None:
                    app.client.close()
                raise
            except Exception as exc:  # a robot's failure is the trial's finding, not its end
                self.errors.append(f"{name}: {exc}")
                log.error("%s: the app ended: %s", name, exc)
                app.close()
            else:
                app.close()
            finally:
                self._write_lines(name, lines)

        return part

    def _write_lines(self, name: str, lines: list[str]) -> None:
        path = self.out / "robots" / name / "app.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as f:
            for line in lines:
                f.write(line + "\n")

    def _start_app(self, i: int, start_pose=None) -> None:
        if start_pose is None:
            b = self.robots[i].body
            start_pose = Pose(b.x, b.y, b.heading)  # the operator sets it down where it stands
        self.parts[i] = self.clock.spawn(f"{self.names[i]}#{self.restarts[i]}", self._app_part(i, start_pose))

    # ------------------------------------------------------------------ the trial's own part

    def _conductor(self) -> None:
        """Samples the ground truth, applies the faults, ends the trial, on the simulated clock."""
        end = self.o.minutes * 60.0
        actions = []
        for f in self.o.faults:
            actions.append((f.at, 0, f, "begin"))
            actions.append((f.at + f.duration, 1, f, "end"))
        actions.sort(key=lambda a: (a[0], a[1]))
        bar = _progress(end, self.o.progress)
        next_truth = 0.0
        try:
            while self.clock.now < end and not self._calibration_done():
                due = min([end, next_truth] + [a[0] for a in actions if a[0] < end])
                self.clock.sleep(max(0.0, due - self.clock.now))
                now = self.clock.now
                if now >= next_truth:
                    for name, robot in zip(self.names, self.robots):
                        b = robot.body
                        self.truth[name].append((round(now, 3), round(b.x, 2), round(b.y, 2)))
                        # the chassis's true bearing (the compass reads `heading`, off it by its error)
                        self.truth_facing[name].append(round(b.facing, 2))
                    next_truth += TRUTH_EVERY_S
                    self._stream(now)
                while actions and actions[0][0] <= now and actions[0][0] < end:
                    _, _, fault, phase = actions.pop(0)
                    self._apply(fault, phase)
                if bar is not None:
                    bar.n = min(end, now)
                    bar.refresh()
        finally:
            if bar is not None:
                bar.close()
        self._finish()
        self._stream(self.clock.now)  # the records delivered at the end

    def _stream(self, now: float) -> None:
        if self.live is not None:
            self.live.step(now, self.truth, self.truth_facing, self.fault_log)

    def _calibration_done(self) -> bool:
        """Every calibrating robot has done its rounds: the trial ends then, not at its last minute."""
        return (self.calibration is not None and bool(self.parts)
                and not any(part.alive for part in self.parts.values()))

    def _apply(self, f: Fault, phase: str) -> None:
        self.fault_log.append({"kind": f.kind, "phase": phase, "t": round(self.clock.now, 3),
                               "robot": None if f.robot is None else self.names[f.robot]})
        if f.kind == "kill-app":
            if phase == "begin":
                self.clock.kill(self.parts[f.robot])
            else:
                self.restarts[f.robot] += 1
                self._start_app(f.robot, self._last_reported_pose(self.names[f.robot]))
        elif f.kind == "kill-nest":
            if phase == "begin":
                self.server.stop()
            else:
                self._start_server()
        elif f.kind == "unplug":
            port = self.robots[f.robot].port
            port.unplug() if phase == "begin" else port.replug()
        elif f.kind == "hide-beacon":
            self.field.beacon_lit = phase == "end"

    def _last_reported_pose(self, name: str):
        """Where the operator restarts a robot's app: the last pose the nest has of it (what a
        real operator can read off the dashboard)."""
        conn = records.open_readonly(self.db_path)
        try:
            row = records.last_pose(conn, name)
        finally:
            conn.close()
        return Pose(0.0, 0.0, 0.0) if row is None else Pose(row[0] * 100.0, row[1] * 100.0, row[2])

    def _finish(self) -> None:
        """The end, as an operator ends a real trial: faults still on are ended (a nest that is
        down comes back), the apps stop, every robot's outbox is delivered, and only then does the
        nest stop the run (records made after it are refused). What an outbox still holds then, or the
        nest refused, is counted as lost (self.lost)."""
        for f in self._open_faults():
            self._end_at_finish(f)
        if self.server is None or self.server._server is None:
            self._start_server()
        apps = [p for p in self.parts.values() if p.alive]
        for part in apps:
            self.clock.kill(part)
        while any(p.alive for p in apps):  # each dies at its next turn (its last pose queued, flushed)
            # a moment, not 0: a restarted app joined after the conductor, which would otherwise
            # win every tie at this instant
            self.clock.sleep(0.01)
        self.lost = self._drain_outboxes()
        conn = db.connect(self.db_path, create=False)
        try:
            conn.execute("BEGIN IMMEDIATE")
            store.stop_run(conn, self.nest_clock(), self.run_name)
            conn.execute("COMMIT")
        finally:
            conn.close()

    def _open_faults(self) -> list[Fault]:
        """Faults begun and not yet ended, in the order they began."""
        begun = [(e["kind"], e["robot"]) for e in self.fault_log if e["phase"] == "begin"]
        ended = [(e["kind"], e["robot"]) for e in self.fault_log if e["phase"] == "end"]
        out = []
        for f in sorted(self.o.faults, key=lambda f: f.at):
            key = (f.kind, None if f.robot is None else self.names[f.robot])
            if key in begun:
                begun.remove(key)
                if key in ended:
                    ended.remove(key)
                else:
                    out.append(f)
        return out

    def _end_at_finish(self, f: Fault) -> None:
        """A fault that would outlast the trial ends with it: the nest restarts, the cable goes back
        in, the beacon is lit; a killed app is not restarted (its outbox is delivered for it)."""
        self.fault_log.append({"kind": f.kind, "phase": "end", "t": round(self.clock.now, 3),
                               "robot": None if f.robot is None else self.names[f.robot], "at_trial_end": True})
        if f.kind == "kill-nest":
            self._start_server()
        elif f.kind == "unplug":
            self.robots[f.robot].port.replug()
        elif f.kind == "hide-beacon":
            self.field.beacon_lit = True

    def _drain_outboxes(self) -> dict:
        """Delivers what each robot's outbox still holds (what its app would send at its next
        start); returns the records lost, by kind: those still queued and those the nest refused."""
        lost: dict[str, int] = {}
        for name in self.names:
            path = self.out / "robots" / name / "outbox.sqlite"
            if not path.exists():
                continue
            client = NestClient(self.url, self.tokens[name], path, robot=name, clock=self.clock.monotonic,
                                sync=self.sync, transport=self._nest_transport())
            try:
                for _ in range(DRAIN_TRIES):
                    client.flush(force=True)
                    if not len(client.outbox):
                        break
                for kind, n in client.outbox.counts().items():
                    lost[kind] = lost.get(kind, 0) + n
                for r in client.outbox.set_aside():
                    if r["kind"] == "claim" and r["status"] == 409 and r["answer"].get("granted") is False:
                        continue  # another robot read the tag first: an answer, not a loss
                    lost[r["kind"]] = lost.get(r["kind"], 0) + 1
            finally:
                client.close()
        return dict(sorted(lost.items()))

    # ------------------------------------------------------------------ running it

    def _write_floor_and_truth(self) -> None:
        """What only the trial knows, beside its nest.db: the floor it ran on (plan.csv) and the
        robots' true poses (truth.csv), so the folder alone replays the trial (trial export)."""
        write_plan(self.o.plan, self.out, pdfs=False)
        write_truth(self.out / "truth.csv", self.truth, self.truth_facing)

    def run(self) -> dict:
        check_port_free(self.o.port)  # a busy --port before anything is written

        try:
            self.out.mkdir(parents=True, exist_ok=True)
            probe = self.out / ".write-test"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise UserError(f"--out {self.out}: cannot write there ({exc.strerror or exc})") from None
        self._prepare_nest()
        try:
            self._start_server()
        except RuntimeError as exc:  # the port was taken after the check: nothing of this trial is kept
            for suffix in ("", "-wal", "-shm"):
                Path(f"{self.db_path}{suffix}").unlink(missing_ok=True)
            raise UserError(f"--port {self.o.port or 'any'}: {exc}") from None
        try:
            return self._run_and_record()
        finally:
            if self.live is not None:  # open until the outputs are written: the last messages reach the viewers
                self.live.close()

    def _run_and_record(self) -> dict:
        import cv2  # heavy: the robots' cameras

        wall0 = time.monotonic()
        # The robots' parts run one at a time in this thread, so OpenCV's pool would only hand each
        # frame's small jobs out and back while the other core serves the noise's worker and the nest
        # (or, in a batch, another trial). Its results do not depend on the number of threads.
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            if self.o.foxglove is not None:
                self.live = LiveView(self.o.foxglove, self.o.foxglove_host, self.db_path, self.run_name,
                                     self.names, plan_tags_of(self.o.plan))
            if self.o.on_start is not None:
                self.o.on_start(self)
            self._make_robots()
            self.fence = FenceWatch(self.names, [r.body for r in self.robots])
            self.clock.add_world(self.fence.step)  # after the bodies' own steps: it sees where they went
            for i in range(self.o.robots):
                self._start_app(i)
            self.clock.spawn("conductor", self._conductor)
            self.clock.run()
            self.wall_seconds = time.monotonic() - wall0
            for part in self.clock.parts:  # a part of the trial itself that failed is the trial's error
                if part.error is not None and not part.name.split("#")[0] in self.names:
                    raise RuntimeError(f"the trial's {part.name} failed: {part.error!r}") from part.error
        finally:
            for robot in self.robots:
                robot.close()
            if self.emulated is not None:
                self.emulated.close()
            if self.server is not None:
                self.server.stop()
            cv2.setNumThreads(threads)
        self._write_floor_and_truth()
        rec = write_trial_outputs(self)
        if self.calibration is not None:

            rec["calibration"] = self.calibration.finish(self.out, self.db_path, self.run_name, self.o.profile.to_json(),
                                                         rec, plan_words(rec), clock_words(rec))
            write_json_atomic(self.out / "trial.json", rec)
        return rec


def run_name(options: TrialOptions) -> str:
    """The run's name: options.run_name (checked as the nest checks it), else the trial folder's
    name made into one (trial-3, trial-3-kill and trial-3-hide stay apart), else trial-SEED."""
    if options.run_name is not None:
        if not re.fullmatch(NAME_PATTERN.strip("^$"), options.run_name):
            raise UserError(f"--run {options.run_name[:70]!r}: a run's name is 1–64 of A-Z a-z 0-9 _ . - "
                            "beginning with a letter or a digit")
        return options.run_name
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(options.out).resolve().name)
    name = re.sub(r"^[^A-Za-z0-9]+", "", name)[:64]
    return name or f"trial-{options.seed}"


def _run_distribution(name: str) -> str:
    """The nest's distribution field takes [a-z0-9_]{1,32}."""
    text = re.sub(r"[^a-z0-9_]", "_", str(name).lower())[:32]
    return text or "custom"


def _progress(total: float, enabled: bool):
    if not enabled or quiet():
        return None

    return tqdm(total=total, unit="sim s", desc="trial", dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]")
