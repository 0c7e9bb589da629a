"""The host side's subcommands, gathered from its parts (each has register(subparsers))."""

from __future__ import annotations

import importlib

PART_MODULES = ("host.nest.commands", "host.robot.commands")


def register(sub) -> None:
    for name in PART_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name not in (name, name.rsplit(".", 1)[0]):
                raise
            continue
        module.register(sub)
