#include "robot.h"

#include <string.h>

#include "board.h"
#include "cpfa_params.h"
#include "error_codes.h"
#include "progmem.h"

static const char DISTRIBUTION[] PROGMEM = CPFA_EVOLVED_DISTRIBUTION;
static const char ERROR_MODEL[] PROGMEM = CPFA_EVOLVED_ERROR;
static const char INFORMATION[] PROGMEM = CPFA_EVOLVED_INFORMATION;

static const char *error_nameP(uint8_t code) {
  switch (code) {
#define ERROR_CASE(c, NAME) \
  case c: return PSTR(#NAME);
    HARVESTER_ERROR_CODES(ERROR_CASE)
#undef ERROR_CASE
    default: return PSTR("UNKNOWN");
  }
}

static const char *cal_nameP(CalStatus s) {
  switch (s) {
    case CAL_OK: return PSTR("ok");
    case CAL_BAD: return PSTR("bad");
    default: return PSTR("none");
  }
}

Robot::Robot(Hardware &hw, ByteSink &out)
    : hw_(hw), out_(out), mag_(hw), motion_(*this), cal_status_(CAL_NONE),
      heartbeat_ms_(HEARTBEAT_DEFAULT_MS), last_frame_ms_(0), last_error_(0) {
  cal_.ox = cal_.oy = 0;
}

void Robot::begin(const char *reset_causeP) {
  hw_.set_motors(0, 0);
  mag_.detect(hw_.millis());
  uint8_t rec[CAL_RECORD_SIZE];
  hw_.eeprom_read(CAL_EEPROM_ADDR, rec, CAL_RECORD_SIZE);
  CalRecord cal;
  cal_status_ = cal_decode(rec, (uint8_t)mag_.chip(), &cal);
  if (cal_status_ == CAL_OK) {
    cal_.ox = cal.ox;
    cal_.oy = cal.oy;
  }
  last_frame_ms_ = hw_.millis();
  out_.begin('!');
  out_.textP(PSTR("BOOT"));
  write_identity();
  out_.keyP(PSTR("reset"));
  out_.textP(reset_causeP);
  out_.end();
}

void Robot::write_identity() {
  out_.keyP(PSTR("fw"));
  out_.textP(PSTR(FIRMWARE_VERSION));
  out_.keyP(PSTR("proto"));
  out_.u32(PROTOCOL_VERSION);
  out_.keyP(PSTR("mag"));
  out_.textP(mag_.nameP());
  out_.keyP(PSTR("cal"));
  out_.textP(cal_nameP(cal_status_));
  out_.keyP(PSTR("hash"));
  out_.hex8(CPFA_PARAMS_HASH_U32);
}

MagResult Robot::read_heading(float *deg) {
  MagReading m;
  MagResult r = mag_.read(&m, hw_.millis());
  if (r == MAG_OK) *deg = heading_from_xy(m.x, m.y, cal_, MAG_MIRROR != 0);
  return r;
}

void Robot::feed(uint8_t byte) {
  LineAssembler::Result r = lines_.feed(byte);
  if (r == LineAssembler::LINE) handle_line(lines_.line(), lines_.length());
  else if (r == LineAssembler::TOO_LONG) reply_error(false, 0, ERR_LINE_TOO_LONG);
}

void Robot::poll() {
  uint32_t now = hw_.millis();
  mag_.maintain(now);
  if (motion_.busy() && now - last_frame_ms_ > heartbeat_ms_) motion_.stop(now, END_HEARTBEAT);
  motion_.update(now);
  MotionEnd e;
  if (motion_.take_end(&e)) report_end(e);
}

void Robot::handle_line(char *line, uint8_t len) {
  Frame f;
  bool seq_known;
  uint8_t err = parse_frame(line, len, f, &seq_known);
  if (err != ERR_BAD_FRAME && err != ERR_BAD_CHECKSUM) last_frame_ms_ = hw_.millis();
  if (err) {
    reply_error(seq_known, f.seq, err);
    return;
  }
  dispatch(f);
  /* A STOP (or the heartbeat) may have ended a motion: report it right after the reply. */
  MotionEnd e;
  if (motion_.take_end(&e)) report_end(e);
}

void Robot::reply_error(bool seq_known, uint16_t seq, uint8_t code) {
  last_error_ = code;
  out_.begin('<');
  if (seq_known) out_.u32(seq);
  else out_.ch('-');
  out_.textP(PSTR(" ERR "));
  out_.u32(code);
  out_.space();
  out_.textP(error_nameP(code));
  out_.end();
}

void Robot::reply_ok(uint16_t seq) {
  out_.begin('<');
  out_.u32(seq);
  out_.textP(PSTR(" OK"));
}

/* The command table (firmware/protocol/commands.csv): names, flags, argument ranges. */
#include "commands.h"

/* Every command of the table must have its case below: a row added to commands.csv fails the
 * build here until Robot::dispatch handles it (and tests/robot checks both sides answer it). */
static_assert(CMD_COUNT == 14, "commands.csv changed: handle the command in Robot::dispatch, then update this count");

static uint8_t lookup_command(const char *cmd) {
  const char *name = COMMAND_NAMES;
  for (uint8_t i = 0; i < CMD_COUNT; ++i) {
    if (strcmp_P(cmd, name) == 0) return i;
    name += strlen_P(name) + 1;
  }
  return CMD_COUNT;
}

/* One argument's form, then its range, as the table gives them. */
static uint8_t parse_arg(const char *text, const ArgSpec &spec, float *out) {
  if (spec.integer) {
    int32_t v;
    if (!parse_integer(text, &v)) return ERR_BAD_ARGUMENT;
    *out = (float)v; /* exact: every bound is far below 2^24 */
  } else if (!parse_decimal(text, out)) {
    return ERR_BAD_ARGUMENT;
  }
  if (*out < spec.lo || *out > spec.hi || (!spec.hi_inclusive && *out >= spec.hi)) return ERR_OUT_OF_RANGE;
  return 0;
}

void Robot::dispatch(const Frame &f) {
  uint8_t cmd = lookup_command(f.cmd);
  if (cmd == CMD_COUNT) {
    reply_error(true, f.seq, ERR_UNKNOWN_COMMAND);
    return;
  }
  uint32_t now = hw_.millis();
  CommandSpec spec;
  memcpy_P(&spec, &COMMAND_SPECS[cmd], sizeof spec);
  /* The checks in the documented order: argument count, each one's form and range, then the
   * command's own conditions. */
  float arg[FRAME_MAX_ARGS] = {0};
  uint8_t err = f.argc == spec.argc ? 0 : ERR_BAD_ARGUMENT;
  for (uint8_t i = 0; !err && i < spec.argc; ++i) {
    ArgSpec a;
    memcpy_P(&a, &COMMAND_ARGS[spec.first_arg + i], sizeof a);
    err = parse_arg(f.args[i], a, &arg[i]);
  }
  bool motion = spec.flags & COMMAND_MOTION;
  bool needs_compass = spec.flags & COMMAND_COMPASS;
  if (!err && needs_compass && mag_.chip() == MAG_NONE) err = ERR_NO_COMPASS;
  if (!err && motion && motion_.busy()) err = ERR_BUSY;
  MagReading m;
  if (!err && needs_compass && !motion && mag_.read(&m, now) != MAG_OK) err = ERR_SENSOR_FAILED;
  if (err) {
    reply_error(true, f.seq, err);
    return;
  }
  if (cmd == CMD_STOP) motion_.stop(now, END_STOP);
  uint16_t readings;
  uint16_t range = hw_.range_cm(&readings);

  reply_ok(f.seq);
  switch (cmd) {
    case CMD_INFO: write_identity(); break;
    case CMD_STATUS:
      out_.keyP(PSTR("state"));
      out_.textP(motion_nameP(motion_.kind()));
      out_.keyP(PSTR("uptime"));
      out_.u32(now);
      out_.keyP(PSTR("err"));
      out_.u32(last_error_);
      out_.keyP(PSTR("hb"));
      out_.u32(heartbeat_ms_);
      out_.keyP(PSTR("left"));
      out_.i32(motion_.left());
      out_.keyP(PSTR("right"));
      out_.i32(motion_.right());
      break;
    case CMD_HEADING: {
      float h = heading_from_xy(m.x, m.y, cal_, MAG_MIRROR != 0);
      out_.space();
      out_.fixed1(h >= 359.95f ? 0.0f : h);
      break;
    }
    case CMD_MAG:
      out_.keyP(PSTR("x"));
      out_.i32(m.x);
      out_.keyP(PSTR("y"));
      out_.i32(m.y);
      out_.keyP(PSTR("z"));
      out_.i32(m.z);
      break;
    case CMD_RANGE:
      out_.space();
      out_.u32(range);
      break;
    case CMD_PARAMS: write_params(); break;
    case CMD_HB:
      heartbeat_ms_ = (uint16_t)arg[0];
      out_.space();
      out_.u32(heartbeat_ms_);
      break;
    default: break;
  }
  out_.end();
  switch (cmd) {
    case CMD_ALIGN: motion_.start_align(f.seq, now, arg[0]); break;
    case CMD_TURN: motion_.start_turn(f.seq, now, arg[0]); break;
    case CMD_DRIVE: motion_.start_drive(f.seq, now, arg[0], mag_.chip() != MAG_NONE); break;
    case CMD_MOTORS:
      motion_.start_motors(f.seq, now, (int16_t)arg[0], (int16_t)arg[1], (uint32_t)arg[2]);
      break;
    case CMD_CAL: motion_.start_cal(f.seq, now, (uint32_t)arg[0]); break;
    default: break;
  }
}

void Robot::write_params() {
  const char *key = PARAMS_KEYS;
  for (uint8_t i = 0; i < PARAMS_KEY_COUNT; ++i) {
    out_.keyP(key);
    out_.sci(pgm_read_float(&PARAMS_VALUES[i]));
    key += strlen_P(key) + 1;
  }
  out_.keyP(PSTR("hash"));
  out_.hex8(CPFA_PARAMS_HASH_U32);
  out_.keyP(PSTR("format"));
  out_.u32(CPFA_PARAMS_FORMAT);
  out_.keyP(PSTR("distribution"));
  out_.quotedP(DISTRIBUTION);
  out_.keyP(PSTR("robots"));
  out_.u32(CPFA_EVOLVED_ROBOTS);
  out_.keyP(PSTR("error"));
  out_.quotedP(ERROR_MODEL);
  out_.keyP(PSTR("information"));
  out_.quotedP(INFORMATION);
  out_.keyP(PSTR("fitness"));
  out_.sci(CPFA_EVOLVED_FITNESS);
  out_.keyP(PSTR("seed"));
  out_.u32(static_cast<uint32_t>(CPFA_EVOLVED_SEED));  // a 64-bit seed: its low 32 bits (the hash covers all)
}

void Robot::save_calibration(const MotionEnd &e) {
  CalRecord rec = e.cal;
  rec.chip = (uint8_t)mag_.chip();
  uint8_t buf[CAL_RECORD_SIZE];
  cal_encode(rec, buf);
  hw_.eeprom_write(CAL_EEPROM_ADDR, buf, CAL_RECORD_SIZE);
  cal_.ox = rec.ox;
  cal_.oy = rec.oy;
  cal_status_ = CAL_OK;
}

void Robot::report_end(const MotionEnd &e) {
  bool done = e.reason == END_DONE;
  if (done && e.kind == MOTION_CAL) save_calibration(e);
  out_.begin('!');
  out_.textP(done ? PSTR("DONE ") : PSTR("STOPPED "));
  out_.u32(e.seq);
  out_.space();
  out_.textP(motion_nameP(e.kind));
  if (!done) {
    out_.keyP(PSTR("reason"));
    out_.textP(end_reason_nameP(e.reason));
  }
  if (e.kind == MOTION_DRIVE) {
    out_.keyP(PSTR("cm"));
    out_.fixed1(e.cm);
    if (e.reason == END_OBSTACLE) {
      out_.keyP(PSTR("range"));
      out_.u32(e.range_cm);
    }
  }
  if (e.has_heading && e.kind != MOTION_CAL) {
    out_.keyP(PSTR("heading"));
    out_.fixed1(e.heading >= 359.95f ? 0.0f : e.heading);
  }
  if (e.kind == MOTION_CAL && done) {
    out_.keyP(PSTR("ox"));
    out_.i32(e.cal.ox);
    out_.keyP(PSTR("oy"));
    out_.i32(e.cal.oy);
    out_.keyP(PSTR("sx"));
    out_.i32(e.cal.sx);
    out_.keyP(PSTR("sy"));
    out_.i32(e.cal.sy);
  }
  out_.keyP(PSTR("ms"));
  out_.u32(e.ms);
  out_.end();
}
