"""The protocol's error codes, firmware/protocol/error_codes.csv: the one reader, for the header's
generator (firmware/protocol/gen_error_codes.py) and the host (host.robot.protocol)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

from . import firmware_path

ERROR_TABLE = firmware_path("protocol", "error_codes.csv")


def read_error_codes(path: Path = ERROR_TABLE) -> list[dict]:
    """The table's rows (code, name, meaning) in order; ValueError names a bad or repeated row."""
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
