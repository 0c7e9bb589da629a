"""`harvester ARGS` run in the test's own process, for a table of cases that only reads the exit
status and what the command printed: the same `sim.cli.main` as `python -m sim.cli` runs (its
exit status is main's return), without a new interpreter importing numpy, numba and scipy again
for each case (about 0.5 s of CPU a case). tests/cli runs its table this way too."""

from __future__ import annotations

import os
import subprocess


def harvester_here(capsys, *args) -> subprocess.CompletedProcess:
    """As subprocess.run(["harvester", *args]) with CI=true (no progress bars), without check."""
    from sim.cli import main

    argv = [str(a) for a in args]
    capsys.readouterr()  # what the test printed before is not the command's
    ci = os.environ.get("CI")
    os.environ["CI"] = "true"
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    finally:
        if ci is None:
            del os.environ["CI"]
        else:
            os.environ["CI"] = ci
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(argv, code, out, err)
