"""`harvester ARGS` run in the test's own process: the same `sim.cli.main` as `python -m sim.cli`
runs (its exit status is main's return), with what it prints captured and sys.argv and CI=true as
the tests' subprocesses had them, but without a new interpreter importing numpy, numba, scipy and
matplotlib again for each command (0.5 to 2 s of CPU a command). For commands whose effect is
their output, files and exit status; a test of a process (killed, piped, its imports) starts one.
tests/cli runs its table this way too."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout


def run_here(main, argv: list[str], cwd=None) -> subprocess.CompletedProcess:
    """main(argv) in this process, from cwd, what it prints captured: a CompletedProcess as the
    command's own process would give (argparse's SystemExit is its status)."""
    out, err, saved_cwd = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with redirect_stdout(out), redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's usage errors and --help
                code = 0 if exc.code is None else exc.code
    finally:
        os.chdir(saved_cwd)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def harvester_here(*args, check: bool = False, cwd=None) -> subprocess.CompletedProcess:
    """As subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True,
    cwd=cwd) with CI=true (no progress bars); with check, a non-zero status fails the test with its
    output."""
    from sim import cli

    argv = [str(a) for a in args]
    saved_argv, ci = sys.argv, os.environ.get("CI")
    sys.argv = [cli.__file__, *argv]  # an experiment records its command line from it
    os.environ["CI"] = "true"
    try:
        proc = run_here(cli.main, argv, cwd)
    finally:
        sys.argv = saved_argv
        if ci is None:
            del os.environ["CI"]
        else:
            os.environ["CI"] = ci
    if check and proc.returncode != 0:
        raise AssertionError(f"harvester {' '.join(argv)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc
