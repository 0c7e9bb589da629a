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

import logging
import select
from pathlib import Path

from harvester_common.errors import UserError
from host.robot.localisation import RANGER_MAX_CM

from .clock import SimClock
from .harness import HarnessError, HarnessProcess, build_firmware, build_harness
from .serialport import register, unregister

REPLY_TIMEOUT_S = 120.0  # a stepped harness answers a wait within wall seconds, even on a loaded machine
log = logging.getLogger(__name__)
PTY_DELIVERY_S = 5.0  # wall time a byte may take through the kernel's pty before it counts as lost


def build() -> tuple[Path, Path]:
    """The harness and the firmware image, built as the emulator tests build them."""
    try:
        harness = build_harness()
    except HarnessError as exc:
        raise UserError("--firmware emulated: the simavr harness did not build (tools/setup.sh test installs "
                        f"simavr): {exc.stderr.strip()[-300:]}") from None
    try:
        elf = build_firmware()
    except HarnessError as exc:
        raise UserError(f"--firmware emulated: the firmware did not build: {exc.stdout.strip()[-300:]}") from None
    return harness, elf


class Harness(HarnessProcess):
    """One robot_sim process, stepped: the firmware in simavr, moved only by the field's clock."""

    def __init__(self, harness: Path, elf: Path, pose: tuple[float, float, float], log: Path):
        log.parent.mkdir(parents=True, exist_ok=True)
        super().__init__(harness, elf, ("--stepped", "--heading", f"{pose[2] % 360:.3f}"), log,
                         hello_timeout=REPLY_TIMEOUT_S)
        self.command(f"pose {pose[0]:.3f} {pose[1]:.3f} {pose[2] % 360:.3f}", REPLY_TIMEOUT_S)
        self.state = {"t": 0.0, "x": pose[0], "y": pose[1], "heading": pose[2] % 360}
        self.wall: float | None = None

    def finish_wait(self) -> dict:
        self.state = self.reply(REPLY_TIMEOUT_S)
        return self.state

    def set_wall(self, cm: float | None) -> None:
        rounded = None if cm is None else round(cm, 0)
        if rounded != self.wall:
            self.command("wall none" if rounded is None else f"wall {rounded:.0f}", REPLY_TIMEOUT_S)
            self.wall = rounded


class EmulatedPort:
    """The harness's pty, seen from the app through `fieldpty://NAME`, with reads on the field's clock.

    The kernel hands a pty's bytes to the other side a moment after they are written, and a
    sleeping MCU's wait can end within that moment. So the bytes are counted both ways: a wait
    first takes in everything the app has written (`written`), and a read waits, in wall time,
    for what the firmware wrote in the waits so far (`firmware_sent`) before the field's clock
    moves on. The trial is then the same at any speed and load."""

    def __init__(self, name: str, pty: str, clock: SimClock):
        self.name, self.pty, self.clock = name, pty, clock
        self.url = f"fieldpty://{name}"
        self.written = 0        # bytes the app wrote to the pty
        self.received = 0       # bytes the app read off it
        self.firmware_sent = 0  # bytes the firmware wrote, by the harness's count after each wait
        register(name, self)

    def opened(self) -> None:
        """A new handle starts with nothing pending (opening flushes the tty's input)."""
        self.received = self.firmware_sent

    def settle(self, fd: int) -> None:
        """Waits until the firmware's bytes so far have reached the app's side of the pty."""
        if self.received >= self.firmware_sent or pty_ready(fd):
            return
        if not select.select([fd], [], [], PTY_DELIVERY_S)[0]:
            log.warning("%s: %d of the firmware's bytes never came through the pty", self.name,
                        self.firmware_sent - self.received)
            self.received = self.firmware_sent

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
        for h, port in zip(self.harnesses, self.ports):  # all at once: one process each, in parallel
            h.send(f"wait {dt:.6f} {port.written}")
        for robot, h, port in zip(self.robots, self.harnesses, self.ports):
            s = h.finish_wait()
            port.firmware_sent = s["tx_bytes"]
            robot.body.x, robot.body.y, robot.body.heading = s["x"], s["y"], s["heading"]
        for robot, h in zip(self.robots, self.harnesses):
            r = self.field.ranger(robot.body, self.radius_cm)
            h.set_wall(None if r >= RANGER_MAX_CM else r)

    def close(self) -> None:
        for h in self.harnesses:
            h.close()
        for p in self.ports:
            p.close()


def pty_ready(fd: int) -> bool:
    return bool(select.select([fd], [], [], 0)[0])
