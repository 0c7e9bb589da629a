"""The host side's subcommands, gathered from its parts (each has register(subparsers)).

The host parts need the `host` extra (OpenCV, zxing-cpp, FastAPI, pyserial, …). Where it is not
installed, their commands still appear and say what to install, so the simulator's commands
never depend on it.

The parts' modules import the extra's modules where a command runs, not at their top, so the
parser is built without them (`harvester --help` loads no OpenCV, pyserial or FastAPI). Whether
a part's extra modules are installed is asked of the import system without importing them.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util

from harvester_common.errors import UserError

from host.nest.commands import take_plan_reader
from host.plan.layout import plan_tags

# Each part, the commands it adds (for the message when its dependencies are missing), and the
# host extra's modules its commands are built on: the robot's commands handle camera images
# (OpenCV); calibration reads the robot's body (its cameras and serial link). The nest's and the
# field's commands import what they need when they run.
PARTS = {
    "host.nest.commands": (("nest",), ()),
    "host.robot.commands": (("robot", "link", "tags", "beacon"), ("cv2",)),
    "host.field.commands": (("field", "trial"), ()),
    "host.field.tolerance": ((), ()),  # adds `experiment field-tolerance` to the simulator's `experiment`
    "host.calibration.records": (("calibration",), ("cv2", "serial")),
}


def _missing(module: str):
    def run(args) -> int:
        raise UserError(f"this command needs the host extra (missing Python module {module!r}): "
                        "run tools/setup.sh test, or pip install -e '.[host]'")
    return run


def _not_installed(modules: tuple[str, ...]) -> str | None:
    """The first of the modules that cannot be imported, found without importing any of them."""
    for name in modules:
        try:
            if importlib.util.find_spec(name) is None:  # also a module blocked as None in sys.modules
                return name
        except ValueError:  # already imported, without a spec: it is there
            continue
    return None


def _add_placeholders(sub, commands: tuple[str, ...], module: str) -> None:
    for command in commands:
        if command in sub.choices:  # registered before the missing import was reached
            continue
        # prefix "+" so that any --option lands in `rest` and reaches the clear message
        p = sub.add_parser(command, help=f"(needs the host extra: {module} is missing)",
                           prefix_chars="+", add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=_missing(module))


def register(sub) -> None:
    for name, (commands, needs) in PARTS.items():
        absent = _not_installed(needs)
        if absent is not None:
            _add_placeholders(sub, commands, absent)
            continue
        try:
            importlib.import_module(name).register(sub)
        except ModuleNotFoundError as exc:
            if name.startswith(exc.name or "?"):  # the part itself is absent
                continue
            _add_placeholders(sub, commands, exc.name)
    # The parts meet here where a lower one needs a higher one's reader: the nest's export draws a
    # plan's tags, and the plan stands above the nest.
    if "nest" in sub.choices:
        take_plan_reader(sub, plan_tags)
