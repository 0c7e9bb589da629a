"""Generates firmware/include/error_codes.h from firmware/protocol/error_codes.csv.

The CSV is the one table of protocol error codes: the firmware compiles the generated header,
the host reads the CSV. tests/firmware checks that the committed header is up to date.
Usage: python firmware/protocol/gen_error_codes.py [--check]
"""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

from generated_header import write_or_check  # this folder: the script's own

HERE = Path(__file__).resolve().parent
CSV_PATH = HERE / "error_codes.csv"
HEADER_PATH = HERE.parent / "include" / "error_codes.h"


def read_table(path: Path = CSV_PATH) -> list[dict]:
    with path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    seen_codes, seen_names = set(), set()
    for row in rows:
        code, name = int(row["code"]), row["name"]
        if not 1 <= code <= 255 or not re.fullmatch(r"[A-Z][A-Z0-9_]*", name):
            raise ValueError(f"bad error-code row {row!r}")
        if code in seen_codes or name in seen_names:
            raise ValueError(f"duplicate error code or name in row {row!r}")
        seen_codes.add(code)
        seen_names.add(name)
    return rows


def render_header(rows: list[dict]) -> str:
    lines = [
        "/* error_codes.h: the protocol's error codes. GENERATED from",
        " * firmware/protocol/error_codes.csv by firmware/protocol/gen_error_codes.py; do not edit. */",
        "#ifndef HARVESTER_ERROR_CODES_H",
        "#define HARVESTER_ERROR_CODES_H",
        "",
    ]
    for row in rows:
        lines.append(f"#define ERR_{row['name']} {int(row['code'])} /* {row['meaning']} */")
    lines += [
        "",
        "/* X-macro over the table: ERROR_CODE(code, NAME). */",
        "#define HARVESTER_ERROR_CODES(ERROR_CODE) \\",
    ]
    lines += [f"  ERROR_CODE({int(row['code'])}, {row['name']}) \\" for row in rows]
    lines += ["", "#endif /* HARVESTER_ERROR_CODES_H */", ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    text = render_header(read_table())
    return write_or_check(HEADER_PATH, text, argv, __file__)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
