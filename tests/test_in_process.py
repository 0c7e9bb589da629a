"""sim.in_process.run_here gives what the command's own process would: its status, output, sys.argv."""

import os
import sys

from sim.in_process import run_here


def test_a_main_run_here_ends_as_its_own_process_would(tmp_path):
    def main(argv):
        print("out", os.getcwd(), sys.argv[0], *argv)
        print("err", file=sys.stderr)
        if argv == ["usage"]:
            raise SystemExit(2)
        if argv == ["message"]:
            raise SystemExit("a message")
        if argv == ["none"]:
            raise SystemExit
        return 3

    before = (os.getcwd(), sys.argv)
    ran = run_here(main, ["x"], tmp_path, argv0="prog")
    assert (ran.returncode, ran.stdout, ran.stderr) == (3, f"out {tmp_path} prog x\n", "err\n")
    assert run_here(main, ["usage"]).returncode == 2
    assert run_here(main, ["none"]).returncode == 0
    message = run_here(main, ["message"])  # as Python: printed to stderr, status 1
    assert (message.returncode, message.stderr) == (1, "err\na message\n")
    assert (os.getcwd(), sys.argv) == before  # the folder and sys.argv are given back
