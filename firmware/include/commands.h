/* commands.h: the protocol's commands, the firmware's dispatch tables. GENERATED from
 * firmware/protocol/commands.csv and params_keys.csv by firmware/protocol/gen_commands.py;
 * do not edit. Included once, by lib/robot/robot.cpp. */
#ifndef HARVESTER_COMMANDS_H
#define HARVESTER_COMMANDS_H

#include <stdint.h>

#include "board.h"
#include "cpfa_params.h"
#include "progmem.h"

/* In the table's order. */
enum Command : uint8_t {
  CMD_PING, CMD_INFO, CMD_STATUS, CMD_HEADING, CMD_MAG, CMD_RANGE, CMD_PARAMS, CMD_STOP, CMD_HB, CMD_ALIGN, CMD_TURN, CMD_DRIVE, CMD_MOTORS, CMD_CAL, CMD_COUNT
};

/* Names in Command order, NUL-separated, in flash. */
static const char COMMAND_NAMES[] PROGMEM =
    "PING\0INFO\0STATUS\0HEADING\0MAG\0RANGE\0PARAMS\0STOP\0HB\0ALIGN\0TURN\0DRIVE\0MOTORS\0CAL\0";

#define COMMAND_MOTION 0x01  /* replies OK, then ends with !DONE or !STOPPED */
#define COMMAND_COMPASS 0x02 /* ERR_NO_COMPASS without a magnetometer */

struct CommandSpec {
  uint8_t flags;
  uint8_t argc;      /* arguments it takes */
  uint8_t first_arg; /* its first argument in COMMAND_ARGS */
};

static const CommandSpec COMMAND_SPECS[CMD_COUNT] PROGMEM = {
  {0, 0, 0}, /* PING */
  {0, 0, 0}, /* INFO */
  {0, 0, 0}, /* STATUS */
  {COMMAND_COMPASS, 0, 0}, /* HEADING */
  {COMMAND_COMPASS, 0, 0}, /* MAG */
  {0, 0, 0}, /* RANGE */
  {0, 0, 0}, /* PARAMS */
  {0, 0, 0}, /* STOP */
  {0, 1, 0}, /* HB */
  {COMMAND_MOTION | COMMAND_COMPASS, 1, 1}, /* ALIGN */
  {COMMAND_MOTION | COMMAND_COMPASS, 1, 2}, /* TURN */
  {COMMAND_MOTION, 1, 3}, /* DRIVE */
  {COMMAND_MOTION, 3, 4}, /* MOTORS */
  {COMMAND_MOTION | COMMAND_COMPASS, 1, 7}, /* CAL */
};

/* An argument's range is [lo, hi], or [lo, hi) when hi_inclusive is 0: the table's convention. */
struct ArgSpec {
  uint8_t integer; /* 1: an integer, 0: a decimal */
  uint8_t hi_inclusive;
  float lo, hi;
};

static const ArgSpec COMMAND_ARGS[8] PROGMEM = {
  {1, 1, (float)(HEARTBEAT_MIN_MS), (float)(HEARTBEAT_MAX_MS)}, /* HB MS: integer [HEARTBEAT_MIN_MS,HEARTBEAT_MAX_MS] */
  {0, 0, 0.0f, 360.0f}, /* ALIGN DEG: decimal [0,360) */
  {0, 1, -360.0f, 360.0f}, /* TURN DEG: decimal [-360,360] */
  {0, 1, 1.0f, (float)(DRIVE_MAX_CM)}, /* DRIVE CM: decimal [1,DRIVE_MAX_CM] */
  {1, 1, -(float)(MOTOR_PWM_MAX), (float)(MOTOR_PWM_MAX)}, /* MOTORS LEFT: integer [-MOTOR_PWM_MAX,MOTOR_PWM_MAX] */
  {1, 1, -(float)(MOTOR_PWM_MAX), (float)(MOTOR_PWM_MAX)}, /* MOTORS RIGHT: integer [-MOTOR_PWM_MAX,MOTOR_PWM_MAX] */
  {1, 1, 1.0f, (float)(MOTORS_MAX_MS)}, /* MOTORS MS: integer [1,MOTORS_MAX_MS] */
  {1, 1, (float)(CAL_MIN_MS), (float)(CAL_MAX_MS)}, /* CAL MS: integer [CAL_MIN_MS,CAL_MAX_MS] */
};

/* PARAMS: the reply's keys, NUL-separated, and the values compiled in, in the same order. */
#define PARAMS_KEY_COUNT 7
static const char PARAMS_KEYS[] PROGMEM = "p_s\0p_r\0omega\0lambda_id\0lambda_sf\0lambda_lp\0lambda_pd\0";
static const float PARAMS_VALUES[PARAMS_KEY_COUNT] PROGMEM = {
  CPFA_PROBABILITY_SWITCH_TO_SEARCH, /* p_s */
  CPFA_PROBABILITY_RETURN_TO_NEST, /* p_r */
  CPFA_UNINFORMED_SEARCH_VARIATION, /* omega */
  CPFA_RATE_INFORMED_SEARCH_DECAY, /* lambda_id */
  CPFA_RATE_SITE_FIDELITY, /* lambda_sf */
  CPFA_RATE_LAYING_PHEROMONE, /* lambda_lp */
  CPFA_RATE_PHEROMONE_DECAY, /* lambda_pd */
};

#endif /* HARVESTER_COMMANDS_H */
