"""Generates firmware/include/commands.h from firmware/protocol/commands.csv and params_keys.csv.

The CSVs are the one table of the protocol's commands (names, arguments and their ranges, which
are motions, which need the compass, the PARAMS reply's keys): the firmware compiles the generated
dispatch tables, the host reads the CSVs (host/robot/command_table.py, which this script uses to
read them, so both sides parse them the same way). tests/firmware checks that the committed header
is up to date.
Usage: python firmware/protocol/gen_commands.py [--check]
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
HEADER_PATH = ROOT / "firmware" / "include" / "commands.h"
sys.path.insert(0, str(ROOT))

from generated_header import write_or_check  # noqa: E402  (this folder: the script's own)
from host.robot.command_table import TableError, read_params_keys, read_table  # noqa: E402

def _bound_expr(text: str) -> str:
    """A bound as written in the CSV, as a C float expression (macros stay macros)."""
    text = text.strip()
    neg = text.startswith("-")
    body = text[1:] if neg else text
    expr = f"(float)({body})" if body[0].isalpha() else (body if "." in body else body + ".0") + "f"
    return f"-{expr}" if neg else expr


def render_header(csv_path: Path = HERE / "commands.csv", keys_path: Path = HERE / "params_keys.csv") -> str:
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
    lines += [f"  CPFA_{name.upper()}, /* {key} */" for key, name in keys.items()]
    lines += ["};", "", "#endif /* HARVESTER_COMMANDS_H */", ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    try:
        text = render_header()
    except (TableError, OSError) as exc:
        print(f"gen_commands: {exc}", file=sys.stderr)
        return 1
    return write_or_check(HEADER_PATH, text, argv, __file__)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
