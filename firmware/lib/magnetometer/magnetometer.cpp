#include "magnetometer.h"

#include "board.h"
#include "progmem.h"

/* HMC5883L registers */
static const uint8_t HMC_CONFIG_A = 0x00, HMC_CONFIG_B = 0x01, HMC_MODE = 0x02, HMC_DATA = 0x03,
                     HMC_STATUS = 0x09, HMC_ID = 0x0A;
static const uint8_t HMC_MODE_CONTINUOUS = 0x00, HMC_MODE_BITS = 0x03, HMC_RDY = 0x01;
/* QMC5883L registers */
static const uint8_t QMC_DATA = 0x00, QMC_STATUS = 0x06, QMC_CONTROL1 = 0x09, QMC_SET_RESET = 0x0B,
                     QMC_ID = 0x0D;
static const uint8_t QMC_CONTROL1_VALUE = 0x1D; /* continuous, 200 Hz, 8 G, OSR 512 */
static const uint8_t QMC_DRDY = 0x01;

MagChip Magnetometer::detect(uint32_t now_ms) {
  chip_ = MAG_NONE;
  uint8_t id[3];
  if (bus_.read_regs(MAG_HMC5883L_ADDR, HMC_ID, id, 3) && id[0] == 'H' && id[1] == '4' &&
      id[2] == '3') {
    chip_ = MAG_HMC5883L;
  } else if (bus_.read_regs(MAG_QMC5883L_ADDR, QMC_ID, id, 1) && id[0] == 0xFF) {
    chip_ = MAG_QMC5883L;
  }
  /* At boot the data registers hold either the chip's power-on measurement or its continuous
   * ones: both current, so nothing is discarded. */
  if (chip_ != MAG_NONE && !set_up(now_ms, false)) chip_ = MAG_NONE;
  return chip_;
}

bool Magnetometer::set_up(uint32_t now_ms, bool discard) {
  uint8_t d[6];
  bool ok;
  if (chip_ == MAG_HMC5883L) {
    ok = bus_.write_reg(MAG_HMC5883L_ADDR, HMC_CONFIG_A, 0x18) &&  /* 1 sample, 75 Hz */
         bus_.write_reg(MAG_HMC5883L_ADDR, HMC_CONFIG_B, 0x20) &&  /* +-1.3 Ga */
         bus_.write_reg(MAG_HMC5883L_ADDR, HMC_MODE, HMC_MODE_CONTINUOUS) &&
         (!discard || bus_.read_regs(MAG_HMC5883L_ADDR, HMC_DATA, d, 6));
  } else {
    ok = bus_.write_reg(MAG_QMC5883L_ADDR, QMC_SET_RESET, 0x01) &&
         bus_.write_reg(MAG_QMC5883L_ADDR, QMC_CONTROL1, QMC_CONTROL1_VALUE) &&
         (!discard || bus_.read_regs(MAG_QMC5883L_ADDR, QMC_DATA, d, 6));
  }
  if (!ok) {
    fail(now_ms);
    return false;
  }
  state_ = SETTLING;
  since_ms_ = now_ms;
  return true;
}

MagResult Magnetometer::fail(uint32_t now_ms) {
  state_ = LOST;
  since_ms_ = now_ms;
  return MAG_FAILED;
}

void Magnetometer::maintain(uint32_t now_ms) {
  if (chip_ != MAG_NONE && state_ == LOST && now_ms - since_ms_ >= MAG_RETRY_MS)
    set_up(now_ms, true);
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

MagResult Magnetometer::read(MagReading *out, uint32_t now_ms) {
  if (chip_ == MAG_NONE) return MAG_FAILED;
  if (state_ == LOST && !set_up(now_ms, true)) return MAG_FAILED;
  bool hmc = chip_ == MAG_HMC5883L;
  uint8_t addr = hmc ? MAG_HMC5883L_ADDR : MAG_QMC5883L_ADDR;
  /* s: the status register; the QMC5883L's status, temperature and control 1 (0x06-0x09) */
  uint8_t s[4];
  if (!hmc || state_ == SETTLING) {
    if (!bus_.read_regs(addr, hmc ? HMC_STATUS : QMC_STATUS, s, hmc ? 1 : 4)) return fail(now_ms);
    if (state_ == SETTLING && !(s[0] & (hmc ? HMC_RDY : QMC_DRDY))) {
      /* the chip was set up but measures nothing: set it up again */
      if (now_ms - since_ms_ > MAG_SETTLE_MAX_MS) return fail(now_ms);
      return MAG_SETTLING;
    }
  }
  /* d: HMC5883L: the mode register, then the six data registers (0x02-0x08, one transfer);
   * QMC5883L: the six data registers */
  uint8_t d[7];
  if (hmc) {
    if (!bus_.read_regs(addr, HMC_MODE, d, 7)) return fail(now_ms);
    /* a chip that lost power is back in single-measurement or idle mode */
    if ((d[0] & HMC_MODE_BITS) != HMC_MODE_CONTINUOUS) return fail(now_ms);
    out->x = be16(d + 1);
    out->z = be16(d + 3); /* the HMC5883L orders its outputs X, Z, Y */
    out->y = be16(d + 5);
  } else {
    if (s[3] != QMC_CONTROL1_VALUE) return fail(now_ms); /* back in standby after a power loss */
    if (!bus_.read_regs(addr, QMC_DATA, d, 6)) return fail(now_ms);
    out->x = le16(d);
    out->y = le16(d + 2);
    out->z = le16(d + 4);
  }
  state_ = RUNNING;
  /* -4096 is the HMC5883L's overflow mark: no heading can be taken from such a reading */
  if (hmc && (out->x == -4096 || out->y == -4096 || out->z == -4096)) return MAG_FAILED;
  return MAG_OK;
}
