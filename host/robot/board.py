"""The board facts of firmware/include/board.h, as the host names them: the reader is
harvester_common.firmware.board, which the firmware's own generators share."""

from __future__ import annotations

from harvester_common.firmware.board import (_DEFINE, _FLOAT, _INTEGER, BOARD_HEADER, facts,  # noqa: F401
                                             parse_header, value)
