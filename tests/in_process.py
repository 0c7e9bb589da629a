"""`harvester ARGS` run in the test's own process: the same `sim.cli.main` as `python -m sim.cli`
runs (its exit status is main's return), with what it prints captured and sys.argv and CI=true as
the tests' subprocesses had them, but without a new interpreter importing numpy, numba, scipy and
matplotlib again for each command (0.5 to 2 s of CPU a command). For commands whose effect is
their output, files and exit status; a test of a process (killed, piped, its imports) starts one.
tests/cli runs its table this way too."""

from __future__ import annotations

import os
import subprocess

from sim.in_process import run_here  # noqa: F401 (the tests' runner of any command's main)


def harvester_here(*args, check: bool = False, cwd=None) -> subprocess.CompletedProcess:
    """As subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True,
    cwd=cwd) with CI=true (no progress bars); with check, a non-zero status fails the test with its
    output."""
    from sim import cli

    argv = [str(a) for a in args]
    ci = os.environ.get("CI")
    os.environ["CI"] = "true"
    try:
        proc = run_here(cli.main, argv, cwd, argv0=cli.__file__)  # an experiment records its command line
    finally:
        if ci is None:
            del os.environ["CI"]
        else:
            os.environ["CI"] = ci
    if check and proc.returncode != 0:
        raise AssertionError(f"harvester {' '.join(argv)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc
