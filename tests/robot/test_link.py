"""The serial link on a pseudo-terminal pair against the stand-in firmware, with the faults of
a real cable injected: lost and garbled frames, noise, resets, an unplugged port, a firmware of
another protocol version. (tests/robot/test_link_emulator.py runs it against the real firmware.)"""

import threading
import time

import pytest
import serial

from host.robot.link import Link, LinkError, LinkTimeout, MotionLost, ProtocolMismatch, FirmwareError
from host.robot.protocol import encode_command, parse_line
from host.robot.virtual_firmware import Body, PtyPort, VirtualFirmware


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


def test_handshake_reads_version_and_hash(robot):
    firmware, port = robot
    with _link(port) as link:
        assert link.info.protocol == 1 and link.info.firmware == firmware.firmware
        assert link.info.params_hash == firmware.params_hash
        assert link.request("PING").ok
    assert firmware.log[0] == "INFO" and firmware.log[-1] == "STOP"  # closing stops the motors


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


def test_firmware_refusals_are_errors_with_the_tables_name(robot):
    firmware, port = robot
    with _link(port) as link:
        with pytest.raises(FirmwareError, match="ERR 7 OUT_OF_RANGE") as err:
            link.request("DRIVE", 900)
        assert err.value.name == "OUT_OF_RANGE" and "outside the command's range" in str(err.value)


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


def test_a_reset_during_a_motion_is_reported_and_the_link_goes_on(robot):
    firmware, port = robot
    with _link(port) as link:
        threading.Timer(0.15, port.reset).start()
        with pytest.raises(MotionLost, match="rebooted"):
            link.move("DRIVE", 200)
        assert link.request("PING").ok
        assert link.move("TURN", 30).name == "DONE"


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
