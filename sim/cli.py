"""`harvester`: the command-line tool.

The simulator's commands live here; the host side (robot app, nest server, bring-up tools)
adds its own through host.cli.register(subparsers) when that package is importable.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from harvester_common.errors import UserError, as_user_error

from . import __version__

# Modules that add subcommands: each has register(subparsers) and sets args.func.
COMMAND_MODULES = ("sim.commands", "sim.compare", "sim.sweep", "sim.errormodel_fit", "sim.experiments.commands", "host.cli")


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose usage errors are one line (the usage itself is in --help)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="harvester",
        description="Ant-inspired robot swarms: evolve CPFA strategies, run experiments, "
                    "flash robots and run the swarm.")
    parser.add_argument("--version", action="version", version=f"harvester {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if not name.startswith(exc.name or "?"):  # a missing dependency, not an absent part
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            code = _main(argv)
        except SystemExit as exc:  # argparse's --help and usage errors: flush them here too
            sys.stdout.flush()
            raise exc
        sys.stdout.flush()  # inside the try: a reader gone before the last flush ends quietly too
        return code
    except BrokenPipeError:
        _quiet_broken_pipe()
        return 141  # as a shell reports a process ended by SIGPIPE


def _main(argv: list[str] | None) -> int:
    from harvester_common.bounds import check_args, check_text

    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    try:
        check_text(argv)
    except UserError as exc:
        print(f"harvester: error: {exc}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        check_args(args)  # every count, size and seed in its documented range, before the command runs
        return int(args.func(args) or 0)
    except Exception as exc:  # noqa: BLE001  (anything else is raised again as it was)
        error = as_user_error(exc)
        if error is None:
            raise
        print(f"harvester {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"harvester {args.command}: interrupted", file=sys.stderr)
        return 130


def _quiet_broken_pipe() -> None:
    """Output piped to `head` ends quietly: the reader has gone, so later writes (and Python's
    flush at exit) go to /dev/null instead of raising another BrokenPipeError."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a real file (tests capturing it)
        pass


if __name__ == "__main__":
    sys.exit(main())
