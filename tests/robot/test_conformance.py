"""Conformance by behaviour: the stand-in firmware and the real firmware (its Uno image in the
simavr robot harness) run the same shared vectors (firmware/protocol/vectors.txt), single
commands and sequences over simulated time with their replies and `!` events, and answer every
command of the command table (firmware/protocol/commands.csv) with the fields the table lists.
"""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sides import (BUILD_LOGS, Emulated, StandIn, emulator_fixtures, pattern_mismatch, sequences,
                            single_vectors, strategy_hash, table_violation, unescape)
from host.robot.command_table import commands
from host.robot.protocol import Reply, crc8, encode_command, parse_line

harness_bin = emulator_fixtures.harness_bin
firmware_elf = emulator_fixtures.firmware_elf

SIDES = ["stand-in", pytest.param("firmware", marks=pytest.mark.slow)]


@pytest.fixture(scope="module", params=SIDES)
def side(request):
    if request.param == "stand-in":
        s = StandIn()
    else:
        harness = request.getfixturevalue("harness_bin")
        elf = request.getfixturevalue("firmware_elf")
        BUILD_LOGS.mkdir(parents=True, exist_ok=True)
        s = Emulated(harness, elf, BUILD_LOGS / "conformance.log")
    try:
        yield s
    finally:
        s.close()


class Session:
    """One fresh robot: lines sent, every line received checked against the command table."""

    def __init__(self, side):
        self.side = side
        self.banner = side.fresh()
        self.sent: dict[int, str] = {}
        self.pending: list[bytes] = []
        self.received: list[bytes] = []

    def send(self, data: bytes) -> None:
        for line in data.split(b"\n")[:-1]:
            words = line.rstrip(b"\r").rpartition(b"*")[0][1:].split()
            if len(words) >= 2 and words[0].isdigit():
                self.sent[int(words[0])] = words[1].decode("latin-1")
        self.side.send(data)

    def _collect(self) -> None:
        for line in self.side.take_lines():
            if not line:
                continue
            why = table_violation(line, self.sent)
            assert why is None, f"{self.side.name}: {line!r} disagrees with commands.csv: {why}"
            self.received.append(line)
            self.pending.append(line)

    def next_line(self, within_ms: float) -> bytes | None:
        waited = 0.0
        self._collect()
        while not self.pending and waited < within_ms:
            self.side.advance(10)
            waited += 10
            self._collect()
        return self.pending.pop(0) if self.pending else None

    def quiet(self, ms: float) -> list[bytes]:
        self.side.advance(ms)
        self._collect()
        out, self.pending = self.pending, []
        return out


def test_the_vectors_hold_sequences_with_events():
    seqs = sequences()
    events = {s.args[0].split()[0] + " " + s.args[0].split()[2] for steps in seqs.values() for s in steps
              if s.action == "expect" and s.args[0].startswith("!")}
    assert {"!DONE DRIVE", "!STOPPED DRIVE", "!STOPPED MOTORS", "!STOPPED CAL", "!DONE CAL",
            "!DONE TURN"} <= events
    reasons = {w for steps in seqs.values() for s in steps for w in s.args[0].split() if w.startswith("reason=")}
    assert {"reason=stop", "reason=heartbeat"} <= reasons


@pytest.mark.parametrize("name", sorted(sequences()))
def test_sequence(side, name):
    session = Session(side)
    assert session.banner.startswith(b"!BOOT fw=0.1.0 proto=1 mag=HMC5883L cal=none hash=" +
                                     strategy_hash().encode())
    for step in sequences()[name]:
        where = f"{side.name}, vectors.txt:{step.lineno}"
        if step.action == "send":
            session.send(unescape(step.args[0]) + b"\n")
        elif step.action == "expect":
            within = float(step.args[1]) if len(step.args) > 1 else 100.0
            line = session.next_line(within)
            assert line is not None, f"{where}: nothing within {within} ms, expected {step.args[0]!r}"
            why = pattern_mismatch(line, step.args[0])
            assert why is None, f"{where}: got {line!r}, expected {step.args[0]!r}: {why}"
        else:
            extra = session.quiet(float(step.args[0]))
            assert not extra, f"{where}: {extra} during {step.args[0]} ms that should be quiet"
    extra = session.quiet(50)
    assert not extra, f"{side.name}: lines no step expected: {extra}"


def _vector_ids(rows):
    return [f"line{n}" for n, *_ in rows]


TO_ROBOT = single_vectors("to_robot")


