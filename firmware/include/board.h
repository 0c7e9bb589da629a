/* board.h: the iAnt's hardware map and board facts (Arduino Uno + Ardumoto shield, SRF05 /
 * HC-SR04 ranger, HMC5883L or QMC5883L compass). The only place pins, addresses and motion
 * constants are written (the speed, which the Python side shares, comes in from the generated
 * units.h); the logic in firmware/lib takes them from here. */
#ifndef HARVESTER_BOARD_H
#define HARVESTER_BOARD_H

#define FIRMWARE_VERSION "0.1.0"
#define PROTOCOL_VERSION 1
#define SERIAL_BAUD 115200UL

/* Ardumoto motor shield: PWM on timer 2 (pin 3 = OC2B, pin 11 = OC2A), direction pins. */
#define PIN_MOTOR_RIGHT_PWM 3
#define PIN_MOTOR_LEFT_PWM 11
#define PIN_MOTOR_RIGHT_DIR 12
#define PIN_MOTOR_LEFT_DIR 13
#define MOTOR_DIR_FORWARD_LEVEL 1 /* HIGH on a direction pin turns that wheel forward */
#define MOTOR_PWM_MAX 255

/* SRF05 / HC-SR04 ultrasonic ranger on A3 (D17, trigger) and A2 (D16, echo). */
#define PIN_RANGE_TRIGGER 17
#define PIN_RANGE_ECHO 16
#define RANGE_TRIGGER_US 10
#define RANGE_US_PER_CM 58
#define RANGE_MAX_CM 300 /* nothing within this range (no echo, timeout) reads as 300 */
#define RANGE_TIMEOUT_MS 40 /* no echo end this long after the trigger: nothing in range (an
                              HC-SR04 holds its echo high about 38 ms when nothing returns) */

/* Magnetometers on I2C (A4 SDA, A5 SCL). */
#define I2C_CLOCK_HZ 100000UL
#define I2C_TIMEOUT_US 3000UL
#define MAG_HMC5883L_ADDR 0x1E
#define MAG_QMC5883L_ADDR 0x0D
#define MAG_RETRY_MS 50 /* a compass lost after a failure is set up again this often */
#define MAG_SETTLE_MAX_MS 100 /* after a set-up, no sample within this (a few output periods;
                                 the HMC5883L's first comes 2/75 s after it) is a failure */
#define MAG_MIRROR 0 /* 1 if the compass is mounted so that its heading runs anticlockwise */
#define CAL_MIN_SPAN 100 /* counts each axis must span for a calibration to be accepted */
#define CAL_EEPROM_ADDR 0

/* Motion (cpfa-methods.md §6: the physical iAnt). */
#include "units.h" /* ROBOT_SPEED_CM_PER_S, from harvester_common/units.py (protocol/gen_commands.py) */
#define DRIVE_PWM 255
#define DRIFT_PWM_PER_DEG 25 /* slow one wheel this much per degree of heading error */
#define TURN_PWM 140
#define TURN_PWM_MIN 70
#define TURN_PWM_FULL_DEG 30.0f /* heading errors above this turn at TURN_PWM */
#define ALIGN_STOP_DEG 1.0f /* motors off when the heading ahead is within this */
#define ALIGN_LOOKAHEAD_S 0.1f /* how far ahead: about the wheels' time constant */
#define ALIGN_DONE_DEG 1.5f /* done once within this (the spec's 2 deg, less sensor noise) ... */
#define ALIGN_SETTLE_MS 200 /* ... for this long, motors off ... */
#define ALIGN_STILL_DEG_S 3.0f /* ... and no longer turning */
#define ALIGN_TIMEOUT_MS 20000UL
#define COMPASS_PERIOD_MS 10
#define RANGE_PERIOD_MS 60 /* the ranger's recommended cycle; it measures all the time */
#define OBSTACLE_CM 30 /* a reading nearer than this stops a drive */

/* Limits of the commands (see firmware/README.md). */
#define DRIVE_MAX_CM 500
#define MOTORS_MAX_MS 10000UL
#define CAL_MIN_MS 2000UL
#define CAL_MAX_MS 30000UL
#define HEARTBEAT_DEFAULT_MS 300
#define HEARTBEAT_MIN_MS 50
#define HEARTBEAT_MAX_MS 10000

/* Serial protocol. */
#define FRAME_MAX_LEN 48 /* bytes of a framed line before its '\n' */

#endif /* HARVESTER_BOARD_H */
