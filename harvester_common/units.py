"""The world's units and constants, each written once: the simulator's grid and clock, the
field's floor and fence, the iAnt's size and speed (the method spec, §1 and §6). Every part
(sim/, host/, the firmware's generated header) takes them from here.

The firmware needs one of them, the speed: firmware/protocol/gen_commands.py writes it into
firmware/include/units.h, which board.h includes, so the C and the Python side read one value.
"""

from __future__ import annotations

# The simulator's grid and clock (spec §1).
CELL_CM = 8.0  # a cell's side; one resource (a tag on the floor) a cell
CELL_M = CELL_CM / 100.0
TICK_S = 0.5  # one tick: the simulator's step, the nest's run clock, a search step's drive
TICKS_PER_HOUR = round(3600 / TICK_S)  # 7200: a run of the paper's hour
STANDARD_CELLS = 125  # the standard arena's side in cells, the nest on its middle cell
ARENA_M = STANDARD_CELLS * CELL_CM / 100.0  # 10 m: the standard arena's (and the field's floor's) side

# The field (spec §7): the lit beacon at the nest and the robots' fence round it.
FENCE_CM = 500.0  # the robots keep within this of the beacon
BEACON_RADIUS_CM = 8.9  # the beacon's cylinder

# The iAnt (spec §6).
ROBOT_RADIUS_CM = 12.0  # its chassis, as the other robots' rangers see it
SPEED_CM_S = 16.3  # at PWM 255 on both wheels (the firmware's ROBOT_SPEED_CM_PER_S)
SEARCH_STEP_CM = SPEED_CM_S * TICK_S  # 8.15: a search step is a tick of driving

# What firmware/include/units.h defines (gen_commands.py): C name → (value, comment).
C_DEFINES = {"ROBOT_SPEED_CM_PER_S": (SPEED_CM_S, "at PWM 255 on both wheels")}
