"""The app's serial link, one suite against both sides of the protocol: the stand-in firmware
(host/robot/virtual_firmware.py) on a pseudo-terminal, and the real firmware's Uno image in the
simavr robot harness (tests/emulator), whose reset comes with opening its port as on an Uno.
Handshake, requests, refusals, motions with the heartbeat fed, resynchronisation, a reset during
a motion: the same tests on both. The faults a real cable shows (lost and garbled frames, noise,
an unplugged port, a firmware of another protocol version) are injected into the stand-in.
"""

import threading
import time

import pytest
import serial

from firmware_sides import emulator_fixtures, strategy_hash
from host.robot.link import Link, LinkError, LinkTimeout, MotionLost, ProtocolMismatch, FirmwareError
from host.robot.protocol import encode_command, parse_line
from host.robot.virtual_firmware import Body, PtyPort, VirtualFirmware

harness_bin = emulator_fixtures.harness_bin
firmware_elf = emulator_fixtures.firmware_elf
start_robot = emulator_fixtures.start_robot

# Simulated seconds per wall second of the emulated robot: real time, as the link meets a real
# Uno. The heartbeat is kept by the wall clock, and the harness caps the average rate since
# start, so a simulation that fell behind may burst ahead; well below the flat-out rate (over 5
# here, bench/emulator_robot.py) it never falls behind, and no burst starves the heartbeat.
EMULATOR_SPEED = 1.0


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


class StandInRig:
    """The stand-in firmware behind a pty, its motions 10 times faster than real time."""
    name = "stand-in"

    def __init__(self):
        self.firmware = VirtualFirmware(Body())
        self.port = PtyPort(self.firmware, time_scale=10.0).start()
        self.firmware_version, self.params_hash = self.firmware.firmware, self.firmware.params_hash
        self.link = Link(str(self.port.path), reply_timeout=0.5, banner_timeout=2.0, reconnect_timeout=5.0)
        self.link.open()

    def set_heading(self, deg: float) -> None:
        self.firmware.body.heading = deg

    def set_wall(self, cm: float | None) -> None:
        self.firmware.body.range_fn = None if cm is None else (lambda body: cm)

    def motors(self) -> tuple[int, int]:
        return self.firmware.body.left, self.firmware.body.right

    def reset(self) -> None:
        self.port.reset()

    def settle(self) -> None:
        pass

    def close(self) -> None:
        self.link.close()
        self.port.close()


class EmulatedRig:
    """The Uno image in simavr, held in reset while the link opens the port, then released: the
    link sees the boot as on a real Uno."""
    name = "firmware"

    def __init__(self, start_robot, elf):
        self.robot = start_robot(elf, hold=True, speed=EMULATOR_SPEED, mag="hmc")
        self.robot.serial.close()  # the link opens the port itself
        self.firmware_version, self.params_hash = "0.1.0", strategy_hash()
        self.link = Link(self.robot.pty, reply_timeout=1.0, banner_timeout=20.0)
        threading.Timer(0.3, self.robot.go).start()
        self.link.open()

    def set_heading(self, deg: float) -> None:
        self.robot.set_heading(deg)

    def set_wall(self, cm: float | None) -> None:
        self.robot.set_wall(cm)

    def motors(self) -> tuple[int, int]:
        state = self.robot.state()
        return state["left"], state["right"]

    def reset(self) -> None:
        self.robot.reset()

    def settle(self) -> None:
        self.robot.wait(0.2)  # a new sample of the compass and the ranger

    def close(self) -> None:
        self.link.close()


@pytest.fixture(params=["stand-in", pytest.param("firmware", marks=pytest.mark.slow)])
def rig(request):
    if request.param == "stand-in":
        r = StandInRig()
    else:
        r = EmulatedRig(request.getfixturevalue("start_robot"), request.getfixturevalue("firmware_elf"))
    try:
        yield r
    finally:
        r.close()


# ---------------------------------------------------------------- both sides

def test_handshake_reads_version_and_hash(rig):
    link = rig.link
    assert link.info.protocol == 1 and link.info.firmware == rig.firmware_version
    assert link.info.params_hash == rig.params_hash and link.info.magnetometer == "HMC5883L"
    assert link.request("PING").ok
    status = link.status()
    assert status["state"] == "IDLE" and status["left"] == status["right"] == "0"
    if rig.name == "firmware":
        assert link.stats["boots"] >= 1  # the banner was seen, not only the probe's reply


