#include "motion.h"

#include <math.h>

#include "board.h"
#include "progmem.h"

const char *motion_nameP(MotionKind kind) {
  switch (kind) {
    case MOTION_ALIGN: return PSTR("ALIGN");
    case MOTION_TURN: return PSTR("TURN");
    case MOTION_DRIVE: return PSTR("DRIVE");
    case MOTION_MOTORS: return PSTR("MOTORS");
    case MOTION_CAL: return PSTR("CAL");
    default: return PSTR("IDLE");
  }
}

const char *end_reason_nameP(EndReason r) {
  switch (r) {
    case END_STOP: return PSTR("stop");
    case END_HEARTBEAT: return PSTR("heartbeat");
    case END_OBSTACLE: return PSTR("obstacle");
    case END_TIMEOUT: return PSTR("timeout");
    case END_SENSOR: return PSTR("sensor");
    case END_SPREAD: return PSTR("spread");
    default: return PSTR("done");
  }
}

static const uint8_t SENSOR_FAILURES_MAX = 3;

void Motion::motors(int16_t left, int16_t right) {
  left_ = left;
  right_ = right;
  io_.set_motors(left, right);
}

void Motion::begin(MotionKind kind, uint16_t seq, uint32_t now) {
  kind_ = kind;
  seq_ = seq;
  start_ms_ = last_compass_ms_ = now;
  end_pending_ = false;
  have_heading_ = settling_ = range_started_ = false;
  sensor_failures_ = 0;
  turned_ = 0;
  rate_ = 0;
  end_.has_heading = false;
  end_.cm = 0;
  end_.range_cm = 0;
}

void Motion::finish(uint32_t now, EndReason reason) {
  motors(0, 0);
  end_.seq = seq_;
  end_.kind = kind_;
  end_.reason = reason;
  end_.ms = now - start_ms_;
  if (have_heading_) {
    end_.has_heading = true;
    end_.heading = wrap360(last_heading_);
  }
  if (kind_ == MOTION_DRIVE) {
    uint32_t driven_ms = end_.ms < duration_ms_ ? end_.ms : duration_ms_;
    end_.cm = (float)driven_ms * (ROBOT_SPEED_CM_PER_S / 1000.0f);
  }
  kind_ = MOTION_IDLE;
  end_pending_ = true;
}

bool Motion::take_end(MotionEnd *out) {
  if (!end_pending_) return false;
  *out = end_;
  end_pending_ = false;
  return true;
}

void Motion::stop(uint32_t now, EndReason reason) {
  if (kind_ == MOTION_IDLE) {
    motors(0, 0);
    return;
  }
  finish(now, reason);
}

void Motion::start_align(uint16_t seq, uint32_t now, float target_deg) {
  begin(MOTION_ALIGN, seq, now);
  target_ = wrap360(target_deg);
  last_compass_ms_ = now - COMPASS_PERIOD_MS; /* read at once */
}

void Motion::start_turn(uint16_t seq, uint32_t now, float delta_deg) {
  begin(MOTION_TURN, seq, now);
  target_ = delta_deg;
  last_compass_ms_ = now - COMPASS_PERIOD_MS;
}

void Motion::start_drive(uint16_t seq, uint32_t now, float cm, bool hold_heading) {
  begin(MOTION_DRIVE, seq, now);
  duration_ms_ = (uint32_t)lroundf(cm * (1000.0f / ROBOT_SPEED_CM_PER_S));
  /* The heading to hold is the one at the start; a compass still settling after a set-up
   * gives it at its first reading. */
  hold_ = hold_heading;
  float h;
  if (hold_ && io_.read_heading(&h) == MAG_OK) {
    have_heading_ = true;
    target_ = last_heading_ = h;
  }
  motors(DRIVE_PWM, DRIVE_PWM);
}

void Motion::start_motors(uint16_t seq, uint32_t now, int16_t left, int16_t right, uint32_t ms) {
  begin(MOTION_MOTORS, seq, now);
  duration_ms_ = ms;
  motors(left, right);
}

void Motion::start_cal(uint16_t seq, uint32_t now, uint32_t ms) {
  begin(MOTION_CAL, seq, now);
  duration_ms_ = ms;
  extremes_.reset();
  last_compass_ms_ = now - COMPASS_PERIOD_MS;
  motors(TURN_PWM, -TURN_PWM); /* clockwise */
}

bool Motion::sensor_failed(MagResult r) {
  return r == MAG_FAILED && ++sensor_failures_ >= SENSOR_FAILURES_MAX;
}

void Motion::update(uint32_t now) {
  switch (kind_) {
    case MOTION_ALIGN:
    case MOTION_TURN: step_rotate(now); break;
    case MOTION_DRIVE: step_drive(now); break;
    case MOTION_CAL: step_cal(now); break;
    case MOTION_MOTORS:
      if (now - start_ms_ >= duration_ms_) finish(now, END_DONE);
      break;
    default: break;
  }
}

