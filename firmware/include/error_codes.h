/* error_codes.h: the protocol's error codes. GENERATED from
 * firmware/protocol/error_codes.csv by firmware/protocol/gen_error_codes.py; do not edit. */
#ifndef HARVESTER_ERROR_CODES_H
#define HARVESTER_ERROR_CODES_H

#define ERR_BAD_CHECKSUM 1 /* the frame's checksum does not match its bytes */
#define ERR_BAD_FRAME 2 /* a framed line without a well-formed *HH checksum at its end, or with a byte outside printable ASCII */
#define ERR_LINE_TOO_LONG 3 /* the framed line is longer than 48 bytes */
#define ERR_BAD_SEQ 4 /* the sequence number is missing or not an integer from 0 to 65535 */
#define ERR_UNKNOWN_COMMAND 5 /* no such command, or none after the sequence number */
#define ERR_BAD_ARGUMENT 6 /* wrong number of arguments or an argument that is not a number */
#define ERR_OUT_OF_RANGE 7 /* an argument is outside the command's range */
#define ERR_BUSY 8 /* a motion is running: wait for its event, or send STOP first */
#define ERR_NO_COMPASS 9 /* no magnetometer was found at boot */
#define ERR_SENSOR_FAILED 10 /* the magnetometer did not answer on I2C */

/* X-macro over the table: ERROR_CODE(code, NAME). */
#define HARVESTER_ERROR_CODES(ERROR_CODE) \
  ERROR_CODE(1, BAD_CHECKSUM) \
  ERROR_CODE(2, BAD_FRAME) \
  ERROR_CODE(3, LINE_TOO_LONG) \
  ERROR_CODE(4, BAD_SEQ) \
  ERROR_CODE(5, UNKNOWN_COMMAND) \
  ERROR_CODE(6, BAD_ARGUMENT) \
  ERROR_CODE(7, OUT_OF_RANGE) \
  ERROR_CODE(8, BUSY) \
  ERROR_CODE(9, NO_COMPASS) \
  ERROR_CODE(10, SENSOR_FAILED) \

#endif /* HARVESTER_ERROR_CODES_H */
