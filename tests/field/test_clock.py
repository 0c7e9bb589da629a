"""The field's simulated clock: one part runs at a time, time moves only while all wait, the
order is fixed by the wake-ups (ties by joining order), a killed part ends at its next wait."""

from __future__ import annotations

import pytest

from host.field.clock import Killed, SimClock


def test_parts_take_turns_in_simulated_time_in_a_fixed_order():
    clock = SimClock(quantum=0.05)
    log = []
    steps = []
    clock.add_world(lambda t0, t1: steps.append((t0, t1)))

    def walker(name, period, n):
        def run():
            for _ in range(n):
                log.append((round(clock.now, 6), name))
                clock.sleep(period)
        return run

    clock.spawn("a", walker("a", 0.3, 4))
    clock.spawn("b", walker("b", 0.2, 5))
    clock.run()
    times = [t for t, _ in log]
    assert times == sorted(times)
    assert log[:3] == [(0.0, "a"), (0.0, "b"), (0.2, "b")]
    assert (0.6, "a") in log and (0.6, "b") in log and log.index((0.6, "a")) < log.index((0.6, "b"))
    # the world was stepped over contiguous quanta of at most 0.05 s, up to the last wake-up
    assert all(abs(s[1] - s[0]) <= 0.05 + 1e-12 for s in steps)
    assert all(abs(a[1] - b[0]) < 1e-12 for a, b in zip(steps, steps[1:]))
    assert steps[0][0] == 0.0 and steps[-1][1] == pytest.approx(1.2)  # a's 4th sleep ends at 1.2 s


def test_a_ready_condition_wakes_a_part_before_its_timeout():
    clock = SimClock(quantum=0.01)
    box = {"data": False, "woke": None}

    def world(t0, t1):
        if t1 >= 0.123:
            box["data"] = True
    clock.add_world(world)

    def reader():
        clock.wait_until(5.0, ready=lambda: box["data"])
        box["woke"] = clock.now

    clock.spawn("reader", reader)
    clock.run()
    assert box["woke"] == pytest.approx(0.13, abs=1e-9)  # the first quantum boundary past 0.123


def test_the_same_parts_give_the_same_interleaving_every_time():
    def once():
        clock = SimClock(quantum=0.02)
        log = []
        for k in range(4):
            def run(k=k):
                for i in range(30):
                    log.append((round(clock.now, 6), k))
                    clock.sleep(0.01 * ((i * (k + 3)) % 7 + 1))
            clock.spawn(f"p{k}", run)
        clock.run()
        return log
    assert once() == once()


def test_a_killed_part_ends_at_its_next_wait_and_the_others_go_on():
    clock = SimClock()
    done = {"victim": 0, "other": 0, "finally": False}

    def victim():
        try:
            while True:
                done["victim"] += 1
                clock.sleep(1.0)
        finally:
            done["finally"] = True

    v = clock.spawn("victim", victim)

    def killer():
        clock.sleep(3.5)
        clock.kill(v)
        for _ in range(5):
            done["other"] += 1
            clock.sleep(1.0)

    clock.spawn("killer", killer)
    clock.run()
    assert done["victim"] == 4 and done["finally"] and done["other"] == 5
    assert not v.alive and v.error is None


def test_a_part_that_raises_is_recorded_and_the_field_goes_on():
    clock = SimClock()

    def broken():
        clock.sleep(1)
        raise ValueError("boom")

    p = clock.spawn("broken", broken)
    clock.spawn("fine", lambda: clock.sleep(2))
    clock.run()
    assert isinstance(p.error, ValueError) and clock.now == pytest.approx(2.0)


def test_only_a_part_can_wait():
    with pytest.raises(RuntimeError, match="only a part"):
        SimClock().sleep(1.0)
    assert issubclass(Killed, BaseException) and not issubclass(Killed, Exception)
