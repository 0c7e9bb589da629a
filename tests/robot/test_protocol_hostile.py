"""The host's frame parser under any bytes the serial line can bring (noise, a reset's
bootloader output, a flood, a hostile device): a frame, an ignored line, or a FrameError."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.robot.protocol import MAX_LINE_BYTES, Event, FrameError, Reply, parse_line, seal


def _use(item):
    """Everything the link reads from a parsed line must be readable too."""
    if isinstance(item, Reply):
        item.values, item.fields, item.error_code, item.error_name
    elif isinstance(item, Event):
        item.seq, item.command, item.fields


def _parse(line):
    try:
        item = parse_line(line)
    except FrameError:
        return "refused"
    assert item is None or isinstance(item, (Reply, Event))
    _use(item)
    return item


def test_huge_numbers_in_a_valid_frame_are_refused_not_a_crash():
    # int() of more than 4,300 digits raises ValueError, which the link does not catch
    assert _parse(seal(b"<" + b"1" * 5000 + b" OK")) == "refused"
    assert _parse(seal(b"<1 ERR " + b"9" * 5000 + b" X")) == "refused"
    _parse(seal(b"!DONE " + b"7" * 5000 + b" DRIVE"))
    assert _parse(seal(b"!NOISE " + b"x" * MAX_LINE_BYTES)) == "refused"


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=200))
def test_any_bytes_parse_or_are_refused(data):
    _parse(data)


_words = st.lists(st.one_of(st.from_regex(r"\A[0-9]{1,8}\Z"), st.sampled_from(["OK", "ERR", "-", "DONE", '"a', 'b"']),
                            st.from_regex(r'\A[a-z]{1,4}="?[ -~]{0,6}"?\Z'), st.text(alphabet="0123456789", max_size=6000)),
                  max_size=8)


@settings(max_examples=1000, deadline=None)
@given(st.sampled_from([b"<", b"!"]), _words)
@pytest.mark.slow
def test_any_correctly_sealed_frame_parses_or_is_refused(lead, words):
    line = seal(lead + " ".join(words).encode("ascii", "replace"))
    _parse(line)
    _parse(line.rstrip(b"\n") + b"\r\n")
