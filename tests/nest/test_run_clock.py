"""The run clock's ticks carry no float noise from the size of unix time."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from host.nest import store


def _run(started: float, tick_seconds: float = 0.5) -> store.Run:
    run = store.Run.__new__(store.Run)  # the clock alone: its start, stop and tick
    run.started_at, run.stopped_at, run.tick_seconds = float(started), None, tick_seconds
    return run


def test_a_tick_at_a_whole_number_of_milliseconds_is_exact():
    started = float(1_766_000_000)
    run = _run(started)
    assert (started + 30.95) - started != 30.95  # the float noise there is, at this size of unix time
    assert run.tick(started + 30.95) == 61.9 and repr(run.tick(started + 30.95)) == "61.9"
    assert run.tick(started + 0.0005) == 0.001


@given(st.integers(0, 10_000_000), st.integers(1_000_000_000, 2_000_000_000))
def test_every_millisecond_after_any_start_is_its_exact_tick(ms, start):
    """tick = elapsed / 0.5 s, with the elapsed time to the microsecond: the tick printed is the
    one the millisecond gives, never 61.90000009536743."""
    run = _run(start)
    assert run.tick(float(start) + ms / 1000) == round(ms / 500, 6) == ms / 500