def test_requests_read_the_robot_model(rig):
    rig.set_heading(123.0)
    rig.set_wall(80.0)
    rig.settle()
    link = rig.link
    assert _angle_error(link.heading(), 123.0) < 2.0
    assert abs(link.range_cm() - 80.0) < 3.0
    params = link.params()
    assert params["hash"] == link.info.params_hash and float(params["p_s"]) >= 0


def test_firmware_refusals_are_errors_with_the_tables_name(rig):
    with pytest.raises(FirmwareError, match="ERR 7 OUT_OF_RANGE") as err:
        rig.link.request("DRIVE", 900)
    assert err.value.name == "OUT_OF_RANGE" and "outside the command's range" in str(err.value)
    with pytest.raises(FirmwareError) as err:
        rig.link.request("FLY")
    assert (err.value.code, err.value.name) == (5, "UNKNOWN_COMMAND")


def test_motions_finish_with_the_heartbeat_fed(rig):
    rig.set_wall(None)
    done = rig.link.move("TURN", 90, timeout=60)
    assert done.name == "DONE", done.raw
    assert _angle_error(float(done.fields["heading"]), 90.0) < 3.0
    drive = rig.link.move("DRIVE", 30, timeout=60)  # 1.8 s simulated: longer than the 300 ms heartbeat
    assert drive.name == "DONE", drive.raw
    assert float(drive.fields["cm"]) == pytest.approx(30, abs=1.0)
    assert rig.motors() == (0, 0)


def test_a_garbled_frame_on_the_wire_is_resent(rig):
    link = rig.link
    # Bytes as a flaky cable delivers them: noise, then a frame whose checksum is wrong. The
    # firmware answers the bad frame with SEQ "-", which the link must not take for a reply.
    link._serial.write(b"\x00\xffnoise\n>7 PING*00\n")
    assert link.request("HEADING").ok
    # The firmware's "<- ERR 1" came first: taken as "my frame was garbled", so sent again.
    assert link.stats["rejected_frames"] == 1 and link.stats["retries"] == 1
    assert link.request("PING").ok


def test_a_reset_during_a_motion_is_reported_and_the_link_goes_on(rig):
    rig.set_wall(None)
    threading.Timer(0.15, rig.reset).start()
    with pytest.raises(MotionLost, match="rebooted"):
        rig.link.move("DRIVE", 200, timeout=60)
    assert rig.link.request("PING").ok
    assert rig.link.move("TURN", 30, timeout=60).name == "DONE"


# ---------------------------------------------------------------- faults, on the stand-in

@pytest.fixture
def robot():
    firmware = VirtualFirmware(Body())
    port = PtyPort(firmware, time_scale=10.0).start()
    yield firmware, port
    port.close()


def _link(port, **kw):
    kw.setdefault("reply_timeout", 0.5)  # as in use: short enough for the tests, long for a busy machine
    kw.setdefault("banner_timeout", 2.0)
    kw.setdefault("reconnect_timeout", 5.0)
    return Link(str(port.path), **kw)


def test_closing_the_link_stops_the_motors(robot):
    firmware, port = robot
    with _link(port) as link:
        assert link.request("PING").ok
    assert firmware.log[0] == "INFO" and firmware.log[-1] == "STOP"


def test_a_firmware_of_another_protocol_is_refused_clearly(robot):
    firmware, port = robot
    firmware.protocol = 2
    with pytest.raises(ProtocolMismatch, match="speaks protocol 2.*this app speaks protocol 1.*flash"):
        _link(port).open()


def test_retries_recover_lost_and_garbled_frames(robot):
    firmware, port = robot
    with _link(port) as link:
        firmware.faults.drop_replies = 1
        assert link.request("PING").ok
        firmware.faults.garble_replies = 1
        assert link.request("HEADING").values
        firmware.faults.garble_commands = 1
        assert link.request("RANGE").values == ("300",)
        assert link.stats["retries"] == 3
        assert link.stats["bad_frames"] == 1 and link.stats["rejected_frames"] == 1


def test_gives_up_after_its_retries_with_a_clear_error(robot):
    firmware, port = robot
    with _link(port, retries=2) as link:
        firmware.faults.drop_replies = 3
        with pytest.raises(LinkTimeout, match="PING: no reply"):
            link.request("PING")
        assert firmware.log.count("PING") == 3


