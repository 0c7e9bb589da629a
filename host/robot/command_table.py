"""The firmware's commands (firmware/protocol/commands.csv and params_keys.csv), as the host names
them: the table's one reader is harvester_common.firmware.commands, which the firmware's generator
(firmware/protocol/gen_commands.py) uses too, so both sides parse the table the same way."""

from __future__ import annotations

from harvester_common.firmware.commands import (COMMAND_TABLE, FIELD_FORMS, MAX_NUMBER_CHARS,  # noqa: F401
                                                NUMBER, PARAMS_KEYS_TABLE, PROTOCOL_DIR, Arg, Command,
                                                Field, TableError, commands, fields_problem,
                                                motion_commands, params_keys, read_fields,
                                                read_params_keys, read_table)
