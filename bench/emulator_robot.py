"""The robot firmware in the simavr robot harness: how fast the emulation runs, and what the
firmware does in simulated time (stop latency, heartbeat delay, align and drive accuracy).

    .venv/bin/python bench/emulator_robot.py [--rounds 5]

Builds the harness and the Uno firmware as the end-to-end tests do (tests/emulator), then:
speed = simulated seconds per wall second with the firmware idle (median of `rounds` runs of
5 simulated seconds, flat out); stop latency = simulated time from the STOP line's last byte
reaching the UART to both motors off (median and max over `rounds` drives); heartbeat delay =
time from the last frame to motors off beyond the 300 ms heartbeat; align error = |model
heading - target| after !DONE over 15 targets; drive error = model distance - 100 cm.
"""
from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "emulator"))

from robot_harness import RobotSim, build_firmware, build_harness  # noqa: E402
from robot_link import Link  # noqa: E402


def angle_error(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


def boot(harness: Path, elf: Path, **options) -> tuple[RobotSim, Link]:
    robot = RobotSim(harness, elf, hold=True, **options)
    link = Link(robot)
    robot.go()
    link.wait_event("BOOT", timeout=30, keepalive=False)
    return robot, link


def first_stop_after(events, t0: float) -> float:
    return next(t for _, t, left, right in events if t >= t0 and left == 0 and right == 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    harness, elf = build_harness(), build_firmware()

    speeds = []
    for _ in range(args.rounds):
        with RobotSim(harness, elf) as robot:
            t0 = time.monotonic()
            sim = robot.wait(5.0)["t"]
            speeds.append(sim / (time.monotonic() - t0))
    print(f"speed, firmware idle: median {statistics.median(speeds):.2f} simulated s per wall s "
          f"(range {min(speeds):.2f}-{max(speeds):.2f}, {args.rounds} runs)")

    latencies, hb_delays = [], []
    robot, link = boot(harness, elf, speed=1.5)
    with robot:
        assert link.call("HB 2000").ok
        for _ in range(args.rounds):
            seq = link.send("DRIVE 300")
            assert link.reply_to(seq).ok
            target = robot.state()["t"] + 0.5 + random.Random(len(latencies)).random()
            while robot.state()["t"] < target:
                try:
                    link.wait_event("never", timeout=0.1)
                except AssertionError:
                    pass
            assert link.call("STOP").ok
            link.wait_event("STOPPED", seq, keepalive=False)
            t_line = robot.rx_line_times()[-1]
            latencies.append(first_stop_after(robot.motor_events(), t_line) - t_line)
        assert link.call("HB 300").ok
        for _ in range(args.rounds):
            before = robot.state()["rx_lines"]
            seq = link.send("MOTORS 150 150 10000")
            assert link.reply_to(seq).ok
            link.wait_event("STOPPED", seq, timeout=30, keepalive=False)
            t_line = robot.rx_line_times(before)[-1]
            hb_delays.append(first_stop_after(robot.motor_events(), t_line) - t_line - 0.3)
    print(f"stop latency: median {statistics.median(latencies) * 1000:.1f} ms, "
          f"max {max(latencies) * 1000:.1f} ms simulated ({args.rounds} stops during DRIVE)")
    print(f"heartbeat: motors off a median {statistics.median(hb_delays) * 1000:.1f} ms "
          f"(max {max(hb_delays) * 1000:.1f} ms) after the 300 ms expired")

    robot, link = boot(harness, elf, speed=1.5, heading=10.0)
    with robot:
        assert link.call("HB 2000").ok
        targets = [float(t) for t in range(0, 360, 30)] + [359.5, 0.5, 181.0]
        random.Random(4).shuffle(targets)
        errors, times = [], []
        for target in targets:
            seq, event = link.motion(f"ALIGN {target:g}", timeout=90)
            errors.append(angle_error(robot.wait(0.3)["heading"], target))
            times.append(int(event.fields["ms"]))
    print(f"align: |error| median {statistics.median(errors):.2f} deg, max {max(errors):.2f} deg, "
          f"time median {statistics.median(times)} ms ({len(targets)} targets)")

    robot, link = boot(harness, elf, speed=1.5, heading=60.0)
    with robot:
        assert link.call("HB 2000").ok
        start = robot.state()
        link.motion("DRIVE 100", timeout=90)
        end = robot.wait(0.5)
        moved = ((end["x"] - start["x"]) ** 2 + (end["y"] - start["y"]) ** 2) ** 0.5
        print(f"drive 100 cm: model moved {moved:.2f} cm, heading {end['heading']:.1f} deg "
              f"(started at 60.0)")


if __name__ == "__main__":
    main()