def test_resynchronises_through_noise_and_partial_lines(robot):
    firmware, port = robot
    with _link(port) as link:
        port.inject(b"\x00\xff\xfe bootloader garbage without newline")
        firmware.faults.noise_before_reply = b"half a line<3 OK*\n!DO"
        assert link.request("PING").ok
        port.inject(b"\n<99 OK*00\n")  # a framed line with a bad checksum
        assert link.request("HEADING").ok
        assert link.stats["noise_lines"] >= 1 and link.stats["bad_frames"] >= 1


def test_a_long_drive_is_kept_alive_by_the_heartbeat(robot):
    firmware, port = robot
    with _link(port) as link:
        t0 = time.monotonic()
        event = link.move("DRIVE", 80)  # 4.9 s simulated, ~0.5 s real: longer than the 300 ms heartbeat
        assert time.monotonic() - t0 > 0.3
        assert event.name == "DONE" and float(event.fields["cm"]) == pytest.approx(80)
        assert firmware.log.count("PING") >= 2
        assert firmware.body.y == pytest.approx(80)


def test_a_silent_host_makes_the_firmware_stop():
    """The stand-in stops a motion when the host goes quiet, as the firmware's heartbeat does."""
    firmware = VirtualFirmware(Body())
    with PtyPort(firmware, time_scale=1.0) as port:
        ser = serial.serial_for_url(str(port.path), timeout=0.05)
        ser.write(encode_command(1, "MOTORS", 100, 100, 5000))
        deadline, lines = time.monotonic() + 2.0, []
        while time.monotonic() < deadline and not any(b"STOPPED" in x for x in lines):
            lines += [x for x in ser.read(4096).split(b"\n") if x]
        ser.close()
    stopped = [parse_line(x) for x in lines if b"STOPPED" in x]
    assert stopped and stopped[0].fields["reason"] == "heartbeat"


def test_unplug_and_replug_reconnects_stops_and_resumes(robot):
    firmware, port = robot
    with _link(port) as link:
        assert link.request("PING").ok
        port.unplug()
        threading.Timer(0.4, port.replug).start()
        assert link.request("HEADING").ok  # reopened at the same path, handshake again
        assert link.stats["reconnects"] == 1
        log = firmware.log
        last_info = len(log) - 1 - log[::-1].index("INFO")
        assert log[last_info + 1:] == ["STOP", "HEADING"]  # handshake, then STOP first, then ours


def test_unplug_during_a_motion_is_a_lost_motion_then_resumes(robot):
    firmware, port = robot
    with _link(port) as link:
        threading.Timer(0.15, port.unplug).start()
        threading.Timer(0.5, port.replug).start()
        with pytest.raises(MotionLost, match="vanished"):
            link.move("DRIVE", 300)
        assert "STOP" in firmware.log
        assert link.move("DRIVE", 10).name == "DONE"


def test_a_port_that_never_comes_back_is_a_clear_error(robot):
    firmware, port = robot
    link = _link(port, reconnect_timeout=0.6)
    link.open()
    port.unplug()
    with pytest.raises(LinkError, match="could not reconnect within 0.6 s"):
        link.request("PING")


def test_no_port_and_no_firmware_are_clear_errors():
    with pytest.raises(LinkError, match="cannot open serial port /dev/nonexistent-robot"):
        Link("/dev/nonexistent-robot").open()
    # loop:// echoes our own frames back: they are not replies, and nothing else answers.
    link = Link("loop://", banner_timeout=0.5)
    with pytest.raises(LinkTimeout, match="no harvester firmware answered within 0.5 s"):
        link.open()
    assert link.stats["noise_lines"] >= 1  # the echoes, dropped as unframed lines


def test_opening_a_port_that_resets_the_board_waits_for_the_banner(robot):
    """An Uno resets when its port opens: probes sent during the bootloader are lost, noise
    comes out, then the banner; the link must come up on the fresh boot, not give up."""
    firmware, port = robot
    port.reboot(0.8, noise=b"\x00\xf0\x7f\xff bootloader")
    link = _link(port, banner_timeout=3.0)
    t0 = time.monotonic()
    info = link.open()
    assert time.monotonic() - t0 >= 0.7 and info.protocol == 1
    assert link.stats["boots"] == 1
    assert set(firmware.log) == {"INFO"}  # only probes after the boot reached the firmware
    assert link.request("PING").ok
    link.close()
