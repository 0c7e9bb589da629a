"""The robot app as one piece: open the link, agree the strategy with the nest's run, forage.

`harvester robot` (a real robot or `--virtual`) and every robot of a virtual field trial run
this same code; only what is plugged into it differs (the port, the cameras, the clock).

Which strategy a robot runs: a run started with a strategy (`nest start-run --strategy`) is that
strategy's run — the nest decays its pheromones with that λ_pd — so its robots run the run's
parameters. A robot whose firmware carries other parameters says so loudly and runs the run's
anyway (its banner hash tells which header to flash); a `--strategy` file that is not the run's
is refused, since two explicit choices disagree. A run started without parameters leaves each
robot its firmware's (or `--strategy`'s) set. Either way the robot tells the nest what it runs
(a `strategy` event: hash, source, the firmware's hash).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from harvester_common.errors import UserError
from harvester_common.params import NAMES, as_vector, parameter_hash

from .beacon import BeaconDetector
from .body import Record, RobotGeometry, Settings
from .clock import WALL_CLOCK, Clock
from .controller import Controller, params_from_firmware
from .link import Link
from .localisation import Pose
from .nest_client import NestClient, NestUnavailable
from .tags import make_detector

log = logging.getLogger(__name__)


@dataclass
class AppOptions:
    port: str
    down: object  # camera sources (host.robot.camera): read() → BGR frame
    front: object
    calibration: object  # host.robot.beacon.BeaconCalibration
    nest_url: str
    token: str
    outbox: Path
    seed: int
    detector: str = "zxing"
    strategy: dict[str, float] | None = None  # parameters given on the command line
    strategy_name: str | None = None  # where they came from, for messages
    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    settings: Settings = field(default_factory=Settings)
    clock: Clock = WALL_CLOCK  # the link's timeouts and heartbeat, the nest client's back-off
    controller_clock: Callable[[], float] | None = None  # the CPFA's time, when not clock.monotonic
    start_pose: Pose = field(default_factory=lambda: Pose(0.0, 0.0, 0.0))
    reconnect_timeout: float = 60.0  # a robot in the field may be unplugged for a while
    outbox_sync: str = "full"  # host.robot.nest_client.Outbox: "normal" only for a virtual robot
    # an httpx transport to the nest (None: HTTP over the network); a virtual field's robots call
    # the nest's app in the same process (host.nest.inprocess.InProcessTransport)
    nest_transport: object = None


def same_parameters(a: dict, b: dict) -> bool:
    """Equal to the firmware's precision (it reports float32 values with 7 digits)."""
    return all(math.isclose(float(a[n]), float(b[n]), rel_tol=1e-5, abs_tol=1e-9) for n in NAMES)


@dataclass(frozen=True)
class StrategyChoice:
    parameters: dict[str, float]
    source: str
    warnings: tuple[str, ...] = ()

    @property
    def hash(self) -> str:
        return parameter_hash(as_vector(self.parameters))


def choose_strategy(run: dict | None, firmware: dict, firmware_hash: str, given: dict | None,
                    given_name: str | None) -> StrategyChoice:
    """What the robot runs, from the run's record, the firmware's PARAMS and --strategy."""
    warnings = []
    run_params = (run or {}).get("parameters")
    if run_params:
        name = run["name"]
        if given is not None and not same_parameters(given, run_params):
            raise UserError(f"--strategy {given_name} is not the strategy of run {name!r} "
                            f"(hash {parameter_hash(as_vector(given))}, the run's {run.get('parameter_hash')}): "
                            "leave --strategy out to run the run's, or start a run with yours")
        if not same_parameters(firmware, run_params):
            warnings.append(f"the firmware carries other CPFA parameters (banner hash {firmware_hash}) than run "
                            f"{name!r} ({run.get('parameter_hash')}): this robot runs the run's; flash the run's "
                            "header (harvester header STRATEGY.json) to make them agree")
        if given is not None:
            source = f"{given_name}, the strategy of run {name!r}"
        elif same_parameters(firmware, run_params):
            source = f"the firmware's flashed strategy, the strategy of run {name!r}"
        else:
            source = f"run {name!r}"
        return StrategyChoice(dict(run_params), source, tuple(warnings))
    chosen, source = (given, str(given_name)) if given is not None else (firmware, "the firmware's flashed strategy")
    if given is not None and not same_parameters(given, firmware):
        warnings.append(f"running {given_name}, not the firmware's parameters (banner hash {firmware_hash})")
    if run is not None and run.get("rate_pheromone_decay") is not None and not math.isclose(
            float(chosen["rate_pheromone_decay"]), float(run["rate_pheromone_decay"]), rel_tol=1e-5):
        warnings.append(f"run {run['name']!r} decays pheromones with λ_pd = {run['rate_pheromone_decay']:g}, this "
                        f"robot's strategy has {chosen['rate_pheromone_decay']:g}")
    return StrategyChoice(dict(chosen), source, tuple(warnings))


