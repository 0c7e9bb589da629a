"""`python -m host.nest …`: the nest's commands on their own, the same as `harvester nest …`
(handy on the nest's computer, which needs no simulator)."""

from __future__ import annotations

import argparse
import sqlite3
import sys

from harvester_common.bounds import check_args
from harvester_common.errors import UserError, as_user_error

from host.plan.layout import plan_tags

from .commands import register, take_plan_reader


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m host.nest")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # the one command, `nest`, is implied: its usage and its commands' usages read
    # `python -m host.nest serve …`, which is what is typed
    register(sub, prog="python -m host.nest")
    take_plan_reader(sub, plan_tags)  # an entry point, above the plan as host/cli.py is
    args = parser.parse_args(["nest", *(sys.argv[1:] if argv is None else argv)])
    try:
        check_args(args)  # the same ranges as `harvester nest …`
        return int(args.func(args) or 0)
    except (UserError, OSError, sqlite3.DatabaseError, RecursionError) as exc:
        print(f"nest {args.nest_command}: error: {as_user_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
