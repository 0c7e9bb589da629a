"""`harvester --help` and every `harvester SUB --help` build the parser without the heavy modules.

Each help runs in a fresh interpreter, which then reports what it imported: none of the numeric,
imaging, plotting, web and serial libraries the commands use when they run (they cost seconds
of CPU to import, the parser milliseconds). bench/cli_startup.py measures the time itself.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from sim.cli import build_parser

HEAVY = ("numba", "scipy", "cv2", "matplotlib", "uvicorn", "httpx", "fastapi", "zxingcpp", "serial", "foxglove",
         "mcap")

PROBE = """
import json, sys
from sim.cli import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
sys.stdout.flush()
print(json.dumps({{"code": code, "loaded": sorted(m for m in {heavy!r} if m in sys.modules)}}), file=sys.stderr)
"""


def command_paths(parser: argparse.ArgumentParser, path=()):
    """The words of every command and subcommand, the top level first (as () )."""
    yield path
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from command_paths(sub, (*path, name))


COMMANDS = list(command_paths(build_parser()))


def test_the_table_holds_the_nested_commands_too():
    assert {(), ("evolve",), ("sweep",), ("nest", "serve"), ("robot",), ("tags", "read"), ("trial", "report"),
            ("calibration", "extract"), ("experiment", "scalability"), ("errormodel", "fit")} <= set(COMMANDS)


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "harvester")
def test_help_imports_none_of_the_heavy_modules(repo_root, path):
    argv = [*path, "--help"]
    p = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY)], cwd=repo_root,
                       capture_output=True, text=True, timeout=120)
    report = json.loads(p.stderr.strip().splitlines()[-1])
    assert report["code"] == 0, p.stderr[-800:]
    assert p.stdout.startswith("usage: harvester " + " ".join(path)), p.stdout[:200]
    assert report["loaded"] == [], f"harvester {' '.join(argv)} imported {', '.join(report['loaded'])}"
