#!/usr/bin/env python3
"""Copies an experiment's report folder into results/ without its units/ (the checkpoints of
every evolution): report.md, the figures, experiment.json and the three record files, these
gzip-compressed (`harvester plot` and the reports read .jsonl.gz as well).

    .venv/bin/python tools/pack_results.py RUN_DIR results/NAME
"""

from __future__ import annotations

import gzip
import shutil
import sys
from pathlib import Path


def pack(src: Path, dest: Path) -> list[Path]:
    if not (src / "experiment.json").is_file() or not (src / "report.md").is_file():
        raise ValueError(f"{src} is not a finished experiment's folder (no report.md)")
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "records").mkdir(exist_ok=True)
    written = []
    for path in [src / "report.md", src / "experiment.json", *sorted(src.glob("*.png"))]:
        shutil.copyfile(path, dest / path.name)
        written.append(dest / path.name)
    for name in ("evaluations", "generations", "strategies"):
        out = dest / "records" / f"{name}.jsonl.gz"
        data = (src / "records" / f"{name}.jsonl").read_bytes()
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_bytes(gzip.compress(data, compresslevel=9, mtime=0))  # mtime 0: the same bytes every time
        tmp.replace(out)
        written.append(out)
    return written


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    try:
        written = pack(Path(argv[0]), Path(argv[1]))
    except (ValueError, OSError) as exc:
        print(f"pack_results: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"{path} ({path.stat().st_size:,} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
