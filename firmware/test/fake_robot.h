/* fake_robot.h: the desktop stand-in for the iAnt, shared by the native tests. A simulated
 * clock, a differential-drive plant (wheel PWMs -> turn rate and speed, with a first-order
 * motor lag and a deadband), a compass chip played register by register on a fake I2C bus
 * (HMC5883L or QMC5883L, with an optional hard-iron offset; its set-up, measuring mode,
 * data-ready bit and power-on state), a wall for the ranger, an EEPROM
 * and a sink that splits the firmware's output into lines. */
#ifndef HARVESTER_FAKE_ROBOT_H
#define HARVESTER_FAKE_ROBOT_H

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "board.h"
#include "crc8.h"
#include "magnetometer.h"
#include "robot.h"
#include "writer.h"

struct LineSink : ByteSink {
  std::vector<std::string> lines;
  std::string partial;
  void put(uint8_t b) override {
    if (b == '\n') {
      lines.push_back(partial);
      partial.clear();
    } else {
      partial.push_back((char)b);
    }
  }
  std::vector<std::string> take() {
    std::vector<std::string> out;
    out.swap(lines);
    return out;
  }
};

/* A frame with its checksum appended: "<body>*HH". */
inline std::string framed(const std::string &body) {
  char hh[4];
  snprintf(hh, sizeof hh, "%02X", crc8(body.data(), body.size()));
  return body + "*" + hh;
}

/* True if the line ends in a correct "*HH". */
inline bool crc_ok(const std::string &line) {
  if (line.size() < 4 || line[line.size() - 3] != '*') return false;
  unsigned v = 0;
  if (sscanf(line.c_str() + line.size() - 2, "%2X", &v) != 1) return false;
  return crc8(line.data(), line.size() - 3) == v;
}

/* The line without its "*HH". */
inline std::string body_of(const std::string &line) {
  return line.size() >= 3 ? line.substr(0, line.size() - 3) : line;
}

class FakeRobot : public Hardware {
 public:
  /* plant: wheel ground speed linear in PWM beyond a deadband, first-order lag */
  double heading = 0;        /* degrees, clockwise */
  double travelled_cm = 0;
  double wall_cm = 1e9;      /* distance to a wall ahead at the start */
  double vmax = ROBOT_SPEED_CM_PER_S; /* cm/s at PWM 255 */
  int deadband = 30;
  double lag_s = 0.08;
  double track_cm = 14;
  double bias = 0;           /* the left wheel is (1 + bias) times as strong: pulls right */
  double v_left = 0, v_right = 0;
  /* compass: measuring (as set up), its data follow the field, a new sample every output
   * period sets the data-ready bit, and reading the data clears it. Powered up (at first and
   * by mag_power_on()) it does not measure: the HMC5883L makes one power-on measurement and
   * idles, the QMC5883L stands by with zeros. */
  MagChip chip = MAG_HMC5883L;
  double field = 400;
  int16_t iron_x = 0, iron_y = 0;
  bool mag_fails = false;     /* unplugged: every transfer is NACKed */
  bool mag_overflow = false;  /* HMC5883L: every axis reads -4096 */
  bool mag_stalled = false;   /* takes its set-up but never measures */
  int mag_setups = 0;         /* writes that put the chip into its measuring mode */
  /* log */
  uint32_t now = 0;
  int16_t left = 0, right = 0;
  int motor_writes = 0;
  int moving_writes = 0;       /* writes of a non-zero PWM */
  uint8_t eeprom[1024];
  uint16_t range_count = 0;     /* background readings, one every RANGE_PERIOD_MS */
  uint16_t last_range = RANGE_MAX_CM;

  FakeRobot() { memset(eeprom, 0xFF, sizeof eeprom); }

  /* The chip loses power and gets it back: power-on registers, not measuring. */
  void mag_power_on() { powered_on_ = true; }

  uint32_t millis() override { return now; }
  void set_motors(int16_t l, int16_t r) override {
    left = l;
    right = r;
    ++motor_writes;
    if (l || r) ++moving_writes;
  }
  uint16_t range_cm(uint16_t *count) override {
    *count = range_count;
    return last_range;
  }
  uint16_t measure() const {
    double d = wall_cm - travelled_cm;
    if (d < 0) d = 0;
    return d > RANGE_MAX_CM ? RANGE_MAX_CM : (uint16_t)d;
  }
  void eeprom_read(uint16_t addr, uint8_t *buf, uint8_t n) override { memcpy(buf, eeprom + addr, n); }
  void eeprom_write(uint16_t addr, const uint8_t *buf, uint8_t n) override { memcpy(eeprom + addr, buf, n); }

  int16_t mag_x() const { return (int16_t)lround(field * cos(heading * M_PI / 180) + iron_x); }
  int16_t mag_y() const { return (int16_t)lround(field * sin(heading * M_PI / 180) + iron_y); }

  bool measuring() {
    power_up();
    if (mag_stalled) return false;
    return chip == MAG_HMC5883L ? (cfg_[2] & 3) == 0 : (cfg_[9] & 3) == 1;
  }

