"""The simulator's subcommands: evolve, evaluate, header, plot, render."""

from __future__ import annotations

import argparse
from pathlib import Path

from .errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("header", help="write the C header of a strategy for the firmware")
    p.add_argument("strategy", type=Path, help="strategy.json written by `harvester evolve`")
    p.add_argument("-o", "--output", type=Path, required=True, help="where to write cpfa_params.h")
    p.set_defaults(func=cmd_header)


def cmd_header(args) -> int:
    from .header import render_header
    from .strategy import load_strategy
    from .storage import write_text_atomic

    s = load_strategy(args.strategy)
    write_text_atomic(args.output, render_header(s.vector, s.conditions, s.fitness, s.seed))
    print(f"wrote {args.output} (parameter hash {s.hash})")
    return 0
