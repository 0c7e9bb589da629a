"""The robot harness itself, proven with a small probe sketch (probe/probe.cpp) so that a
failure here points at the emulation, not at the robot firmware."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from robot_harness import RobotSim

pytestmark = pytest.mark.slow

HMC_GAIN_1090 = 1090 / 1000    # counts per milligauss at the probe's gain setting
QMC_8G = 3000 / 1000


def sync(robot: RobotSim) -> None:
    """The host cannot rely on catching the banner (opening a port flushes it): probe instead."""
    for _ in range(20):
        robot.write_line("PING")
        while (line := robot.read_line(timeout=2)) is not None:
            if line == "PONG":
                return
    pytest.fail("probe sketch never answered PING")


def mag_reading(robot: RobotSim) -> tuple[int, int, int]:
    reply = robot.ask("MAG")
    assert reply and reply.startswith("MAG "), reply
    x, y, z = map(int, reply.split()[1:])
    return x, y, z


@pytest.mark.parametrize("chip", ["hmc", "qmc", "none"])
def test_probe_finds_the_configured_magnetometer(start_robot, probe_elf, chip):
    robot = start_robot(probe_elf, mag=chip)
    sync(robot)
    # Reset the sketch through the watchdog so its banner is printed while the port is open.
    robot.write_line("HANG")
    assert robot.read_line(timeout=10) == f"BOOT mag={chip}"
    assert robot.state()["resets"] == 1


@pytest.mark.parametrize("chip,scale", [("hmc", HMC_GAIN_1090), ("qmc", QMC_8G)])
def test_magnetometer_reports_the_model_heading(start_robot, probe_elf, chip, scale):
    robot = start_robot(probe_elf, mag=chip)
    sync(robot)
    for heading in [0, 37, 90, 145, 180, 222.5, 270, 359]:
        robot.set_heading(heading)
        robot.wait(0.15)      # longer than one output period of either chip
        x, y, z = mag_reading(robot)
        measured = math.degrees(math.atan2(y, x)) % 360
        assert abs((measured - heading + 180) % 360 - 180) < 0.5, (heading, x, y)
        assert math.hypot(x, y) == pytest.approx(250 * scale, rel=0.01)
        assert z == pytest.approx(-420 * scale, rel=0.01)


def test_hard_iron_offset_shifts_the_readings(start_robot, probe_elf):
    robot = start_robot(probe_elf, mag="hmc", offset=(120.0, -80.0))
    sync(robot)
    readings = []
    for heading in range(0, 360, 30):
        robot.set_heading(heading)
        robot.wait(0.15)
        readings.append(mag_reading(robot))
    xs, ys = [r[0] for r in readings], [r[1] for r in readings]
    # the centre of the circle the readings trace is the offset
    assert (max(xs) + min(xs)) / 2 == pytest.approx(120 * HMC_GAIN_1090, abs=3)
    assert (max(ys) + min(ys)) / 2 == pytest.approx(-80 * HMC_GAIN_1090, abs=3)


def test_hmc_identification_registers(start_robot, probe_elf):
    robot = start_robot(probe_elf, mag="hmc")
    sync(robot)
    assert robot.ask("HID") == "HID 48 34 33"      # 'H', '4', '3'


@pytest.mark.parametrize("cm", [5, 29.5, 30.5, 100, 250])
def test_ranger_echo_follows_the_wall(start_robot, probe_elf, cm):
    robot = start_robot(probe_elf, wall=cm)
    sync(robot)
    reply = robot.ask("RNG")
    echo_us = int(reply.split()[1])
    # pulseIn reads slightly short while serial interrupts run, like on the real board
    assert echo_us / 58 == pytest.approx(cm, rel=0.02, abs=0.5)


def test_ranger_without_a_wall_or_facing_away_times_out(start_robot, probe_elf):
    robot = start_robot(probe_elf)
    sync(robot)
    assert robot.ask("RNG") == "RNG 0"             # 30 ms "no echo" pulse > probe's timeout
    robot.set_wall(60)
    robot.wait(0.03)                                # the "no echo" pulse is still running
    assert int(robot.ask("RNG").split()[1]) > 0
    robot.set_heading(40)                           # 40 degrees off the wall's normal
    assert robot.ask("RNG") == "RNG 0"


def test_motor_pwm_and_direction_drive_the_model(start_robot, probe_elf):
    robot = start_robot(probe_elf)
    sync(robot)
    assert robot.ask("MOT 255 255") == "OK"
    state = robot.wait(2.0)
    assert (state["left"], state["right"]) == (255, 255)
    speed = (state["v_left"] + state["v_right"]) / 2
    assert speed == pytest.approx(16.3, rel=0.01)
    assert state["y"] > 25 and abs(state["x"]) < 5        # heading 0 is north (+y)

    assert robot.ask("MOT 140 -140") == "OK"              # spin clockwise in place
    before = robot.wait(0.5)                              # once the forward motion died away
    after = robot.wait(1.0)
    assert (after["left"], after["right"]) == (140, -140)
    turned = (after["heading"] - before["heading"]) % 360
    assert 20 < turned < 180
    assert after["odometer"] - before["odometer"] < 1.0

    assert robot.ask("MOT -200 -200") == "OK"             # reverse
    before = robot.wait(0.5)
    after = robot.wait(1.0)
    dx, dy = after["x"] - before["x"], after["y"] - before["y"]
    heading = math.radians(after["heading"])
    assert dx * math.sin(heading) + dy * math.cos(heading) < -8

    assert robot.ask("MOT 20 -20") == "OK"                # inside the deadband
    robot.wait(0.5)
    before = robot.state()
    after = robot.wait(1.0)
    assert after["odometer"] == pytest.approx(before["odometer"], abs=1e-6)
    assert after["heading"] == pytest.approx(before["heading"], abs=1e-6)

    assert robot.ask("MOT 0 0") == "OK"
    events = robot.motor_events()
    assert events[-1][2:] == (0, 0)
    assert [e[0] for e in events] == list(range(len(events)))
    assert all(b[1] >= a[1] for a, b in zip(events, events[1:]))


def test_watchdog_reset_is_counted(start_robot, probe_elf):
    robot = start_robot(probe_elf)
    sync(robot)
    assert robot.ask("MOT 100 100") == "OK"
    robot.write_line("HANG")
    assert robot.read_line(timeout=10) == "BOOT mag=hmc"
    state = robot.state()
    assert state["resets"] == 1
    assert (state["left"], state["right"]) == (0, 0)     # pins are inputs after a reset
    sync(robot)                                          # and the UART works again


def test_throttled_clock_never_runs_ahead_of_real_time(start_robot, probe_elf):
    robot = start_robot(probe_elf, speed=1.0)
    t0, s0 = time.monotonic(), robot.state()["t"]
    s1 = robot.wait(1.0)["t"]
    # a stall of up to 50 ms may be made up; beyond that the clock does not race
    assert time.monotonic() - t0 >= (s1 - s0) - 0.1


def test_throttled_clock_does_not_make_up_a_stall(start_robot, probe_elf):
    # A stalled simulation (here: stopped 1 s) resumes at the set rate: it makes up at most a
    # few tens of ms, so a host keeping a heartbeat by the wall clock is never outrun. Half
    # speed, so that racing to catch up (flat out is faster than real time) would show.
    # (A busy machine only lengthens the wall time measured, never shortens it.)
    speed = 0.5
    robot = start_robot(probe_elf, speed=speed)
    sync(robot)
    t0, s0 = time.monotonic(), robot.state()["t"]
    os.kill(robot.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(1.0)
    finally:
        os.kill(robot.proc.pid, signal.SIGCONT)
    stalled = time.monotonic() - t0
    s1 = robot.wait(0.5)["t"]
    assert time.monotonic() - t0 >= stalled + (s1 - s0) / speed - 0.1


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"   # a zombie has exited
    except FileNotFoundError:
        return False


def test_harness_exits_when_its_controller_dies(harness_bin, probe_elf, tmp_path):
    """A test process killed outright must not leave a simulator running."""
    script = tmp_path / "controller.py"
    script.write_text(textwrap.dedent(f"""
        import subprocess, sys
        p = subprocess.Popen([{str(harness_bin)!r}, {str(probe_elf)!r}],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        p.stdout.readline()
        print(p.pid, flush=True)
        sys.stdin.read()
    """))
    ctl = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    sim_pid = int(ctl.stdout.readline())
    os.kill(sim_pid, 0)                                  # it runs
    ctl.send_signal(signal.SIGKILL)
    ctl.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if not _alive(sim_pid):
            return
        time.sleep(0.05)
    os.kill(sim_pid, signal.SIGKILL)
    pytest.fail("the harness outlived its controller")


INNER_CONFTEST = '''
import importlib.util, sys
sys.path.insert(0, {emu!r})
spec = importlib.util.spec_from_file_location("emulator_fixtures", {conftest!r})
fixtures = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fixtures)
harness_bin, probe_elf, start_robot = fixtures.harness_bin, fixtures.probe_elf, fixtures.start_robot
'''

INNER_TESTS = '''
import pytest

def _started(robot):
    # the simulators of the tests before this one must be gone already (fixture teardown)
    import os
    earlier = open({pids!r}).read().split() if os.path.exists({pids!r}) else []
    leaks = [p for p in earlier if os.path.exists(f"/proc/{{p}}") and
             open(f"/proc/{{p}}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    with open({pids!r}, "a") as f:
        f.write(f"{{robot.proc.pid}}\\n")
    with open({pids!r} + ".leaks", "a") as f:
        f.write("".join(f"{{p}}\\n" for p in leaks))

def test_fails(start_robot, probe_elf):
    _started(start_robot(probe_elf))
    assert False, "a failing end-to-end test"

def test_raises(start_robot, probe_elf):
    _started(start_robot(probe_elf))
    raise RuntimeError("an error inside a test")

@pytest.mark.timeout(3)
def test_times_out(start_robot, probe_elf):
    robot = start_robot(probe_elf)
    _started(robot)
    robot.wait(10_000)
'''


def test_failing_tests_leave_no_simulator_running(tmp_path):
    """The issue: the harness and tests stop their processes cleanly even when a test fails."""
    pids = tmp_path / "pids.txt"
    (tmp_path / "conftest.py").write_text(INNER_CONFTEST.format(
        emu=str(Path(__file__).parent), conftest=str(Path(__file__).parent / "conftest.py")))
    (tmp_path / "test_inner.py").write_text(INNER_TESTS.format(pids=str(pids)))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-o", "addopts=", str(tmp_path / "test_inner.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert "3 failed" in proc.stdout, proc.stdout[-2000:]
    started = [int(p) for p in pids.read_text().split()]
    assert len(started) == 3
    assert Path(f"{pids}.leaks").read_text() == "", "a failed test's simulator ran on"
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in started) and time.monotonic() < deadline:
        time.sleep(0.05)
    survivors = [p for p in started if _alive(p)]
    for p in survivors:
        os.kill(p, signal.SIGKILL)
    assert not survivors, "simulators outlived their failed tests"
