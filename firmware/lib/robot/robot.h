/* robot.h: the firmware's core, independent of the Arduino: it assembles command frames from
 * the serial bytes, answers each with exactly one reply, runs the motion state machine, the
 * heartbeat and the compass, and reports events. The Arduino glue (src/main.cpp) and the
 * desktop tests each provide a Hardware and a ByteSink. */
#ifndef HARVESTER_ROBOT_H
#define HARVESTER_ROBOT_H

#include <stdint.h>

#include "frame.h"
#include "heading.h"
#include "magnetometer.h"
#include "motion.h"
#include "writer.h"

class Hardware : public I2cBus {
 public:
  virtual uint32_t millis() = 0;
  virtual void set_motors(int16_t left, int16_t right) = 0;
  /* The latest range reading, cm (RANGE_MAX_CM when nothing is within range), and in *count
   * how many readings there have been: the ranger measures in the background, every
   * RANGE_PERIOD_MS, so asking never waits. */
  virtual uint16_t range_cm(uint16_t *count) = 0;
  virtual void eeprom_read(uint16_t addr, uint8_t *buf, uint8_t n) = 0;
  virtual void eeprom_write(uint16_t addr, const uint8_t *buf, uint8_t n) = 0;
};

class Robot : private MotionIO {
 public:
  Robot(Hardware &hw, ByteSink &out);
  /* Motors off, compass detection, calibration from EEPROM, then the !BOOT banner.
   * reset_causeP: a flash string such as "power" or "watchdog". */
  void begin(const char *reset_causeP);
  void feed(uint8_t byte); /* one received byte; a complete line is answered at once */
  void poll();             /* heartbeat, motion step, events: call every loop pass */

  CalStatus cal_status() const { return cal_status_; }
  uint16_t heartbeat_ms() const { return heartbeat_ms_; }
  const Motion &motion() const { return motion_; }

 private:
  Hardware &hw_;
  FrameWriter out_;
  LineAssembler lines_;
  Magnetometer mag_;
  Motion motion_;
  HardIron cal_;
  CalStatus cal_status_;
  uint16_t heartbeat_ms_;
  uint32_t last_frame_ms_;
  uint8_t last_error_;

  void handle_line(char *line, uint8_t len);
  void dispatch(const Frame &f);
  void reply_error(bool seq_known, uint16_t seq, uint8_t code);
  void reply_ok(uint16_t seq); /* begins "<SEQ OK"; the caller adds values and end()s */
  void write_identity();       /* fw=... proto=... mag=... cal=... hash=... */
  void write_params();         /* the strategy compiled in */
  void report_end(const MotionEnd &e);
  void save_calibration(const MotionEnd &e);

  /* MotionIO */
  void set_motors(int16_t left, int16_t right) override { hw_.set_motors(left, right); }
  MagResult read_heading(float *deg) override;
  MagResult read_mag(MagReading *raw) override { return mag_.read(raw, hw_.millis()); }
  uint16_t range_cm(uint16_t *count) override { return hw_.range_cm(count); }
};

#endif
