"""The board facts of firmware/include/board.h, read from the header itself.

board.h is the one place the firmware's pins, timings and command limits are written; the host
(the stand-in firmware, the controller, the command table's bounds) reads the numbers from it
instead of retyping them. A fact the Python side owns (the iAnt's speed, harvester_common.units)
reaches board.h through a generated header it includes (units.h): its facts are board.h's too.
"""

from __future__ import annotations

import re
from functools import lru_cache

from . import firmware_path

BOARD_HEADER = firmware_path("include", "board.h")

# `#define NAME VALUE [/* comment */]` with VALUE an integer (hex or decimal, with the U/L
# suffixes C allows), a float (optional f) or a string literal. Other defines are not facts
# the host needs (none exist today) and are skipped.
_DEFINE = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\s+(\S+)")
_INTEGER = re.compile(r"^(0[xX][0-9A-Fa-f]+|-?[0-9]+)[uUlL]*$")
_FLOAT = re.compile(r"^-?[0-9]+\.[0-9]*([eE][-+]?[0-9]+)?[fF]?$")
_INCLUDE = re.compile(r'^#include\s+"([A-Za-z0-9_]+\.h)"')


def parse_header(text: str) -> dict[str, int | float | str]:
    """NAME → value for every numeric or string `#define` of a header's text."""
    facts: dict[str, int | float | str] = {}
    for line in text.splitlines():
        m = _DEFINE.match(line)
        if not m:
            continue
        name, value = m.groups()
        if _INTEGER.fullmatch(value):
            facts[name] = int(value.rstrip("uUlL"), 0)
        elif _FLOAT.fullmatch(value):
            facts[name] = float(value.rstrip("fF"))
        elif value.startswith('"'):
            facts[name] = line.split('"', 2)[1]
    return facts


@lru_cache(maxsize=1)
def facts() -> dict[str, int | float | str]:
    """board.h's facts, with those of the headers beside it that it includes (units.h)."""
    text = BOARD_HEADER.read_text(encoding="utf-8")
    found: dict[str, int | float | str] = {}
    for line in text.splitlines():
        m = _INCLUDE.match(line)
        if m and (BOARD_HEADER.parent / m[1]).is_file():
            found.update(parse_header((BOARD_HEADER.parent / m[1]).read_text(encoding="utf-8")))
    found.update(parse_header(text))
    return found


def value(name: str) -> int | float:
    """A numeric fact of board.h; KeyError names the missing one."""
    v = facts().get(name)
    if not isinstance(v, (int, float)):
        raise KeyError(f"{name} is not a numeric #define of {BOARD_HEADER}")
    return v