class RobotApp:
    """Open with open() (or `with`), forage with forage(), close with close()."""

    def __init__(self, options: AppOptions, out: Callable[[str], None] = print):
        self.o = options
        self.out = out
        self.link: Link | None = None
        self.client: NestClient | None = None
        self.controller: Controller | None = None
        self.choice: StrategyChoice | None = None
        self.info = None

    def open(self) -> "RobotApp":
        try:
            return self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> "RobotApp":
        o = self.o
        self.link = Link(o.port, reconnect_timeout=o.reconnect_timeout, clock=o.clock)
        self.info = self.link.open()
        firmware = params_from_firmware(self.link.params())
        self.client = NestClient(o.nest_url, o.token, o.outbox, clock=o.clock.monotonic, sync=o.outbox_sync,
                                 transport=o.nest_transport)
        run = None
        try:
            self.client.connect()
            run = self.client.run_info
        except NestUnavailable as exc:
            log.warning("the nest is unreachable at start (%s): the run's strategy cannot be checked", exc)
        self.choice = choose_strategy(run, firmware, self.info.params_hash, o.strategy, o.strategy_name)
        for w in self.choice.warnings:
            log.warning("%s", w)
            self.out(f"WARNING: {w}")
        self.controller = Controller(self.link, o.down, o.front, make_detector(o.detector),
                                     BeaconDetector(o.calibration), self.choice.parameters,
                                     np.random.default_rng(o.seed), nest=self.client, geometry=o.geometry,
                                     settings=o.settings,
                                     clock=o.controller_clock or o.clock.monotonic, start_pose=o.start_pose)
        self.client.event(0.0, "strategy", {"hash": self.choice.hash, "source": self.choice.source,
                                            "firmware_hash": self.info.params_hash,
                                            "warnings": list(self.choice.warnings)})
        self.out(f"robot on {o.port}: firmware {self.info.firmware}, compass {self.info.magnetometer}; "
                 f"CPFA from {self.choice.source} (hash {self.choice.hash}); seed {o.seed}")
        return self

    def forage(self, trips: int | None = None, minutes: float | None = None) -> Record:
        """Trips until `trips` or `minutes` of the robot's clock; a line per trip."""
        c = self.controller
        record = c.record
        max_seconds = None if minutes is None else minutes * 60.0
        while trips is None or record.trips < trips:
            finds_before, fixes_before = len(record.finds), len(record.fixes)
            c.run(max_trips=record.trips + 1, max_seconds=max_seconds)
            if max_seconds is not None and c.elapsed >= max_seconds:
                break
            found = record.finds[finds_before:]
            what = ", ".join(f"{f.tag} (c={f.count})" for f in found) or "nothing"
            fix = record.fixes[fixes_before:]
            where = (f"fix by {fix[-1][2]}, corrected {_moved(fix[-1]):.1f} cm" if fix
                     else "no fix (beacon not found)")
            self.out(f"trip {record.trips}: found {what}; {where}; next: {record.decisions[-1]}; "
                     f"outbox {len(self.client.outbox)}")
        return record

    def close(self) -> None:
        try:
            if self.link is not None:
                self.link.stop_and_close()
        finally:
            if self.client is not None:
                self.client.close()

    def __enter__(self) -> "RobotApp":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def _moved(fix) -> float:
    before, after, _ = fix
    return math.hypot(before.x - after.x, before.y - after.y)
