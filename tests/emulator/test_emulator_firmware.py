"""The robot firmware's real Uno binary (.pio/build/uno/firmware.elf) running in the simavr robot
harness: what firmware/README.md promises, checked against the robot model's ground truth.

Times in assertions are simulated time (the harness's clock), never wall time.  Tests whose
motion outlasts the heartbeat run the clock at most MOTION_SPEED times real time and set the
heartbeat to MOTION_HEARTBEAT_MS: the host keeps the heartbeat by the wall clock, as a real host
does, and a loaded machine that stalls the test process for a moment must not stop the motion.
The heartbeat's own test uses the default 300 ms.
"""
from __future__ import annotations

import random
import time

import pytest

from robot_harness import RobotSim
from robot_link import Line, Link, frame

pytestmark = pytest.mark.slow

HMC_COUNTS_PER_MG = 1090 / 1000    # the firmware's HMC5883L gain (config B 0x20)
CHIP_NAMES = {"hmc": "HMC5883L", "qmc": "QMC5883L", "none": "none"}
MOTION_SPEED = 4.0
MOTION_HEARTBEAT_MS = 6000
MILLIS_TICK_S = 64 * 256 / 16e6  # Arduino's millis() advances on timer 0's overflow: 1.024 ms


def angle_error(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


def boot(start_robot, elf, motion: bool = False, **options) -> tuple[RobotSim, Link, Line]:
    """Opens the port while the MCU is held in reset, then releases it, so the boot banner is
    seen the way a host sees it after opening a real Uno's port.  `motion`: a test of long
    motions (clock and heartbeat as explained at the top)."""
    if motion:
        options["speed"] = MOTION_SPEED
    robot = start_robot(elf, hold=True, **options)
    link = Link(robot)
    robot.go()
    try:
        banner = link.wait_event("BOOT", timeout=30, keepalive=False)
    except AssertionError:
        state = robot.state()
        pytest.fail(f"no !BOOT banner; the MCU is {state['cpu']} at t={state['t']:.3f} s; "
                    f"simavr says:\n{robot.log_tail()}")
    if motion:
        assert link.call(f"HB {MOTION_HEARTBEAT_MS}").ok
    return robot, link, banner


def keep_alive_for(robot: RobotSim, link: Link, sim_seconds: float) -> dict:
    """Lets `sim_seconds` of simulated time pass while the host keeps the heartbeat."""
    target = robot.state()["t"] + sim_seconds
    while True:
        try:
            link.wait_event("never", timeout=0.15)
        except AssertionError:
            pass
        state = robot.state()
        if state["t"] >= target:
            return state


def first_stop_after(events, t0: float) -> float:
    """Simulated time of the first motor change after t0 that leaves both motors off."""
    for _, t, left, right in events:
        if t >= t0 and left == 0 and right == 0:
            return t
    raise AssertionError(f"motors never stopped after t={t0}: {events[-5:]}")


def reversals_under_power(events) -> list:
    """Consecutive motor changes in which a wheel goes from forward to backward (or back)
    without passing through PWM 0: the H-bridge reversed under load."""
    return [(a, b) for a, b in zip(events, events[1:])
            if a[2] * b[2] < 0 or a[3] * b[3] < 0]


# ------------------------------------------------------------------ boot, sensors

@pytest.mark.parametrize("chip", ["hmc", "qmc"])
def test_banner_names_the_magnetometer_and_heading_follows_the_robot(start_robot, firmware_elf,
                                                                     chip):
    robot, link, banner = boot(start_robot, firmware_elf, mag=chip)
    f = banner.fields
    assert f["proto"] == "1"
    assert f["mag"] == CHIP_NAMES[chip]
    assert f["cal"] == "none"                       # a blank EEPROM holds no calibration
    assert f["reset"] == "power"
    assert len(f["hash"]) == 8 and int(f["hash"], 16) >= 0
    assert robot.state()["motor_on_changes"] == 0     # motors off from reset to banner

    info = link.call("INFO")
    assert info.ok and info.fields["mag"] == CHIP_NAMES[chip] and info.fields["hash"] == f["hash"]
    for heading in [0.0, 47.0, 90.0, 183.5, 271.0, 359.0]:
        robot.set_heading(heading)
        robot.wait(0.1)
        reply = link.call("HEADING")
        assert reply.ok, reply.raw
        assert angle_error(float(reply.words[1]), heading) <= 1.0, (heading, reply.raw)


def test_without_a_magnetometer_compass_commands_fail_and_nothing_moves(start_robot,
                                                                         firmware_elf):
    robot, link, banner = boot(start_robot, firmware_elf, mag="none")
    assert banner.fields["mag"] == "none"
    assert link.call("HEADING").error_code == 9
    assert link.call("ALIGN 90").error_code == 9
    assert link.call("TURN 45").error_code == 9
    assert robot.wait(0.5)["motor_on_changes"] == 0


def test_range_reports_the_wall(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf)
    assert link.call("RANGE").words[1:] == ["300"]  # nothing within 300 cm
    for cm in [12, 45, 150, 280]:
        robot.set_wall(cm)
        robot.wait(0.1)
        reply = link.call("RANGE")
        assert reply.ok and abs(int(reply.words[1]) - cm) <= max(2, 0.02 * cm), (cm, reply.raw)


# ------------------------------------------------------------------ motion

def test_align_reaches_targets_all_around_the_circle(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, heading=10.0, motion=True)
    targets = [float(t) for t in range(0, 360, 30)] + [359.5, 0.5, 181.0]
    random.Random(4).shuffle(targets)
    for target in targets:
        since = robot.state()["motor_changes"]
        seq, event = link.motion(f"ALIGN {target:g}", timeout=90)
        assert event.name == "DONE", event.raw
        assert not reversals_under_power(robot.motor_events(since)), target
        state = robot.state()
        assert angle_error(state["heading"], target) <= 2.0, (target, state["heading"])
        assert angle_error(float(event.fields["heading"]), state["heading"]) <= 2.0
        settled = robot.wait(0.3)                   # done means settled: it stays there
        assert settled["left"] == settled["right"] == 0
        assert angle_error(settled["heading"], target) <= 2.0, (target, settled["heading"])


def test_calibration_removes_a_hard_iron_offset_and_persists(start_robot, firmware_elf):
    offset = (150.0, -100.0)                        # milligauss, on the robot
    robot, link, _ = boot(start_robot, firmware_elf, offset=offset, motion=True)
    worst = 0.0
    for heading in range(0, 360, 45):
        robot.set_heading(heading)
        robot.wait(0.1)
        worst = max(worst, angle_error(float(link.call("HEADING").words[1]), heading))
    assert worst > 20                               # uncalibrated, the offset matters

    seq, event = link.motion("CAL 8000", timeout=90)
    assert event.name == "DONE", event.raw
    robot.wait(0.5)                                 # the spin coasts out
    assert int(event.fields["ox"]) == pytest.approx(offset[0] * HMC_COUNTS_PER_MG, abs=8)
    assert int(event.fields["oy"]) == pytest.approx(offset[1] * HMC_COUNTS_PER_MG, abs=8)
    for heading in [20.0, 110.0, 200.0, 290.0]:
        robot.set_heading(heading)
        robot.wait(0.1)
        assert angle_error(float(link.call("HEADING").words[1]), heading) <= 2.0
    assert link.call("INFO").fields["cal"] == "ok"
    seq, event = link.motion("ALIGN 135", timeout=60)
    assert event.name == "DONE"
    assert angle_error(robot.state()["heading"], 135) <= 2.0

    robot.reset()                                   # the record survives in EEPROM
    banner = link.wait_event("BOOT", timeout=30, keepalive=False)
    assert banner.fields["cal"] == "ok" and banner.fields["reset"] == "external", banner.raw
    robot.set_heading(250.0)
    robot.wait(0.1)
    assert angle_error(float(link.call("HEADING").words[1]), 250.0) <= 2.0

    robot.eeprom(5, robot.eeprom(5) ^ 0x40)         # corrupt the offset: the CRC must catch it
    robot.reset()
    banner = link.wait_event("BOOT", timeout=30, keepalive=False)
    assert banner.fields["cal"] == "bad", banner.raw
    assert link.call("INFO").fields["cal"] == "bad"
    assert robot.state()["resets"] == 0             # only the two external resets happened


def test_turn_rotates_by_the_relative_angle_clockwise_positive(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, heading=10.0, motion=True)
    expected = 10.0
    for angle in (90, -45, 270):
        before = robot.state()["turned"]
        seq, event = link.motion(f"TURN {angle}", timeout=60)
        assert event.name == "DONE", event.raw
        state = robot.wait(0.3)
        expected = (expected + angle) % 360
        assert state["turned"] - before == pytest.approx(angle, abs=2.5)   # the long way too
        assert angle_error(state["heading"], expected) <= 2.0


def test_raw_motors_run_for_their_duration(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, motion=True)
    since = robot.state()["motor_changes"]
    seq, event = link.motion("MOTORS 200 -120 500", timeout=30)
    assert event.name == "DONE", event.raw
    events = robot.motor_events(since)
    on = next(e for e in events if (e[2], e[3]) == (200, -120))
    off = first_stop_after(events, on[1])
    assert off - on[1] == pytest.approx(0.5, abs=0.02)
    # stopping the reversing wheel leaves its direction pin alone: it never reads forward
    assert not reversals_under_power(events), events
    assert all(right <= 0 for _, t, _, right in events if t >= on[1]), events


def test_drive_100_cm_ends_within_3_cm_of_100_cm(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, heading=60.0, motion=True)
    start = robot.state()
    seq, event = link.motion("DRIVE 100", timeout=90)
    assert event.name == "DONE", event.raw
    end = robot.wait(0.5)                           # let it coast to a stop
    moved = ((end["x"] - start["x"]) ** 2 + (end["y"] - start["y"]) ** 2) ** 0.5
    assert abs(moved - 100) <= 3.0, moved
    assert angle_error(end["heading"], 60.0) <= 3.0  # heading hold against the motors' bias
    assert abs(float(event.fields["cm"]) - 100) <= 3.0


def test_wall_at_25_cm_stops_the_drive(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, wall=25.0, motion=True)
    seq, event = link.motion("DRIVE 100", timeout=60)
    assert event.name == "STOPPED" and event.fields["reason"] == "obstacle", event.raw
    assert abs(int(float(event.fields["range"])) - 25) <= 2
    end = robot.wait(0.5)
    assert end["left"] == end["right"] == 0
    assert end["odometer"] < 5.0 and not end["collided"]
    assert float(event.fields["cm"]) < 5.0


def test_obstacle_met_while_driving_reports_the_distance_driven(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, wall=80.0, motion=True)
    seq, event = link.motion("DRIVE 100", timeout=60)
    assert event.name == "STOPPED" and event.fields["reason"] == "obstacle", event.raw
    end = robot.wait(0.5)
    assert 45 <= end["odometer"] <= 55              # stopped about 30 cm short of the wall
    assert abs(float(event.fields["cm"]) - end["odometer"]) <= 3.0
    assert float(event.fields["range"]) < 30 and end["range_cm"] > 20


def test_heartbeat_stops_the_motors_when_the_host_goes_quiet(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf)
    for hb_ms in (300, 1000):
        if hb_ms != 300:
            assert link.call(f"HB {hb_ms}").words[1:] == [str(hb_ms)]
        lines_before = robot.state()["rx_lines"]
        seq = link.send("MOTORS 150 150 10000")
        assert link.reply_to(seq).ok
        event = link.wait_event("STOPPED", seq, timeout=30, keepalive=False)
        assert event.fields["reason"] == "heartbeat", event.raw
        last_frame = robot.rx_line_times(lines_before)[-1]
        stopped = first_stop_after(robot.motor_events(), last_frame)
        # millis() counts timer 0's 1.024 ms ticks and lags real time by up to one, so the lapse,
        # counted from the last byte, may end up to one tick early
        assert hb_ms / 1000 - MILLIS_TICK_S <= stopped - last_frame <= hb_ms / 1000 + 0.05
        assert robot.wait(0.5)["v_left"] == 0


def test_frames_with_bad_checksums_do_not_feed_the_heartbeat(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf)
    lines_before = robot.state()["rx_lines"]
    seq = link.send("MOTORS 150 150 10000")
    assert link.reply_to(seq).ok
    good = frame(b">1 PING")
    bad = good[:-3] + b"%02X\n" % (int(good[-3:-1], 16) ^ 0x5A)
    stopped = None
    end = time.monotonic() + 30                     # wall time: the emulator may run slowly
    answered = True
    while time.monotonic() < end:                   # a host that only sends corrupt frames
        if answered:                                # one at a time: a flood would overrun the
            robot.serial.write(bad)                 # Uno's receive buffer on a slow machine
            answered = False
        line = link.pump(0.01)
        if line is not None and line.kind == "<":
            assert link.replies.pop().error_code == 1
            answered = True
        stopped = next((e for e in link.events if e.name == "STOPPED"), None)
        if stopped:
            break
    assert stopped is not None and stopped.fields["reason"] == "heartbeat", stopped
    motors_frame = robot.rx_line_times(lines_before)[0]
    off = first_stop_after(robot.motor_events(), motors_frame)
    assert 0.3 <= off - motors_frame <= 0.35


def test_stop_during_a_drive_halts_within_50_ms(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, motion=True)
    seq = link.send("DRIVE 300")
    assert link.reply_to(seq).ok
    running = keep_alive_for(robot, link, 1.0)
    assert running["left"] > 0 and running["right"] > 0
    busy = link.call("ALIGN 90")                    # one motion at a time; the drive goes on
    assert busy.error_code == 8, busy.raw
    assert robot.state()["left"] > 0
    stop = link.call("STOP")
    assert stop.ok
    event = link.wait_event("STOPPED", seq, timeout=10, keepalive=False)
    assert event.fields["reason"] == "stop", event.raw
    stop_line = robot.rx_line_times()[-1]           # nothing was sent after the STOP
    assert first_stop_after(robot.motor_events(), stop_line) - stop_line <= 0.050
    assert link.call("STATUS").fields["state"] == "IDLE"


def test_a_lost_compass_stops_the_motion(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, motion=True)
    seq = link.send("ALIGN 180")
    assert link.reply_to(seq).ok
    keep_alive_for(robot, link, 0.3)
    robot.unplug_magnetometer()
    event = link.wait_event(("DONE", "STOPPED"), seq, timeout=30)
    assert event.name == "STOPPED" and event.fields["reason"] == "sensor", event.raw
    assert link.call("HEADING").error_code == 10
    state = robot.wait(0.3)
    assert state["left"] == state["right"] == 0


def test_a_stuck_i2c_bus_stops_the_motion_and_does_not_hang_the_loop(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, motion=True)
    seq = link.send("ALIGN 180")
    assert link.reply_to(seq).ok
    keep_alive_for(robot, link, 0.3)
    t0 = robot.state()["t"]
    robot.wedge_i2c_bus()
    event = link.wait_event(("DONE", "STOPPED"), seq, timeout=30)
    assert event.name == "STOPPED" and event.fields["reason"] == "sensor", event.raw
    assert first_stop_after(robot.motor_events(), t0) - t0 <= 0.25   # before the watchdog
    assert link.call("HEADING").error_code == 10
    assert link.call("PING").ok and robot.state()["resets"] == 0
    robot.wedge_i2c_bus(False)
    robot.wait(0.5)                                 # the spin coasts out
    robot.set_heading(300.0)
    robot.wait(0.2)
    assert angle_error(float(link.call("HEADING").words[1]), 300.0) <= 1.0


def test_a_compass_that_comes_back_is_set_up_again(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, motion=True)
    robot.unplug_magnetometer()
    assert link.call("HEADING").error_code == 10
    robot.unplug_magnetometer(False)                # power-on registers: not measuring
    for heading in (90.0, 200.0):
        robot.set_heading(heading)
        robot.wait(0.2)
        reply = link.call("HEADING")
        assert reply.ok and angle_error(float(reply.words[1]), heading) <= 1.0, reply.raw


# ------------------------------------------------------------------ bad input

PRINTABLE = bytes(range(0x20, 0x7F))
NOT_PRINTABLE = bytes([*range(0x00, 0x20), *range(0x7F, 0x100)]).replace(b"\n", b"").replace(
    b"\r", b"")


def _crc_frame(body: bytes, rng: random.Random) -> bytes:
    data = frame(body)
    return data if rng.random() < 0.7 else data[:-3] + data[-3:-1].lower() + b"\n"


def bad_line(rng: random.Random, seq: int) -> tuple[bytes, int | None, bool]:
    """One random or malformed line: (bytes with newline, the error code it must get, whether
    it is framed; unframed lines get no reply).  None of them is a valid command."""
    s = str(seq).encode()
    kind = rng.random()
    if kind < 0.25:                                 # unframed noise: dropped, no reply
        body = bytes(rng.choice(range(256)) for _ in range(rng.randint(0, 60)))
        body = body.replace(b"\n", b"").lstrip(b">")
        return body + b"\n", None, False
    if kind < 0.30:                                 # framed noise, no checksum
        body = b">" + bytes(rng.choice(range(256)) for _ in range(rng.randint(0, 40)))
        body = body.replace(b"\n", b"").replace(b"\r", b"").replace(b"*", b"")
        return body + b"\n", 2, True
    if kind < 0.45:                                 # a good command with a wrong checksum
        good = frame(b">" + s + b" " + rng.choice([b"PING", b"DRIVE 50", b"ALIGN 90",
                                                    b"MOTORS 200 200 1000", b"STATUS"]))
        wrong = (int(good[-3:-1], 16) ^ rng.randint(1, 255))
        return good[:-3] + b"%02X\n" % wrong, 1, True
    if kind < 0.55:                                 # no well-formed *HH at the end
        body = b">" + s + b" DRIVE 50"
        tail = rng.choice([b"", b"*", b"*1", b"*G1", b"*123", b"**", b" *AB x"])
        return body + tail + b"\n", 2, True
    if kind < 0.60:                                 # a non-printable byte inside
        body = bytearray(b">" + s + b" MOTORS 200 200 1000")
        body.insert(rng.randint(1, len(body)), rng.choice(NOT_PRINTABLE))
        return frame(bytes(body)), 2, True
    if kind < 0.65:                                 # over-long
        body = b">" + s + b" " + bytes(rng.choice(PRINTABLE) for _ in range(rng.randint(48, 150)))
        return frame(body), 3, True
    if kind < 0.72:                                 # bad sequence numbers
        bad_seq = rng.choice([b"", b"abc", b"65536", b"70000", b"-1", b"1.5", b"1e3"])
        return _crc_frame(b">" + bad_seq + b" PING" if bad_seq else b"> PING", rng), 4, True
    if kind < 0.80:                                 # unknown or missing command
        cmd = rng.choice([b"FLY 3", b"drive 50", b"Ping", b"", b"DRIVEX 10", b"STOPP",
                          b"ALIGNED 10"])
        return _crc_frame(b">" + s + (b" " + cmd if cmd else b""), rng), 5, True
    if kind < 0.90:                                 # wrong argument count or form
        args = rng.choice([b"DRIVE", b"DRIVE 10 20", b"DRIVE abc", b"DRIVE 1e3", b"DRIVE 10cm",
                           b"ALIGN 1..2", b"ALIGN +-5", b"MOTORS 10 10", b"MOTORS 1 2 3 4",
                           b"TURN", b"HB", b"DRIVE 1234567890", b"ALIGN .5", b"STOP 1",
                           b"PING x"])
        return _crc_frame(b">" + s + b" " + args, rng), 6, True
    args = rng.choice([b"DRIVE 0", b"DRIVE 501", b"DRIVE -5", b"ALIGN 360", b"ALIGN -1",
                       b"TURN 361", b"TURN -400", b"MOTORS 256 0 100", b"MOTORS 0 -256 100",
                       b"MOTORS 10 10 0", b"MOTORS 10 10 10001", b"HB 49", b"HB 10001",
                       b"CAL 1999", b"CAL 30001"])
    return _crc_frame(b">" + s + b" " + args, rng), 7, True


def test_random_and_malformed_lines_never_move_a_motor_nor_reset(start_robot, firmware_elf):
    robot, link, _ = boot(start_robot, firmware_elf, wall=100.0)
    link.sync()
    rng = random.Random(20261213)
    # Lines are pipelined, but the bytes the firmware may not have consumed yet never exceed
    # its 64-byte receive buffer, so a line lost to an overrun is the firmware's fault.
    outstanding: list[tuple[bytes, int, int]] = []   # framed lines awaiting their reply
    window = 0                                       # bytes not yet known to be consumed
    trailing = 0                                     # of which sent after the last framed line
    framed = 0

    def collect() -> None:
        nonlocal window
        for data, code, seq in outstanding:
            reply = link.next_reply()
            assert reply.error_code == code, (data, reply.raw)
            assert reply.seq == (seq if code >= 5 else None), (data, reply.raw)
        outstanding.clear()
        window = trailing

    for n in range(10_000):
        seq = n % 60000 + 1
        data, code, is_framed = bad_line(rng, seq)
        if window and window + len(data) > 60:
            collect()
            if window and window + len(data) > 60:   # only dropped lines are in the buffer
                assert link.call("PING").ok
                assert not link.replies, f"a dropped line got a reply: {link.replies[0].raw}"
                window = trailing = 0
        robot.serial.write(data)
        window += len(data)
        trailing += len(data)
        if is_framed:
            framed += 1
            outstanding.append((data, code, seq))
            trailing = 0
    collect()
    assert link.call("PING").ok
    assert not link.replies and not link.events, [x.raw for x in link.replies + link.events]
    state = robot.state()
    assert framed > 7000
    assert state["motor_changes"] == 0 and state["motor_on_changes"] == 0
    assert state["resets"] == 0
    status = link.call("STATUS")
    assert status.fields["state"] == "IDLE" and status.fields["left"] == "0"
