"""Generates firmware/include/commands.h from firmware/protocol/commands.csv and params_keys.csv,
and firmware/include/units.h from harvester_common/units.py.

The CSVs are the one table of the protocol's commands (names, arguments and their ranges, which
are motions, which need the compass, the PARAMS reply's keys): the firmware compiles the generated
dispatch tables, the host reads the CSVs, both through the table's one reader
(harvester_common/firmware/commands.py), so both sides parse them the same way. The CPFA values'
macro names are the parameter registry's (Parameter.c_macro). units.h carries the one world
constant the firmware needs, the iAnt's speed, from the Python side's units, so C and Python read
one value. tests/firmware checks that the committed headers are up to date.
Usage: python firmware/protocol/gen_commands.py [--check]
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # the checkout, for harvester_common

from generated_header import write_or_check  # noqa: E402  (this folder: the script's own)
from harvester_common.firmware import firmware_path  # noqa: E402
from harvester_common.firmware.commands import (COMMAND_TABLE, PARAMS_KEYS_TABLE, TableError,  # noqa: E402
                                                read_params_keys, read_table)
from harvester_common.params import BY_NAME  # noqa: E402
from harvester_common.units import C_DEFINES  # noqa: E402

HEADER_PATH = firmware_path("include", "commands.h")
UNITS_HEADER_PATH = firmware_path("include", "units.h")


def _bound_expr(text: str) -> str:
    """A bound as written in the CSV, as a C float expression (macros stay macros)."""
    text = text.strip()
    neg = text.startswith("-")
    body = text[1:] if neg else text
    expr = f"(float)({body})" if body[0].isalpha() else (body if "." in body else body + ".0") + "f"
    return f"-{expr}" if neg else expr


def render_header(csv_path: Path = COMMAND_TABLE, keys_path: Path = PARAMS_KEYS_TABLE) -> str:
    keys = read_params_keys(keys_path)
    table = read_table(csv_path, keys)  # validates every row (and every bound against board.h)
    names = list(table)
    lines = [
        "/* commands.h: the protocol's commands, the firmware's dispatch tables. GENERATED from",
        " * firmware/protocol/commands.csv and params_keys.csv by firmware/protocol/gen_commands.py;",
        " * do not edit. Included once, by lib/robot/robot.cpp. */",
        "#ifndef HARVESTER_COMMANDS_H",
        "#define HARVESTER_COMMANDS_H",
        "",
        "#include <stdint.h>",
        "",
        '#include "board.h"',
        '#include "cpfa_params.h"',
        '#include "progmem.h"',
        "",
        "/* In the table's order. */",
        "enum Command : uint8_t {",
        "  " + ", ".join(f"CMD_{n}" for n in names) + ", CMD_COUNT",
        "};",
        "",
        "/* Names in Command order, NUL-separated, in flash. */",
        "static const char COMMAND_NAMES[] PROGMEM =",
        '    "' + "".join(f"{n}\\0" for n in names) + '";',
        "",
        "#define COMMAND_MOTION 0x01  /* replies OK, then ends with !DONE or !STOPPED */",
        "#define COMMAND_COMPASS 0x02 /* ERR_NO_COMPASS without a magnetometer */",
        "",
        "struct CommandSpec {",
        "  uint8_t flags;",
        "  uint8_t argc;      /* arguments it takes */",
        "  uint8_t first_arg; /* its first argument in COMMAND_ARGS */",
        "};",
        "",
        "static const CommandSpec COMMAND_SPECS[CMD_COUNT] PROGMEM = {",
    ]
    first = 0
    for n in names:
        c = table[n]
        flags = " | ".join([f for f, on in (("COMMAND_MOTION", c.motion), ("COMMAND_COMPASS", c.compass)) if on]) or "0"
        lines.append(f"  {{{flags}, {len(c.args)}, {first}}}, /* {n} */")
        first += len(c.args)
    lines += [
        "};",
        "",
        "/* An argument's range is [lo, hi], or [lo, hi) when hi_inclusive is 0: the table's convention. */",
        "struct ArgSpec {",
        "  uint8_t integer; /* 1: an integer, 0: a decimal */",
        "  uint8_t hi_inclusive;",
        "  float lo, hi;",
        "};",
        "",
        f"static const ArgSpec COMMAND_ARGS[{max(first, 1)}] PROGMEM = {{",
    ]
    for n in names:
        for a in table[n].args:
            lo, hi = a.written
            kind, closing = ("integer" if a.integer else "decimal"), ("]" if a.hi_inclusive else ")")
            lines.append(f"  {{{int(a.integer)}, {int(a.hi_inclusive)}, {_bound_expr(lo)}, {_bound_expr(hi)}}},"
                         f" /* {n} {a.name}: {kind} [{lo},{hi}{closing} */")
    lines += [
        "};",
        "",
        "/* PARAMS: the reply's keys, NUL-separated, and the values compiled in, in the same order. */",
        f"#define PARAMS_KEY_COUNT {len(keys)}",
        "static const char PARAMS_KEYS[] PROGMEM = " + '"' + "".join(f"{k}\\0" for k in keys) + '";',
        "static const float PARAMS_VALUES[PARAMS_KEY_COUNT] PROGMEM = {",
    ]
    lines += [f"  {BY_NAME[name].c_macro}, /* {key} */" for key, name in keys.items()]
    lines += ["};", "", "#endif /* HARVESTER_COMMANDS_H */", ""]
    return "\n".join(lines)


def _c_float(value: float) -> str:
    text = repr(float(value))
    return (text if "." in text or "e" in text else text + ".0") + "f"


def render_units_header() -> str:
    lines = [
        "/* units.h: the world constants the firmware shares with the Python side. GENERATED from",
        " * harvester_common/units.py by firmware/protocol/gen_commands.py; do not edit. Included by",
        " * board.h. */",
        "#ifndef HARVESTER_UNITS_H",
        "#define HARVESTER_UNITS_H",
        "",
    ]
    lines += [f"#define {name} {_c_float(value)} /* {why} */" for name, (value, why) in C_DEFINES.items()]
    lines += ["", "#endif /* HARVESTER_UNITS_H */", ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    try:
        text = render_header()
    except (TableError, OSError, KeyError) as exc:
        print(f"gen_commands: {exc}", file=sys.stderr)
        return 1
    return (write_or_check(HEADER_PATH, text, argv, __file__)
            | write_or_check(UNITS_HEADER_PATH, render_units_header(), argv, __file__))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
