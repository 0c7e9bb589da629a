"""What `harvester --help` and a few `harvester SUB --help` cost to start: the CPU time (user +
system, of the child process) of each, median of --runs runs, with the load average.

    .venv/bin/python bench/cli_startup.py                   # this tree
    .venv/bin/python bench/cli_startup.py --against REF     # and git REF's tree (or a folder), alternating

Each run is a fresh `python -m sim.cli ... --help` in the tree's folder, so that tree's code is
the one imported. With --against the two trees take turns, run by run, so a change in the
machine's load hits both.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ([], ["evolve"], ["sweep"], ["experiment", "scalability"], ["nest", "serve"], ["robot"],
            ["calibration", "extract"])


def cpu_seconds(tree: Path, words: list[str]) -> float:
    """The CPU time of one `harvester WORDS --help` run in the tree."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "sim.cli", *words, "--help"], cwd=tree, check=True,
                   stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def tree_of(ref: str, tmp: str) -> Path:
    """A folder holding REF's code: REF itself when it is a folder, else git REF's files."""
    if Path(ref).is_dir():
        return Path(ref).resolve()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
    return Path(tmp)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REF", help="also time git REF's tree (a commit, or a folder)")
    ap.add_argument("--runs", type=int, default=5, help="runs per command and tree (default 5)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": ROOT}
        if args.against:
            trees[args.against] = tree_of(args.against, tmp)
        for tree in trees.values():  # once each, unmeasured: the files are in the page cache
            cpu_seconds(tree, [])
        load_before, t0 = load(), time.monotonic()
        times = {(name, tuple(words)): [] for name in trees for words in COMMANDS}
        for _ in range(args.runs):
            for words in COMMANDS:
                for name, tree in trees.items():
                    times[name, tuple(words)].append(cpu_seconds(tree, words))
        seconds = time.monotonic() - t0
    print(f"CPU time (user + system) of `harvester … --help`, median of {args.runs} runs; "
          f"{os.cpu_count()} cores, load average {load_before} before, {load()} after ({seconds:.0f} s)")
    print(f"{'command':40s}" + "".join(f"{name:>14s}" for name in trees))
    for words in COMMANDS:
        label = "harvester " + " ".join([*words, "--help"])
        print(f"{label:40s}" + "".join(f"{statistics.median(times[name, tuple(words)]):>12.3f} s"
                                       for name in trees))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
