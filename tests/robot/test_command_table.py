"""The command table (firmware/protocol/commands.csv, params_keys.csv) and board.h as the host
reads them: what they say, and clear errors for tables and headers that say it wrong."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.robot import board
from host.robot.body import MAX_DRIVE_CM
from host.robot.command_table import COMMAND_TABLE, TableError, commands, params_keys, read_table
from host.robot.controller import FIRMWARE_PARAM_KEYS
from host.robot.protocol import MAX_COMMAND_BYTES, MOTION_COMMANDS
from host.robot.virtual_firmware import VirtualFirmware
from harvester_common.params import NAMES

HEADER = "name,args,motion,compass,reply,done_fields,stop_reasons,stopped_fields\n"


def test_the_table_holds_the_protocols_commands_and_ranges():
    table = commands()
    assert list(table)[:3] == ["PING", "INFO", "STATUS"] and len(table) == 14
    assert MOTION_COMMANDS == {"ALIGN", "TURN", "DRIVE", "MOTORS", "CAL"}
    align, turn = table["ALIGN"].args[0], table["TURN"].args[0]
    assert (align.lo, align.hi, align.hi_inclusive) == (0, 360, False)  # 0 <= DEG < 360
    assert (turn.lo, turn.hi, turn.hi_inclusive) == (-360, 360, True)
    assert align.parse("359.9") == (359.9, None) and align.parse("360") == (None, "OUT_OF_RANGE")
    assert turn.parse("360") == (360.0, None)
    assert table["MOTORS"].parse_args(["1.5", "0", "100"]) == (None, "BAD_ARGUMENT")
    assert table["HB"].parse_args(["50"]) == ([50.0], None) and table["HB"].parse_args([]) == (None, "BAD_ARGUMENT")
    assert {n for n, c in table.items() if c.compass} == {"HEADING", "MAG", "ALIGN", "TURN", "CAL"}


def test_board_limits_come_from_board_h():
    facts = board.facts()
    assert commands()["DRIVE"].args[0].hi == facts["DRIVE_MAX_CM"] == MAX_DRIVE_CM
    assert commands()["MOTORS"].args[0].lo == -facts["MOTOR_PWM_MAX"]
    assert MAX_COMMAND_BYTES == facts["FRAME_MAX_LEN"] and facts["FIRMWARE_VERSION"] == "0.1.0"
    assert facts["ROBOT_SPEED_CM_PER_S"] == pytest.approx(16.3)
    with pytest.raises(KeyError, match="NO_SUCH_MACRO"):
        board.value("NO_SUCH_MACRO")


def test_params_keys_name_every_parameter_of_the_registry():
    assert set(params_keys().values()) == set(NAMES) and len(params_keys()) == len(NAMES)
    assert FIRMWARE_PARAM_KEYS == params_keys()
    fields = [f.key for f in commands()["PARAMS"].reply]
    assert fields[:len(NAMES)] == list(params_keys())


def test_every_command_has_a_handler_in_the_stand_in():
    assert [n for n in commands() if not callable(getattr(VirtualFirmware, "_cmd_" + n, None))] == []


@pytest.mark.parametrize("row, message", [
    ("ping,,no,no,,,,", "upper-case word"),
    ("PING,,maybe,no,,,,", "motion is 'yes' or 'no'"),
    ("GO,\"MS integer [1,NO_SUCH]\",yes,no,,ms=INT,stop,ms=INT", "NO_SUCH is not a numeric #define"),
    ("GO,\"MS integer 1..5\",yes,no,,ms=INT,stop,ms=INT", "is not 'NAME integer|decimal"),
    ("GO,\"MS integer [5,1]\",yes,no,,ms=INT,stop,ms=INT", "empty range"),
    ("GO,,yes,no,,ms=INT,,ms=INT", "only a motion, lists the reasons"),
    ("GO,,no,no,x=FLOAT,,,", "is not KEY=TYPE"),
    ("GO,,no,no", "expected 8 columns"),
])
def test_a_bad_row_is_a_clear_error(tmp_path: Path, row: str, message: str):
    path = tmp_path / "commands.csv"
    path.write_text(HEADER + row + "\n")
    with pytest.raises(TableError, match=message):
        read_table(path)


@settings(max_examples=200, derandomize=True)
@given(st.lists(st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=30), min_size=1,
                max_size=9))
def test_any_row_is_read_or_refused_clearly(tmp_path_factory, cells):
    path = tmp_path_factory.mktemp("table") / "commands.csv"
    path.write_text(HEADER + ",".join('"' + c.replace('"', '""') + '"' for c in cells) + "\n", encoding="utf-8")
    try:
        table = read_table(path)
    except TableError as exc:
        assert "commands.csv:2" in str(exc)
    else:
        assert len(table) == 1


@settings(max_examples=200, derandomize=True)
@given(st.one_of(st.integers(-2**40, 2**40), st.floats(allow_nan=False, allow_infinity=False, width=32)),
       st.sampled_from(["", "U", "UL", "f"]), st.text(max_size=40))
def test_board_defines_read_back_as_written(value, suffix, noise):
    if isinstance(value, float):
        text = repr(value) if "e" not in repr(value) else f"{value:.6f}"
        suffix = "f" if suffix else ""
    else:
        text, suffix = str(value), ("" if suffix == "f" or value < 0 else suffix)
    facts = board.parse_header(f"{noise.replace(chr(10), ' ')}\n#define SOME_FACT {text}{suffix} /* why */\n")
    got = facts["SOME_FACT"]
    assert got == value if isinstance(value, int) else math.isclose(got, float(text), rel_tol=0, abs_tol=1e-6)


def test_the_committed_table_is_the_one_read():
    assert COMMAND_TABLE.name == "commands.csv" and COMMAND_TABLE.is_file()
