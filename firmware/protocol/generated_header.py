"""Writes a generated header atomically, or with --check says whether the committed one is current.

Shared by gen_error_codes.py and gen_commands.py (both run as scripts from this folder)."""
from __future__ import annotations

import sys
from pathlib import Path


def write_or_check(path: Path, text: str, argv: list[str], script: str) -> int:
    """0 when path holds text (--check) or was written with it; 1 when --check finds it stale."""
    if "--check" in argv:
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            print(f"{path} is out of date: run {Path(script).name}", file=sys.stderr)
            return 1
        return 0
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return 0
