/* units.h: the world constants the firmware shares with the Python side. GENERATED from
 * harvester_common/units.py by firmware/protocol/gen_commands.py; do not edit. Included by
 * board.h. */
#ifndef HARVESTER_UNITS_H
#define HARVESTER_UNITS_H

#define ROBOT_SPEED_CM_PER_S 16.3f /* at PWM 255 on both wheels */

#endif /* HARVESTER_UNITS_H */
