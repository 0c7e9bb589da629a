/* magnetometer.h: the two GY-271 compass chips, HMC5883L (0x1E) and QMC5883L (0x0D): detection
 * by their identification registers, set-up, and decoding of their (differently ordered) data
 * registers. Register use is listed in firmware/README.md. Written against a tiny I2C
 * interface, so the desktop tests can play the chips. */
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

struct MagReading {
  int16_t x, y, z;
};

class Magnetometer {
 public:
  explicit Magnetometer(I2cBus &bus) : bus_(bus), chip_(MAG_NONE) {}
  MagChip detect(); /* probes the HMC5883L first, then the QMC5883L, and sets the one found up */
  MagChip chip() const { return chip_; }
  const char *nameP() const; /* flash string: "HMC5883L", "QMC5883L" or "none" */
  bool read(MagReading *out); /* false when the chip does not answer or reports an overflow */

 private:
  I2cBus &bus_;
  MagChip chip_;
};

#endif
