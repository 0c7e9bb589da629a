#include "heading.h"

#include <math.h>

#include "crc8.h"

float wrap360(float deg) {
  float r = fmodf(deg, 360.0f);
  if (r < 0) r += 360.0f;
  if (r >= 360.0f) r -= 360.0f; /* -1e-7 + 360 rounds to 360 in float */
  return r;
}

float wrap180(float deg) {
  float r = wrap360(deg);
  return r > 180.0f ? r - 360.0f : r;
}

float heading_from_xy(int16_t x, int16_t y, const HardIron &cal, bool mirror) {
  float dx = (float)x - cal.ox, dy = (float)y - cal.oy;
  if (mirror) dy = -dy;
  return wrap360(atan2f(dy, dx) * (180.0f / (float)M_PI));
}

void ExtremesTracker::reset() {
  xmin_ = ymin_ = INT16_MAX;
  xmax_ = ymax_ = INT16_MIN;
  any_ = false;
}

void ExtremesTracker::add(int16_t x, int16_t y) {
  if (x < xmin_) xmin_ = x;
  if (x > xmax_) xmax_ = x;
  if (y < ymin_) ymin_ = y;
  if (y > ymax_) ymax_ = y;
  any_ = true;
}

static int16_t span(int16_t lo, int16_t hi) {
  int32_t s = (int32_t)hi - lo;
  return s > INT16_MAX ? INT16_MAX : (int16_t)s;
}

int16_t ExtremesTracker::span_x() const { return any_ ? span(xmin_, xmax_) : 0; }
int16_t ExtremesTracker::span_y() const { return any_ ? span(ymin_, ymax_) : 0; }

HardIron ExtremesTracker::offsets() const {
  HardIron h = {0, 0};
  if (any_) {
    h.ox = (int16_t)(((int32_t)xmin_ + xmax_) / 2);
    h.oy = (int16_t)(((int32_t)ymin_ + ymax_) / 2);
  }
  return h;
}

static const uint8_t MAGIC0 = 'h', MAGIC1 = 'c';

static void put16(uint8_t *p, int16_t v) {
  p[0] = (uint8_t)((uint16_t)v & 0xFF);
  p[1] = (uint8_t)((uint16_t)v >> 8);
}

static int16_t get16(const uint8_t *p) { return (int16_t)(uint16_t)(p[0] | (p[1] << 8)); }

void cal_encode(const CalRecord &rec, uint8_t out[CAL_RECORD_SIZE]) {
  out[0] = MAGIC0;
  out[1] = MAGIC1;
  out[2] = CAL_LAYOUT_VERSION;
  out[3] = rec.chip;
  put16(out + 4, rec.ox);
  put16(out + 6, rec.oy);
  put16(out + 8, rec.sx);
  put16(out + 10, rec.sy);
  out[12] = crc8(out, 12);
}

CalStatus cal_decode(const uint8_t in[CAL_RECORD_SIZE], uint8_t chip, CalRecord *out) {
  if (in[0] != MAGIC0 || in[1] != MAGIC1) return CAL_NONE;
  if (in[2] != CAL_LAYOUT_VERSION || crc8(in, 12) != in[12] || in[3] != chip) return CAL_BAD;
  out->chip = in[3];
  out->ox = get16(in + 4);
  out->oy = get16(in + 6);
  out->sx = get16(in + 8);
  out->sy = get16(in + 10);
  return CAL_OK;
}
