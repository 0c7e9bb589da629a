"""The firmware's source files as the Python side reads them, written once for the host and for
the firmware's own generators (firmware/protocol/*.py, which must not import host/):

- firmware_path: where a file of the firmware's source tree is (the one place that knows);
- board: the facts of firmware/include/board.h (and the generated headers it includes);
- commands: the command table, firmware/protocol/commands.csv and params_keys.csv;
- error_codes: the protocol's error codes, firmware/protocol/error_codes.csv;
- crc8: the protocol's checksum (the C side's is firmware/lib/protocol/crc8.h).

The files are read from the source tree (the firmware is not a Python package), so these
readers work in a checkout, as the firmware's build does.
"""

from __future__ import annotations

from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the checkout: firmware/, tests/, tools/ …


def firmware_path(*parts: str) -> Path:
    """A file or folder of the firmware's source tree: firmware_path("protocol", "commands.csv")."""
    return SOURCE_ROOT.joinpath("firmware", *parts)
