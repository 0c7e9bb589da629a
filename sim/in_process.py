"""A command's `main(argv)` run in this process, as its own process would run it: from a folder,
with sys.argv as that process would have it, what it prints captured, its exit status from main's
return or its SystemExit. Without a new interpreter importing numpy, numba, scipy and matplotlib
again for each command (0.5 to 2 s of CPU a command): the calibration loop's steps, and the tests
of commands whose effect is their output, files and exit status."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout


def run_here(main, argv: list[str], cwd=None, argv0: str | None = None) -> subprocess.CompletedProcess:
    """main(argv) in this process, from cwd (with sys.argv [argv0, *argv] when argv0 is given): a
    CompletedProcess as the command's own process would give. A SystemExit is its status, as
    Python's: None 0, an int itself, anything else printed to stderr and 1."""
    out, err, saved_cwd, saved_argv = io.StringIO(), io.StringIO(), os.getcwd(), sys.argv
    try:
        if cwd is not None:
            os.chdir(cwd)
        if argv0 is not None:
            sys.argv = [argv0, *argv]  # a command may record its command line from it
        with redirect_stdout(out), redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's usage errors and --help
                code = exc.code
                if code is None:
                    code = 0
                elif not isinstance(code, int):
                    print(code, file=sys.stderr)
                    code = 1
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())
