"""The real Uno firmware in a virtual field: one simavr robot harness per robot
(tests/emulator/harness, `--stepped`), on the field's clock.

Each harness runs the unmodified firmware image with its own robot model (wheels with lag and
deadband, the compass over I²C, the ranger's echo); `--stepped` makes its MCU run only while a
`wait` is pending, so the field's clock drives it: every world step sends `wait dt` to every
harness at once (they run in parallel, one process each), reads back each robot's pose for its
cameras and the other robots' rangers, and sets the wall its ranger sees to what the field
holds ahead of it (the beacon or another robot). The app talks to the harness's
pseudo-terminal through `fieldpty://NAME`, whose reads wait on the field's clock.

The firmware carries the strategy it was built with (firmware/include/cpfa_params.h); the run's
strategy is the trial's, and the app says so when they differ.
"""

from __future__ import annotations

import json
import select
import subprocess
from pathlib import Path

from harvester_common.errors import UserError

from .clock import SimClock
from .serialport import register, unregister

def build() -> tuple[Path, Path]:
    """The harness and the firmware image, built as the emulator tests build them (once for their
    sources: host/field/firmware_build.py)."""
    from . import firmware_build

    try:
        return firmware_build.harness(), firmware_build.firmware_elf()
    except UserError as exc:
        raise UserError(f"--firmware emulated: {exc}") from None


class Harness:
    """One robot_sim process: the firmware in simavr, its control channel on stdin/stdout."""

    def __init__(self, harness: Path, elf: Path, pose: tuple[float, float, float], log: Path):
        log.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(log, "wb")
        self.proc = subprocess.Popen([str(harness), "--stepped", "--heading", f"{pose[2] % 360:.3f}", str(elf)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                     start_new_session=True)
        hello = self._reply()
        self.pty = hello["pty"]
        self.send(f"pose {pose[0]:.3f} {pose[1]:.3f} {pose[2] % 360:.3f}")
        self._reply()
        self.state = {"t": 0.0, "x": pose[0], "y": pose[1], "heading": pose[2] % 360}
        self.wall: float | None = None

    def send(self, line: str) -> None:
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def _reply(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the simavr harness exited (code {self.proc.poll()})")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise RuntimeError(reply.get("error", "the harness refused a command"))
        return reply

    def finish_wait(self) -> dict:
        self.state = self._reply()
        return self.state

    def set_wall(self, cm: float | None) -> None:
        rounded = None if cm is None else round(cm, 0)
        if rounded != self.wall:
            self.send("wall none" if rounded is None else f"wall {rounded:.0f}")
            self._reply()
            self.wall = rounded

    def close(self) -> None:
        try:
            self.send("quit")
        except (BrokenPipeError, OSError, ValueError):
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._log.close()


class EmulatedPort:
    """The harness's pty, seen from the app through `fieldpty://NAME`, with reads on the field's clock."""

    def __init__(self, name: str, pty: str, clock: SimClock):
        self.name, self.pty, self.clock = name, pty, clock
        self.url = f"fieldpty://{name}"
        register(name, self)

    def close(self) -> None:
        unregister(self.name, self)


class EmulatedField:
    """Every robot's harness stepped together as one part of the field's world."""

    def __init__(self, field, clock: SimClock, robots: list, harness: Path, elf: Path, logs: Path,
                 radius_cm: float = 10.0):
        self.field, self.clock, self.robots = field, clock, robots
        self.harnesses = []
        self.ports = []
        self.radius_cm = radius_cm
        for robot in robots:
            b = robot.body
            h = Harness(harness, elf, (b.x, b.y, b.heading), logs / f"{robot.name}-simavr.log")
            self.harnesses.append(h)
            self.ports.append(EmulatedPort(robot.name, h.pty, clock))
        clock.add_world(self.step)

    def step(self, t0: float, t1: float) -> None:
        dt = t1 - t0
        for h in self.harnesses:  # all at once: one process each, in parallel
            h.send(f"wait {dt:.6f}")
        for robot, h in zip(self.robots, self.harnesses):
            s = h.finish_wait()
            robot.body.x, robot.body.y, robot.body.heading = s["x"], s["y"], s["heading"]
        for robot, h in zip(self.robots, self.harnesses):
            r = self.field.ranger(robot.body, self.radius_cm)
            h.set_wall(None if r >= 300.0 else r)

    def close(self) -> None:
        for h in self.harnesses:
            h.close()
        for p in self.ports:
            p.close()


def pty_ready(fd: int) -> bool:
    return bool(select.select([fd], [], [], 0)[0])
