"""Generates firmware/include/error_codes.h from firmware/protocol/error_codes.csv.

The CSV is the one table of protocol error codes: the firmware compiles the generated header,
the host reads the CSV, both through its one reader (harvester_common/firmware/error_codes.py).
tests/firmware checks that the committed header is up to date.
Usage: python firmware/protocol/gen_error_codes.py [--check]
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # the checkout, for harvester_common

from generated_header import write_or_check  # noqa: E402  (this folder: the script's own)
from harvester_common.firmware import firmware_path  # noqa: E402
from harvester_common.firmware.error_codes import read_error_codes  # noqa: E402

HEADER_PATH = firmware_path("include", "error_codes.h")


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
    text = render_header(read_error_codes())
    return write_or_check(HEADER_PATH, text, argv, __file__)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
