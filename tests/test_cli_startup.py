"""`harvester --help` and every `harvester SUB --help` build the parser without the heavy modules.

Each help runs in a fork of one fresh interpreter that has built the parser (PROBE below), which
then reports what it imported: none of the numeric, imaging, plotting, web and serial libraries
the commands use when they run (they cost seconds of CPU to import, the parser milliseconds). bench/cli_startup.py measures the time itself.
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

# One fresh interpreter builds the parser (every `harvester … --help` imports the same command
# modules first) and then forks once per command: each child starts with what a fresh
# `harvester … --help` would have loaded by then, runs the help, and reports what it loaded. The
# same check as an interpreter per command, without some 50 interpreters importing numpy.
PROBE = """
import io, json, os, sys
from sim.cli import build_parser, main

def loaded():
    return sorted(m for m in {heavy!r} if m in sys.modules)

build_parser()
reports = {{"(parser)": {{"code": 0, "loaded": loaded(), "stdout": "", "stderr": ""}}}}
for argv in {argvs!r}:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        sys.stdout, sys.stderr = io.StringIO(), io.StringIO()
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        except BaseException as exc:  # reported, as a fresh interpreter's traceback would be
            code = repr(exc)
        with os.fdopen(w, "w") as f:
            json.dump({{"code": code, "loaded": loaded(), "stdout": sys.stdout.getvalue()[:300],
                       "stderr": sys.stderr.getvalue()[-800:]}}, f)
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        text = f.read()
    os.waitpid(pid, 0)
    reports[" ".join(argv)] = json.loads(text)
print(json.dumps(reports))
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


@pytest.fixture(scope="module")
def help_reports(repo_root) -> dict:
    argvs = [[*path, "--help"] for path in COMMANDS]
    p = subprocess.run([sys.executable, "-c", PROBE.format(argvs=argvs, heavy=HEAVY)], cwd=repo_root,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    reports = json.loads(p.stdout)
    assert reports["(parser)"]["loaded"] == [], f"building the parser imported {reports['(parser)']['loaded']}"
    return reports


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "harvester")
def test_help_imports_none_of_the_heavy_modules(help_reports, path):
    argv = [*path, "--help"]
    report = help_reports[" ".join(argv)]
    assert report["code"] == 0, report["stderr"]
    assert report["stdout"].startswith("usage: harvester " + " ".join(path)), report["stdout"][:200]
    assert report["loaded"] == [], f"harvester {' '.join(argv)} imported {', '.join(report['loaded'])}"
