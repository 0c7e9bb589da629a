"""Fixtures for the end-to-end tests: the harness binary, the probe sketch, and robots that are
always shut down (fixture finalisers, plus atexit and process groups in robot_harness)."""
from __future__ import annotations

import pytest

from robot_harness import BUILD, RobotSim, build_firmware, build_harness, build_probe


@pytest.fixture(scope="session")
def harness_bin():
    return build_harness()


@pytest.fixture(scope="session")
def probe_elf():
    return build_probe()


@pytest.fixture(scope="session")
def firmware_elf():
    return build_firmware()


@pytest.fixture
def start_robot(harness_bin, request):
    """start_robot(elf, **options) -> a running RobotSim, closed when the test ends."""
    robots: list[RobotSim] = []

    def start(elf, **options) -> RobotSim:
        log = BUILD / "logs" / f"{request.node.name[:80]}-{len(robots)}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        robot = RobotSim(harness_bin, elf, log=log, **options)
        robots.append(robot)
        return robot

    try:
        yield start
    finally:
        for robot in robots:
            robot.close()
