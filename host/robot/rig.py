"""What a robot app runs on: a real robot's port and cameras, or a virtual robot with its own
local nest, opened together and closed together.

`open_rig` is the one place `harvester robot` decides between the two; it returns a context
manager, so whatever it opened is closed on the way out, in reverse order, whatever happens in
between (a failing close is logged, never allowed to hide the run's own error).
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from harvester_common.errors import UserError
from harvester_common.firmware import firmware_path
from sim.strategy import load_strategy

from .beacon import BeaconCalibration, virtual_calibration
from .camera import open_source

log = logging.getLogger(__name__)
FLASHED_STRATEGY = firmware_path("default_strategy.json")


@dataclass
class Rig:
    """The parts a RobotApp is plugged into (host.robot.app.AppOptions' first fields)."""
    port: str
    down: object  # camera sources: read() → BGR frame
    front: object
    calibration: object  # host.robot.beacon.BeaconCalibration
    nest_url: str
    token: str
    outbox: Path
    controller_clock: Callable[[], float] | None = None  # a virtual body's simulated time
    local_nest: object | None = None  # host.robot.virtual.LocalNest, when the rig serves its own


def close_quietly(close: Callable[[], object]) -> None:
    try:
        close()
    except Exception as exc:  # a failing close must not hide the run's own error
        log.warning("while closing: %s", exc)


@contextlib.contextmanager
def open_rig(args, rng: np.random.Generator, geometry, strategy: dict | None) -> Iterator[Rig]:
    """The rig `args` (harvester robot's options) asks for: `--virtual` or a real robot.
    strategy: the CPFA parameters given with --strategy (a virtual rig's local nest runs them)."""
    with contextlib.ExitStack() as stack:
        if args.virtual:
            yield _virtual_rig(args, rng, geometry, strategy, stack)
        else:
            yield _real_rig(args, stack)


def _virtual_rig(args, rng, geometry, strategy, stack: contextlib.ExitStack) -> Rig:
    # heavy: the virtual robot runs the simulator's kernel (numba) and httpx
    from .virtual import LocalNest, VirtualRobot, World

    flashed = load_strategy(FLASHED_STRATEGY)
    world = World.piles(rng) if args.world == "piles" else World.scattered(rng, 150)
    robot = VirtualRobot(world, rng, flashed.parameters, flashed.header_hash, geometry=geometry,
                         time_scale=args.speed).start()
    stack.callback(close_quietly, robot.close)
    calibration = (BeaconCalibration.load(args.beacon_calibration) if args.beacon_calibration
                   else virtual_calibration())
    nest = None
    if args.nest:
        if not args.token:
            raise UserError("--nest needs --token (the robot's token)")
        url, token = args.nest, args.token
    else:
        nest = LocalNest(args.db, strategy=strategy or flashed.parameters).start()
        stack.callback(close_quietly, nest.stop)
        url, token = nest.url, nest.robot_token
        print(f"nest server at {nest.url}, run {nest.run_name!r}; watch it forage on the dashboard:\n"
              f"  {nest.dashboard}")
    outbox = args.outbox or Path("runs/virtual") / f"outbox-{url.split('//')[-1].replace(':', '-')}.sqlite"
    # the CPFA counts on the simulated body's clock; the link on the wall clock
    return Rig(str(robot.path), robot.down, robot.front, calibration, url, token, outbox,
               controller_clock=robot.clock, local_nest=nest)


def _real_rig(args, stack: contextlib.ExitStack) -> Rig:
    if not (args.down_camera and args.front_camera):
        raise UserError("a real robot needs --down-camera and --front-camera (device numbers, "
                        "stream URLs, folders of images or video files)")
    if not (args.nest and args.token):
        raise UserError("a real robot needs --nest URL and --token (harvester nest add-robot NAME)")
    down = open_source(args.down_camera)
    stack.callback(close_quietly, down.close)
    front = open_source(args.front_camera)
    stack.callback(close_quietly, front.close)
    if args.beacon_calibration:
        calibration = BeaconCalibration.load(args.beacon_calibration)
    else:
        calibration = virtual_calibration()
        print("note: no --beacon-calibration: using the virtual camera's distance fit; "
              "calibrate yours with `harvester beacon calibrate`")
    return Rig(str(args.port), down, front, calibration, args.nest, args.token,
               args.outbox or Path("runs/robot/outbox.sqlite"))
