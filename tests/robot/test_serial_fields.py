"""What the firmware replies is checked as the protocol table says (firmware/protocol/commands.csv)
before the app uses it: a NUL or any other control byte is never in a frame, and a value that
is not of its field's form (heading=nan, an exponent, a missing key) is refused, not passed on."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.robot.command_table import commands
from host.robot.link import Link, LinkTimeout
from host.robot.protocol import FrameError, parse_line, seal
from host.robot.virtual_firmware import Body, PtyPort, VirtualFirmware


@pytest.mark.parametrize("body", [b"<3 OK 12.5\x00", b"<3 OK \x0012.5", b"!BOOT fw=x\x00y", b"<3 OK 1\x1b[2J",
                                  b"<3 OK 1\x7f", b"<3 OK 1\xc3\xa9"])
def test_a_control_or_8_bit_byte_in_a_sealed_frame_is_refused(body):
    with pytest.raises(FrameError, match="control or non-ASCII"):
        parse_line(seal(body))


@pytest.mark.parametrize("words, ok", [
    (["123.4"], True), (["0.0"], True), (["359.9"], True),
    (["nan"], False), (["inf"], False), (["360.0"], False), (["-1.0"], False), (["1e2"], False), ([], False),
])
def test_heading_values_follow_the_table(words, ok):
    assert (commands()["HEADING"].reply_problem(words) is None) is ok


def test_keyed_fields_follow_the_table():
    status = commands()["STATUS"]
    good = ["state=idle", "uptime=10", "err=0", "hb=300", "left=0", "right=-12"]
    assert status.reply_problem(good) is None
    assert status.reply_problem(good + ["newer=field"]) is None  # a newer firmware's extra key
    assert "missing" in status.reply_problem(good[:-1])
    assert "is not of the form INT" in status.reply_problem(good[:-1] + ["right=nan"])
    drive = commands()["DRIVE"]
    assert drive.event_problem("DONE", ["cm=10.0", "ms=500"]) is None  # heading? is optional
    assert drive.event_problem("DONE", ["cm=nan", "ms=500"]) is not None
    assert drive.event_problem("STOPPED", ["cm=1.0", "range=12", "ms=5"]) is None


@settings(max_examples=500, deadline=None)
@given(st.text(alphabet="0123456789.-+eEnaif", min_size=1, max_size=8))
def test_a_heading_the_table_allows_is_a_finite_compass_angle(text):
    if commands()["HEADING"].reply_problem([text]) is None:
        v = float(text)
        assert math.isfinite(v) and 0.0 <= v < 360.0


def test_the_link_never_hands_the_app_a_nan_heading():
    firmware = VirtualFirmware(Body())
    port = PtyPort(firmware, time_scale=10.0).start()
    link = Link(str(port.path), reply_timeout=0.3, banner_timeout=2.0, reconnect_timeout=2.0, retries=1)
    try:
        link.open()
        firmware.body.heading = 90.0
        assert link.heading() == 90.0
        firmware.body.heading = float("nan")  # the stand-in then replies "<SEQ OK nan"
        with pytest.raises(LinkTimeout, match="outside the protocol table"):
            link.heading()
        assert link.stats["bad_frames"] >= 2  # each attempt's reply was refused
    finally:
        link.close()
        port.close()