  bool write_reg(uint8_t addr, uint8_t reg, uint8_t value) override {
    if (!present(addr) || mag_fails) return false;
    power_up();
    bool was = measuring();
    bool writable = chip == MAG_HMC5883L ? reg <= 2 : reg >= 9 && reg <= 0x0B;
    if (writable) cfg_[reg] = value;
    if (!was && measuring()) ++mag_setups;
    return true;
  }
  bool read_regs(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n) override {
    if (!present(addr) || mag_fails) return false;
    power_up();
    if (measuring()) hold_sample(); /* the data follow the field */
    uint8_t regs[16];
    memcpy(regs, cfg_, sizeof regs);
    int16_t x = held_[0], y = held_[1], z = held_[2];
    if (chip == MAG_HMC5883L) {
      regs[3] = x >> 8; regs[4] = x & 0xFF; regs[5] = z >> 8; regs[6] = z & 0xFF;
      regs[7] = y >> 8; regs[8] = y & 0xFF;
      regs[9] = ready_ ? 1 : 0;
      regs[10] = 'H'; regs[11] = '4'; regs[12] = '3';
    } else {
      regs[0] = x & 0xFF; regs[1] = x >> 8; regs[2] = y & 0xFF; regs[3] = y >> 8;
      regs[4] = z & 0xFF; regs[5] = z >> 8; regs[6] = ready_ ? 1 : 0; regs[0x0D] = 0xFF;
    }
    uint8_t r = reg;
    for (uint8_t i = 0; i < n; ++i) {
      buf[i] = regs[r & 15];
      if (chip == MAG_HMC5883L) {
        if (r == 8) ready_ = false; /* all six read */
        r = r == 8 ? 3 : r + 1;     /* the HMC5883L's pointer rolls from 8 back to 3 */
      } else {
        if (r <= 5) ready_ = false;
        r = r + 1;
      }
    }
    return true;
  }

  /* Advances the plant and the clock by ms milliseconds. */
  void advance(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      double dt = 0.001, k = 1 - exp(-dt / lag_s);
      v_left += k * (target(left, 1 + bias) - v_left);
      v_right += k * (target(right, 1) - v_right);
      heading += (v_left - v_right) / track_cm * (180 / M_PI) * dt;
      heading = fmod(fmod(heading, 360) + 360, 360);
      travelled_cm += (v_left + v_right) / 2 * dt;
      ++now;
      if (now % (chip == MAG_HMC5883L ? 13 : 5) == 0 && measuring()) ready_ = true; /* 75, 200 Hz */
      if (now % RANGE_PERIOD_MS == 0) {
        last_range = measure();
        ++range_count;
      }
    }
  }

 private:
  bool powered_on_ = true;   /* power-on state not yet applied (the chip type may change) */
  uint8_t cfg_[16] = {0};    /* the writable registers */
  int16_t held_[3] = {0, 0, 0};
  bool ready_ = false;

  void hold_sample() {
    held_[0] = mag_x();
    held_[1] = mag_y();
    held_[2] = -50;
    if (mag_overflow) held_[0] = held_[1] = held_[2] = -4096;
  }
  void power_up() {
    if (!powered_on_) return;
    powered_on_ = false;
    memset(cfg_, 0, sizeof cfg_);
    if (chip == MAG_HMC5883L) {
      cfg_[0] = 0x10; cfg_[1] = 0x20; cfg_[2] = 0x03; /* idle after its power-on measurement */
      hold_sample();
      ready_ = true;
    } else {
      held_[0] = held_[1] = held_[2] = 0;              /* standby: never measured */
      ready_ = false;
    }
  }
  bool present(uint8_t addr) const {
    return (chip == MAG_HMC5883L && addr == MAG_HMC5883L_ADDR) ||
           (chip == MAG_QMC5883L && addr == MAG_QMC5883L_ADDR);
  }
  double target(int16_t pwm, double strength) const {
    int d = std::abs(pwm);
    if (d <= deadband) return 0;
    double v = vmax * strength * (d - deadband) / (255.0 - deadband);
    return pwm < 0 ? -v : v;
  }
};

/* A robot on the fake, with helpers to send frames and run the loop. */
struct Bench {
  FakeRobot hw;
  LineSink out;
  Robot robot{hw, out};
  uint16_t seq = 0;

  void boot() { robot.begin("power"); }
  void send_raw(const std::string &bytes) {
    for (char c : bytes) robot.feed((uint8_t)c);
  }
  /* Sends ">SEQ body*HH\n" and returns the sequence number used. */
  uint16_t send(const std::string &body) {
    uint16_t s = ++seq;
    send_raw(framed(">" + std::to_string(s) + " " + body) + "\n");
    return s;
  }
  /* Runs the main loop for ms milliseconds, 1 ms per pass. */
  void run(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      hw.advance(1);
      robot.poll();
    }
  }
  /* Runs until a line starting with prefix appears (or ms pass); returns it or "". */
  std::string run_until(const std::string &prefix, uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      for (auto &l : out.lines)
        if (l.compare(0, prefix.size(), prefix) == 0) return l;
      hw.advance(1);
      robot.poll();
    }
    for (auto &l : out.lines)
      if (l.compare(0, prefix.size(), prefix) == 0) return l;
    return "";
  }
};

/* The value of key=... in a line's body, or "" when absent. */
inline std::string field(const std::string &line, const std::string &key) {
  std::string b = " " + body_of(line) + " ";
  size_t p = b.find(" " + key + "=");
  if (p == std::string::npos) return "";
  p += key.size() + 2;
  return b.substr(p, b.find(' ', p) - p);
}

#endif
