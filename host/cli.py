"""The host side's subcommands, gathered from its parts (each has register(subparsers)).

The host parts need the `host` extra (OpenCV, zxing-cpp, FastAPI, pyserial, …). Where it is not
installed, their commands still appear and say what to install, so the simulator's commands
never depend on it.
"""

from __future__ import annotations

import argparse
import importlib

from harvester_common.errors import UserError

# Each part and the commands it adds (for the message when its dependencies are missing).
PARTS = {
    "host.nest.commands": ("nest",),
    "host.robot.commands": ("robot", "link", "tags", "beacon"),
    "host.field.commands": ("field", "trial"),
    "host.calibration.records": ("calibration",),
}


def _missing(module: str):
    def run(args) -> int:
        raise UserError(f"this command needs the host extra (missing Python module {module!r}): "
                        "run tools/setup.sh test, or pip install -e '.[host]'")
    return run


def register(sub) -> None:
    for name, commands in PARTS.items():
        try:
            importlib.import_module(name).register(sub)
        except ModuleNotFoundError as exc:
            if name.startswith(exc.name or "?"):  # the part itself is absent
                continue
            for command in commands:
                if command in sub.choices:  # registered before the missing import was reached
                    continue
                # prefix "+" so that any --option lands in `rest` and reaches the clear message
                p = sub.add_parser(command, help=f"(needs the host extra: {exc.name} is missing)",
                                   prefix_chars="+", add_help=False)
                p.add_argument("rest", nargs=argparse.REMAINDER)
                p.set_defaults(func=_missing(exc.name))
