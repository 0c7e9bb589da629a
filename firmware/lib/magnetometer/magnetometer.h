/* magnetometer.h: the two GY-271 compass chips, HMC5883L (0x1E) and QMC5883L (0x0D): detection
 * by their identification registers, set-up, and decoding of their (differently ordered) data
 * registers. Register use is listed in firmware/README.md. Written against a tiny I2C
 * interface, so the desktop tests can play the chips.
 *
 * A chip that loses power (a loose lead, a brown-out) comes back in its power-on mode, which
 * does not measure: its data registers then never change. So the set-up is not trusted once
 * done: after any failed transaction the chip is set up again before its data are used, every
 * read checks that the chip is still in the measuring mode it was set to, and after a set-up
 * the data count only once the chip's data-ready bit reports a sample (no sample within
 * MAG_SETTLE_MAX_MS is a failure). */
#ifndef HARVESTER_MAGNETOMETER_H
#define HARVESTER_MAGNETOMETER_H

#include <stdint.h>

class I2cBus {
 public:
  virtual bool write_reg(uint8_t addr, uint8_t reg, uint8_t value) = 0;
  /* Writes the register pointer, then reads n bytes; false on a NACK or timeout. */
  virtual bool read_regs(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n) = 0;
};

enum MagChip : uint8_t { MAG_NONE = 0, MAG_HMC5883L = 1, MAG_QMC5883L = 2 };

/* What a read gives: a reading; nothing yet (the chip was just set up and has no sample since,
 * not a failure); or a failure (no answer, set-up lost, no sample in time, an overflow). */
enum MagResult : uint8_t { MAG_OK = 0, MAG_SETTLING = 1, MAG_FAILED = 2 };

struct MagReading {
  int16_t x, y, z;
};

class Magnetometer {
 public:
  explicit Magnetometer(I2cBus &bus) : bus_(bus), chip_(MAG_NONE), state_(LOST), since_ms_(0) {}
  /* Probes the HMC5883L first, then the QMC5883L, and sets the one found up. */
  MagChip detect(uint32_t now_ms);
  MagChip chip() const { return chip_; }
  const char *nameP() const; /* flash string: "HMC5883L", "QMC5883L" or "none" */
  MagResult read(MagReading *out, uint32_t now_ms);
  /* Call every loop pass: a chip lost after a failure is set up again every MAG_RETRY_MS,
   * so that one that comes back has fresh data by the time it is asked. */
  void maintain(uint32_t now_ms);

 private:
  enum State : uint8_t { LOST, SETTLING, RUNNING };
  I2cBus &bus_;
  MagChip chip_;
  State state_;
  uint32_t since_ms_; /* LOST: last failure or attempt; SETTLING: the set-up */

  /* Writes the chip's set-up; discard: then reads the data once, so that only a sample
   * measured after the set-up ends the settling. */
  bool set_up(uint32_t now_ms, bool discard);
  MagResult fail(uint32_t now_ms);
};

#endif
