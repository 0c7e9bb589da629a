"""The app's serial link against the real firmware binary running in the simavr robot harness
(tests/emulator): handshake, requests, refusals, motions with the heartbeat fed, resync.

The harness and its fixtures are the emulator tests' own (tests/emulator/conftest.py), loaded
here as they are; they skip when the toolchain or simavr is missing.
"""

import importlib.util
import sys
import threading
from pathlib import Path

import pytest

from host.robot.link import FirmwareError, Link

EMULATOR = Path(__file__).resolve().parents[1] / "emulator"
if str(EMULATOR) not in sys.path:
    sys.path.insert(0, str(EMULATOR))
_spec = importlib.util.spec_from_file_location("emulator_fixtures", EMULATOR / "conftest.py")
_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fixtures)
harness_bin = _fixtures.harness_bin
firmware_elf = _fixtures.firmware_elf
start_robot = _fixtures.start_robot

pytestmark = pytest.mark.slow
# Simulated seconds per wall second. The heartbeat is kept by the wall clock, and the harness
# caps the average rate since start, so a simulation that fell behind may burst ahead; below
# the flat-out rate (about 1 here) it never falls behind, and no burst starves the heartbeat.
MOTION_SPEED = 0.5


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


@pytest.fixture
def robot_and_link(start_robot, firmware_elf):
    """The MCU is held in reset while the link opens the port, then released: the link sees
    the boot as it does on a real Uno, whose reset comes with opening the port."""
    robot = start_robot(firmware_elf, hold=True, speed=MOTION_SPEED, mag="hmc")
    robot.serial.close()  # the link opens the port itself
    link = Link(robot.pty, reply_timeout=1.0, banner_timeout=20.0)
    threading.Timer(0.3, robot.go).start()
    link.open()
    yield robot, link
    link.close()


def test_handshake_with_the_real_firmware(robot_and_link):
    robot, link = robot_and_link
    assert link.info.protocol == 1
    assert link.info.magnetometer == "HMC5883L"
    assert len(link.info.params_hash) == 8 and int(link.info.params_hash, 16) >= 0
    assert link.stats["boots"] >= 1  # the banner was seen, not only the probe's reply
    status = link.status()
    assert status["state"] == "IDLE" and status["left"] == status["right"] == "0"


def test_requests_read_the_robot_model(robot_and_link):
    robot, link = robot_and_link
    robot.set_heading(123.0)
    robot.set_wall(80.0)
    robot.wait(0.2)
    assert _angle_error(link.heading(), 123.0) < 2.0
    assert abs(link.range_cm() - 80.0) < 3.0
    params = link.params()
    assert params["hash"] == link.info.params_hash and float(params["p_s"]) >= 0


def test_refusals_carry_the_shared_error_names(robot_and_link):
    robot, link = robot_and_link
    with pytest.raises(FirmwareError) as err:
        link.request("DRIVE", 900)
    assert (err.value.code, err.value.name) == (7, "OUT_OF_RANGE")
    with pytest.raises(FirmwareError) as err:
        link.request("FLY")
    assert err.value.name == "UNKNOWN_COMMAND"


def test_motions_finish_with_the_heartbeat_fed(robot_and_link):
    robot, link = robot_and_link
    robot.set_wall(None)
    done = link.move("TURN", 90, timeout=60)
    assert done.name == "DONE", done.raw
    assert _angle_error(float(done.fields["heading"]), 90.0) < 3.0
    drive = link.move("DRIVE", 30, timeout=60)  # ~1.8 s simulated, longer than the heartbeat
    assert drive.name == "DONE", drive.raw
    assert float(drive.fields["cm"]) == pytest.approx(30, abs=1.0)
    state = robot.state()
    assert state["left"] == state["right"] == 0


def test_a_garbled_frame_on_the_wire_is_resent(robot_and_link):
    robot, link = robot_and_link
    # Bytes as a flaky cable delivers them: noise, then a frame whose checksum is wrong. The
    # firmware answers the bad frame with SEQ "-", which the link must not take for a reply.
    link._serial.write(b"\x00\xffnoise\n>7 PING*00\n")
    assert link.request("HEADING").ok
    # The firmware's "<- ERR 1" came first: taken as "my frame was garbled", so sent again.
    assert link.stats["rejected_frames"] == 1 and link.stats["retries"] == 1
    assert link.request("PING").ok
