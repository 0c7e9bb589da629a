"""Where the Uno image's flash and RAM go: builds `pio run -e uno` (offline route) and prints
the sections against the budgets and the largest symbols, so a change that eats the budget
shows who ate it.  Usage: .venv/bin/python bench/firmware_size.py [--top N]"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ELF = ROOT / ".pio" / "build" / "uno" / "firmware.elf"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=15, help="largest symbols to list")
    args = ap.parse_args(argv)
    build = subprocess.run([str(ROOT / "tools" / "platformio" / "pio"), "run", "-e", "uno"],
                           cwd=ROOT, capture_output=True, text=True)
    if build.returncode != 0:
        print(build.stdout[-3000:], build.stderr[-3000:], file=sys.stderr)
        return 1
    budget = re.search(r"^Budget: .*$", build.stdout, re.M)
    print(budget[0] if budget else "(no budget line)")
    sizes = subprocess.run(["avr-size", "-A", "-d", str(ELF)], capture_output=True, text=True,
                           check=True).stdout
    for name, size in re.findall(r"^(\.(?:text|data|bss|noinit))\s+(\d+)", sizes, re.M):
        print(f"  {name:8s} {int(size):6d} B")
    nm = subprocess.run(["avr-nm", "--size-sort", "-C", "-r", "--radix=d", str(ELF)],
                        capture_output=True, text=True, check=True).stdout.splitlines()
    print(f"largest {args.top} symbols (T/t flash, B/b/D/d RAM):")
    for line in nm[:args.top]:
        size, kind, name = line.split(" ", 2)
        print(f"  {int(size):6d} {kind} {name[:90]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
