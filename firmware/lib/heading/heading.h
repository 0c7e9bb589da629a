/* heading.h: compass heading maths, hard-iron calibration, and the calibration record kept in
 * EEPROM (layout version 1, see firmware/README.md). Plain C++: no Arduino. */
#ifndef HARVESTER_HEADING_H
#define HARVESTER_HEADING_H

#include <stdint.h>

float wrap360(float deg); /* into [0, 360) */
float wrap180(float deg); /* into (-180, 180]: the signed shortest turn */

struct HardIron {
  int16_t ox, oy;
};

/* atan2(y - oy, x - ox) in degrees, [0, 360); mirrored when the sensor reads anticlockwise. */
float heading_from_xy(int16_t x, int16_t y, const HardIron &cal, bool mirror);

/* Records the extremes of x and y while the robot spins. */
class ExtremesTracker {
 public:
  ExtremesTracker() { reset(); }
  void reset();
  void add(int16_t x, int16_t y);
  int16_t span_x() const;
  int16_t span_y() const;
  bool enough(int16_t min_span) const { return span_x() >= min_span && span_y() >= min_span; }
  HardIron offsets() const; /* the midpoints */

 private:
  int16_t xmin_, xmax_, ymin_, ymax_;
  bool any_;
};

#define CAL_RECORD_SIZE 13
#define CAL_LAYOUT_VERSION 1

struct CalRecord {
  uint8_t chip; /* 1 = HMC5883L, 2 = QMC5883L */
  int16_t ox, oy, sx, sy;
};

enum CalStatus : uint8_t { CAL_OK, CAL_NONE, CAL_BAD };

void cal_encode(const CalRecord &rec, uint8_t out[CAL_RECORD_SIZE]);
/* CAL_NONE: no record (wrong magic); CAL_BAD: wrong version, checksum or chip. */
CalStatus cal_decode(const uint8_t in[CAL_RECORD_SIZE], uint8_t chip, CalRecord *out);

#endif
