/* motion.h: the non-blocking motion state machine. Each start_* begins one motion; update(now)
 * steps it (the main loop calls it every pass); every motion ends exactly once, either by
 * itself or through stop(), and leaves a MotionEnd to report. No delays anywhere. */
#ifndef HARVESTER_MOTION_H
#define HARVESTER_MOTION_H

#include <stdint.h>

#include "heading.h"
#include "magnetometer.h"

/* What the motion controller needs from the robot. */
class MotionIO {
 public:
  virtual void set_motors(int16_t left, int16_t right) = 0; /* signed PWM, + = forward */
  virtual MagResult read_heading(float *deg) = 0;           /* calibrated */
  virtual MagResult read_mag(MagReading *raw) = 0;
  virtual uint16_t range_cm(uint16_t *count) = 0;            /* latest reading; count of readings */
};

enum MotionKind : uint8_t { MOTION_IDLE, MOTION_ALIGN, MOTION_TURN, MOTION_DRIVE, MOTION_MOTORS, MOTION_CAL };

enum EndReason : uint8_t {
  END_DONE, END_STOP, END_HEARTBEAT, END_OBSTACLE, END_TIMEOUT, END_SENSOR, END_SPREAD
};

struct MotionEnd {
  uint16_t seq;
  MotionKind kind;
  EndReason reason;
  bool has_heading;
  float heading; /* align/turn: last heading read */
  float cm;      /* drive: distance driven (time x speed) */
  uint16_t range_cm;
  uint32_t ms;   /* duration */
  CalRecord cal; /* CAL: offsets and spans (chip filled in by the robot) */
};

const char *motion_nameP(MotionKind kind);  /* "ALIGN", ... (flash) */
const char *end_reason_nameP(EndReason r);  /* "stop", ... (flash) */

class Motion {
 public:
  explicit Motion(MotionIO &io) : io_(io), kind_(MOTION_IDLE), end_pending_(false), left_(0), right_(0) {}

  void start_align(uint16_t seq, uint32_t now, float target_deg);
  void start_turn(uint16_t seq, uint32_t now, float delta_deg);
  void start_drive(uint16_t seq, uint32_t now, float cm, bool hold_heading);
  void start_motors(uint16_t seq, uint32_t now, int16_t left, int16_t right, uint32_t ms);
  void start_cal(uint16_t seq, uint32_t now, uint32_t ms);
  /* Motors off at once; a running motion ends with the reason given. */
  void stop(uint32_t now, EndReason reason);
  void update(uint32_t now);

  bool busy() const { return kind_ != MOTION_IDLE; }
  MotionKind kind() const { return kind_; }
  int16_t left() const { return left_; }
  int16_t right() const { return right_; }
  /* The last motion's end, once: true and *out filled when one is waiting to be reported. */
  bool take_end(MotionEnd *out);

 private:
  MotionIO &io_;
  MotionKind kind_;
  bool end_pending_;
  int16_t left_, right_;
  uint16_t seq_;
  uint32_t start_ms_, duration_ms_, last_compass_ms_, settle_ms_;
  uint32_t heading_ms_;  /* when last_heading_ was read */
  uint16_t range_count_; /* readings seen: a drive checks each new one */
  float target_;  /* align: absolute heading; turn: rotation wanted; drive: heading held */
  float turned_, last_heading_, rate_;
  bool have_heading_, settling_, hold_, range_started_;
  uint8_t sensor_failures_;
  ExtremesTracker extremes_;
  MotionEnd end_;

  void begin(MotionKind kind, uint16_t seq, uint32_t now);
  void finish(uint32_t now, EndReason reason);
  void motors(int16_t left, int16_t right);
  void step_rotate(uint32_t now);
  void step_drive(uint32_t now);
  void step_cal(uint32_t now);
  /* counts a failed read (a compass settling after a set-up is not one); true when it is time
   * to give up */
  bool sensor_failed(MagResult r);
};

#endif
