"""The host app's serial link (host/robot/link.py) against the firmware's real binary in the
robot harness: the two sides of the protocol agree byte for byte, and the strategy the
simulator wrote is the one the robot reports."""
from __future__ import annotations

import hashlib
import re

import pytest
from robot_harness import ROOT

host_link = pytest.importorskip("host.robot.link")
sim_params = pytest.importorskip("harvester_common.params")

pytestmark = pytest.mark.slow


def angle_error(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


def test_host_link_handshakes_and_drives_the_real_firmware(start_robot, firmware_elf):
    # Real time, as on the robot: the link keeps the heartbeat by the wall clock.
    robot = start_robot(firmware_elf, speed=1.0, heading=30.0, open_serial=False)
    with host_link.Link(robot.pty, banner_timeout=10.0, reply_timeout=2.0) as link:
        assert link.info.protocol == 1 and link.info.magnetometer == "HMC5883L"
        link.request("HB", 1000)        # margin for a loaded test machine
        assert angle_error(link.heading(), 30.0) <= 1.0

        event = link.move("ALIGN", 120, timeout=60)
        assert event.name == "DONE", event.raw
        assert angle_error(robot.wait(0.3)["heading"], 120.0) <= 2.0

        start = robot.state()
        event = link.move("DRIVE", 40, timeout=60)
        assert event.name == "DONE", event.raw
        end = robot.wait(0.5)
        moved = ((end["x"] - start["x"]) ** 2 + (end["y"] - start["y"]) ** 2) ** 0.5
        assert abs(moved - 40) <= 3.0

        robot.set_wall(60)
        robot.wait(0.1)
        assert abs(link.range_cm() - 60) <= 2
        assert link.status()["state"] == "IDLE"
        assert link.stats["retries"] == 0 and link.stats["rejected_frames"] == 0
    assert robot.state()["resets"] == 0


def test_the_robot_reports_the_strategy_compiled_into_it(start_robot, firmware_elf):
    header = (ROOT / "firmware" / "include" / "cpfa_params.h").read_text()
    canonical = re.search(r"Canonical text hashed by CPFA_PARAMS_HASH: (\S+)", header)[1]
    compiled_hash = re.search(r'#define CPFA_PARAMS_HASH "([0-9a-f]{8})"', header)[1]
    assert hashlib.sha256(canonical.encode()).hexdigest()[:8] == compiled_hash
    values = [float(v) for v in canonical.split(";")[0].split(",")]
    assert sim_params.canonical_text(values) == canonical.split(";")[0]

    robot = start_robot(firmware_elf, open_serial=False)
    with host_link.Link(robot.pty, banner_timeout=10.0, reply_timeout=2.0) as link:
        assert link.info.params_hash == compiled_hash
        params = link.params()
    assert params["hash"] == compiled_hash
    reported = [float(params[k]) for k in
                ("p_s", "p_r", "omega", "lambda_id", "lambda_sf", "lambda_lp", "lambda_pd")]
    assert reported == pytest.approx(values, rel=1e-6)
