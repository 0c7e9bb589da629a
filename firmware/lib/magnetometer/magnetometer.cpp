#include "magnetometer.h"

#include "board.h"
#include "progmem.h"

/* HMC5883L registers */
static const uint8_t HMC_CONFIG_A = 0x00, HMC_CONFIG_B = 0x01, HMC_MODE = 0x02, HMC_DATA = 0x03,
                     HMC_ID = 0x0A;
/* QMC5883L registers */
static const uint8_t QMC_DATA = 0x00, QMC_CONTROL1 = 0x09, QMC_SET_RESET = 0x0B, QMC_ID = 0x0D;

MagChip Magnetometer::detect() {
  chip_ = MAG_NONE;
  uint8_t id[3];
  if (bus_.read_regs(MAG_HMC5883L_ADDR, HMC_ID, id, 3) && id[0] == 'H' && id[1] == '4' &&
      id[2] == '3') {
    if (bus_.write_reg(MAG_HMC5883L_ADDR, HMC_CONFIG_A, 0x18) &&  /* 1 sample, 75 Hz */
        bus_.write_reg(MAG_HMC5883L_ADDR, HMC_CONFIG_B, 0x20) &&  /* +-1.3 Ga */
        bus_.write_reg(MAG_HMC5883L_ADDR, HMC_MODE, 0x00))        /* continuous */
      chip_ = MAG_HMC5883L;
    return chip_;
  }
  if (bus_.read_regs(MAG_QMC5883L_ADDR, QMC_ID, id, 1) && id[0] == 0xFF) {
    if (bus_.write_reg(MAG_QMC5883L_ADDR, QMC_SET_RESET, 0x01) &&
        bus_.write_reg(MAG_QMC5883L_ADDR, QMC_CONTROL1, 0x1D))  /* continuous, 200 Hz, 8 G, OSR 512 */
      chip_ = MAG_QMC5883L;
  }
  return chip_;
}

const char *Magnetometer::nameP() const {
  switch (chip_) {
    case MAG_HMC5883L: return PSTR("HMC5883L");
    case MAG_QMC5883L: return PSTR("QMC5883L");
    default: return PSTR("none");
  }
}

static int16_t be16(const uint8_t *p) { return (int16_t)(uint16_t)((p[0] << 8) | p[1]); }
static int16_t le16(const uint8_t *p) { return (int16_t)(uint16_t)((p[1] << 8) | p[0]); }

bool Magnetometer::read(MagReading *out) {
  uint8_t d[6];
  switch (chip_) {
    case MAG_HMC5883L:
      if (!bus_.read_regs(MAG_HMC5883L_ADDR, HMC_DATA, d, 6)) return false;
      out->x = be16(d);
      out->z = be16(d + 2); /* the HMC5883L orders its outputs X, Z, Y */
      out->y = be16(d + 4);
      /* -4096 is the chip's overflow mark: no heading can be taken from such a reading */
      return out->x != -4096 && out->y != -4096 && out->z != -4096;
    case MAG_QMC5883L:
      if (!bus_.read_regs(MAG_QMC5883L_ADDR, QMC_DATA, d, 6)) return false;
      out->x = le16(d);
      out->y = le16(d + 2);
      out->z = le16(d + 4);
      return true;
    default:
      return false;
  }
}