@pytest.mark.parametrize("lineno, line, meaning, reply", TO_ROBOT, ids=_vector_ids(TO_ROBOT))
def test_single_vector(side, lineno, line, meaning, reply):
    """Every command vector, on a fresh robot: the meaning, the exact reply when listed."""
    session = Session(side)
    session.send(line + b"\n")
    got = session.next_line(150)
    where = f"{side.name}, vectors.txt:{lineno}"
    if meaning[0] == "drop":
        assert got is None, f"{where}: {got!r} for a line that is not a frame"
        return
    assert got is not None, f"{where}: no reply"
    parsed = parse_line(got)
    assert isinstance(parsed, Reply), got
    if meaning[0] == "ok":
        assert parsed.ok and parsed.seq == int(meaning[1]), f"{where}: {got!r}"
    else:
        assert not parsed.ok and parsed.error_code == int(meaning[1]), f"{where}: {got!r}"
        assert parsed.seq == (None if meaning[2] == "-" else int(meaning[2])), f"{where}: {got!r}"
    if reply is not None:
        assert got == reply, f"{where}: {got!r}, expected {reply!r}"


def _valid_args(command) -> list:
    """Arguments inside the command's range that keep a motion running for a while."""
    out = []
    for a in command.args:
        v = a.hi if a.hi_inclusive else a.lo
        out.append(int(v) if a.integer else v)
    return out


@pytest.mark.parametrize("name", list(commands()))
def test_every_command_of_the_table_is_answered(side, name):
    """A command added to commands.csv but handled on one side only fails here (the firmware's
    build also refuses it, by a static_assert in Robot::dispatch)."""
    command = commands()[name]
    session = Session(side)
    session.send(encode_command(1, "HB", 5000))
    assert session.next_line(100) is not None
    session.send(encode_command(2, name, *_valid_args(command)))
    reply = session.next_line(200)
    assert reply is not None, f"{side.name}: no reply to {name}"
    parsed = parse_line(reply)
    assert parsed.ok, f"{side.name}: {name} {_valid_args(command)} refused: {reply!r}"
    if command.motion:
        session.send(encode_command(3, "STOP"))
        lines = [session.next_line(200), session.next_line(200)]
        assert lines[0] and parse_line(lines[0]).ok, lines
        event = parse_line(lines[1]) if lines[1] else None
        assert event is not None and event.name == "STOPPED" and event.seq == 2 and event.command == name, lines


# ---------------------------------------------------------------- any command line, both sides

_DIGITS = st.text("0123456789", min_size=1, max_size=7)
_NUMBERISH = st.one_of(
    st.integers(-100000, 100000).map(str),
    st.builds(lambda z, n: "0" * z + str(n), st.integers(1, 4), st.integers(0, 70000)),  # leading zeros
    st.builds(lambda a, b: f"{a}.{b}", st.integers(-1000, 1000), _DIGITS),
    st.text("0123456789.-+eEx", min_size=1, max_size=11),
)


@st.composite
def command_lines(draw) -> bytes:
    """A checksummed frame: a sequence number (leading zeros, too long, too big), a command of the
    table (or a near miss), and arguments the table's checks must sort out."""
    seq = draw(st.one_of(st.integers(0, 65535).map(str), _DIGITS, st.just("-1"),
                         st.builds(lambda z, n: "0" * z + str(n), st.integers(1, 3), st.integers(0, 999))))
    name = draw(st.one_of(st.sampled_from(list(commands())), st.sampled_from(["ping", "FLY", "DRIVEX", "HB1"])))
    args = draw(st.lists(_NUMBERISH, max_size=4))
    gaps = draw(st.lists(st.sampled_from([" ", "  "]), min_size=len(args) + 1, max_size=len(args) + 1))
    body = ">" + seq + gaps[0] + name + "".join(g + a for g, a in zip(gaps[1:], args))
    return body.encode() + b"*%02X" % crc8(body.encode())


@pytest.fixture(scope="module")
def both(harness_bin, firmware_elf):
    BUILD_LOGS.mkdir(parents=True, exist_ok=True)
    sides = [StandIn(), Emulated(harness_bin, firmware_elf, BUILD_LOGS / "conformance-any-line.log")]
    sessions = [Session(s) for s in sides]
    try:
        yield sessions
    finally:
        for s in sides:
            s.close()


@pytest.mark.slow
@settings(max_examples=150, deadline=None, derandomize=True)
@given(line=command_lines())
def test_both_sides_answer_any_command_line_alike(both, line):
    """Stand-in and firmware give the same reply to the same frame, byte for byte when it is an
    error or a command without values; a motion accepted is stopped at once on both."""
    replies = []
    for session in both:
        session.send(line + b"\n")
        replies.append(session.next_line(150))
    assert None not in replies, (line, replies)
    stand_in, firmware = (parse_line(r) for r in replies)
    assert (stand_in.ok, stand_in.seq, stand_in.error_code) == (firmware.ok, firmware.seq, firmware.error_code), \
        (line, replies)
    words = line.rpartition(b"*")[0].split()
    command = commands().get(words[1].decode()) if len(words) > 1 else None
    if not firmware.ok or (command is not None and not command.reply):
        assert replies[0] == replies[1], line
    elif command.name == "HB":
        assert replies[0] == replies[1], line
    if firmware.ok and command is not None and command.motion:
        for session in both:
            session.send(encode_command(1, "STOP"))
            session.quiet(50)