void Motion::step_rotate(uint32_t now) {
  if (now - start_ms_ >= ALIGN_TIMEOUT_MS) {
    finish(now, END_TIMEOUT);
    return;
  }
  if (now - last_compass_ms_ < COMPASS_PERIOD_MS) return;
  last_compass_ms_ = now;
  float h;
  MagResult r = io_.read_heading(&h);
  if (r != MAG_OK) {
    /* no turning blind: the motors wait for the compass (or the motion ends) */
    if (sensor_failed(r)) finish(now, END_SENSOR);
    else motors(0, 0);
    return;
  }
  sensor_failures_ = 0;
  uint32_t dt_ms = now - heading_ms_; /* since the last heading, however many reads failed */
  heading_ms_ = now;
  if (have_heading_) {
    float step = wrap180(h - last_heading_);
    if (kind_ == MOTION_TURN) turned_ += step;
    rate_ = 0.5f * (rate_ + step * 1000.0f / (float)dt_ms); /* deg/s, lightly smoothed */
  }
  last_heading_ = h;
  have_heading_ = true;
  /* Positive error: turn clockwise (heading grows). The robot coasts on after its motors
   * stop, so decide on the heading it is heading for, ALIGN_LOOKAHEAD_S ahead. */
  float err = (kind_ == MOTION_ALIGN) ? wrap180(target_ - h) : target_ - turned_;
  float ahead = err - rate_ * ALIGN_LOOKAHEAD_S;
  bool close = fabsf(err) <= ALIGN_DONE_DEG;
  if (settling_ && !close) settling_ = false;
  if (fabsf(ahead) <= ALIGN_STOP_DEG || settling_) {
    motors(0, 0);
    if (!close) return;
    if (!settling_) {
      settling_ = true;
      settle_ms_ = now;
    } else if (now - settle_ms_ >= ALIGN_SETTLE_MS && fabsf(rate_) < ALIGN_STILL_DEG_S) {
      finish(now, END_DONE);
    }
    return;
  }
  float mag = fabsf(ahead);
  float share = mag >= TURN_PWM_FULL_DEG ? 1.0f : mag / TURN_PWM_FULL_DEG;
  int16_t pwm = (int16_t)lroundf(TURN_PWM_MIN + (TURN_PWM - TURN_PWM_MIN) * share);
  if (ahead > 0)
    motors(pwm, (int16_t)-pwm);
  else
    motors((int16_t)-pwm, pwm);
}

void Motion::step_drive(uint32_t now) {
  uint32_t elapsed = now - start_ms_;
  if (elapsed >= duration_ms_) {
    finish(now, END_DONE);
    return;
  }
  /* Each new reading of the ranger, and the latest one when the drive starts. */
  uint16_t count;
  uint16_t r = io_.range_cm(&count);
  if (!range_started_ || count != range_count_) {
    range_started_ = true;
    range_count_ = count;
    if (r < OBSTACLE_CM) {
      end_.range_cm = r;
      finish(now, END_OBSTACLE);
      return;
    }
  }
  if (!hold_ || now - last_compass_ms_ < COMPASS_PERIOD_MS) return;
  last_compass_ms_ = now;
  float h;
  MagResult res = io_.read_heading(&h);
  if (res != MAG_OK) {
    if (sensor_failed(res)) {
      hold_ = false; /* keep driving straight on the motors alone */
      motors(DRIVE_PWM, DRIVE_PWM);
    }
    return;
  }
  sensor_failures_ = 0;
  if (!have_heading_) {
    have_heading_ = true;
    target_ = h;
  }
  last_heading_ = h;
  /* Drifted clockwise (err > 0): slow the left wheel; anticlockwise: the right one. */
  float err = wrap180(h - target_);
  int32_t slow = lroundf(fabsf(err) * DRIFT_PWM_PER_DEG);
  int16_t slowed = (int16_t)(slow >= DRIVE_PWM ? 0 : DRIVE_PWM - slow);
  if (err > 0)
    motors(slowed, DRIVE_PWM);
  else
    motors(DRIVE_PWM, slowed);
}

void Motion::step_cal(uint32_t now) {
  if (now - last_compass_ms_ >= COMPASS_PERIOD_MS) {
    last_compass_ms_ = now;
    MagReading m;
    MagResult r = io_.read_mag(&m);
    if (r == MAG_OK) {
      sensor_failures_ = 0;
      extremes_.add(m.x, m.y);
    } else if (sensor_failed(r)) {
      finish(now, END_SENSOR);
      return;
    }
  }
  if (now - start_ms_ < duration_ms_) return;
  HardIron off = extremes_.offsets();
  end_.cal.ox = off.ox;
  end_.cal.oy = off.oy;
  end_.cal.sx = extremes_.span_x();
  end_.cal.sy = extremes_.span_y();
  finish(now, extremes_.enough(CAL_MIN_SPAN) ? END_DONE : END_SPREAD);
}
