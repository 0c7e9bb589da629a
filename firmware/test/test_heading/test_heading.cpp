/* Heading maths: wrap-around, atan2 conventions, hard-iron calibration, the EEPROM record, and
 * the two magnetometer chips' register maps played by the fake. */
#include <gtest/gtest.h>

#include <random>

#include "../fake_robot.h"
#include "heading.h"
#include "magnetometer.h"

TEST(Wrap, IntoTheHalfOpenCircle) {
  EXPECT_FLOAT_EQ(0.0f, wrap360(360.0f));
  EXPECT_FLOAT_EQ(359.0f, wrap360(-1.0f));
  EXPECT_FLOAT_EQ(10.0f, wrap360(730.0f));
  EXPECT_LT(wrap360(-1e-6f), 360.0f);
  EXPECT_GE(wrap360(-1e-6f), 0.0f);
  EXPECT_FLOAT_EQ(180.0f, wrap180(180.0f));
  EXPECT_FLOAT_EQ(180.0f, wrap180(-180.0f));
  EXPECT_FLOAT_EQ(-2.0f, wrap180(358.0f));
  EXPECT_FLOAT_EQ(2.0f, wrap180(-358.0f));
}

TEST(Wrap, ShortestTurnAcrossNorthInBothDirections) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> deg(0, 360);
  for (int i = 0; i < 1000; ++i) {
    float a = deg(rng), b = deg(rng), d = wrap180(b - a);
    EXPECT_LE(fabsf(d), 180.0f);
    EXPECT_NEAR(0.0f, wrap180(a + d - b), 1e-3);
  }
}

TEST(Heading, FollowsTheFieldClockwise) {
  HardIron none = {0, 0};
  EXPECT_NEAR(0.0f, heading_from_xy(400, 0, none, false), 1e-4);
  EXPECT_NEAR(90.0f, heading_from_xy(0, 400, none, false), 1e-4);
  EXPECT_NEAR(180.0f, heading_from_xy(-400, 0, none, false), 1e-4);
  EXPECT_NEAR(270.0f, heading_from_xy(0, -400, none, false), 1e-4);
  EXPECT_NEAR(90.0f, heading_from_xy(0, -400, none, true), 1e-4);
  float h = heading_from_xy(400, -1, none, false); /* just below north */
  EXPECT_GT(h, 359.8f);
  EXPECT_LT(h, 360.0f);
}

TEST(Calibration, MidpointsOfASpinRemoveTheHardIronOffset) {
  FakeRobot fake;
  fake.iron_x = 137;
  fake.iron_y = -85;
  ExtremesTracker t;
  for (int deg = 0; deg < 360; deg += 3) {
    fake.heading = deg;
    t.add(fake.mag_x(), fake.mag_y());
  }
  HardIron cal = t.offsets();
  EXPECT_NEAR(137, cal.ox, 2);
  EXPECT_NEAR(-85, cal.oy, 2);
  EXPECT_TRUE(t.enough(CAL_MIN_SPAN));
  HardIron none = {0, 0};
  for (int deg = 5; deg < 360; deg += 40) {
    fake.heading = deg;
    EXPECT_NEAR(0.0f, wrap180(heading_from_xy(fake.mag_x(), fake.mag_y(), cal, false) - deg), 1.0f);
    /* uncalibrated, the offset bends the heading by far more than a degree somewhere */
  }
  float worst = 0;
  for (int deg = 0; deg < 360; deg += 5) {
    fake.heading = deg;
    worst = fmaxf(worst, fabsf(wrap180(heading_from_xy(fake.mag_x(), fake.mag_y(), none, false) - deg)));
  }
  EXPECT_GT(worst, 10.0f);
}

TEST(Calibration, TooSmallASpreadIsNotEnough) {
  ExtremesTracker t;
  EXPECT_FALSE(t.enough(CAL_MIN_SPAN));
  t.add(10, 10);
  t.add(60, 300);
  EXPECT_FALSE(t.enough(CAL_MIN_SPAN));
}

TEST(CalRecord, RoundTripsAndRejectsDamage) {
  CalRecord in = {1, -123, 456, 800, 790};
  uint8_t buf[CAL_RECORD_SIZE];
  cal_encode(in, buf);
  CalRecord out;
  ASSERT_EQ(CAL_OK, cal_decode(buf, 1, &out));
  EXPECT_EQ(-123, out.ox);
  EXPECT_EQ(456, out.oy);
  EXPECT_EQ(800, out.sx);
  EXPECT_EQ(790, out.sy);
  EXPECT_EQ(CAL_BAD, cal_decode(buf, 2, &out)) << "another chip's calibration";
  for (int i = 2; i < CAL_RECORD_SIZE; ++i) {
    uint8_t damaged[CAL_RECORD_SIZE];
    memcpy(damaged, buf, sizeof damaged);
    damaged[i] ^= 0x10;
    EXPECT_EQ(CAL_BAD, cal_decode(damaged, 1, &out)) << "byte " << i;
  }
  uint8_t blank[CAL_RECORD_SIZE];
  memset(blank, 0xFF, sizeof blank);
  EXPECT_EQ(CAL_NONE, cal_decode(blank, 1, &out));
  buf[2] = CAL_LAYOUT_VERSION + 1;
  buf[12] = crc8(buf, 12);
  EXPECT_EQ(CAL_BAD, cal_decode(buf, 1, &out)) << "a newer layout";
}

TEST(Magnetometer, DetectsAndDecodesBothChips) {
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    FakeRobot fake;
    fake.chip = chip;
    fake.heading = 123;
    Magnetometer mag(fake);
    EXPECT_EQ(chip, mag.detect(0));
    EXPECT_EQ(1, fake.mag_setups);
    MagReading m;
    fake.advance(COMPASS_PERIOD_MS); /* a sample since the set-up */
    ASSERT_EQ(MAG_OK, mag.read(&m, fake.now));
    EXPECT_EQ(fake.mag_x(), m.x);
    EXPECT_EQ(fake.mag_y(), m.y);
    EXPECT_EQ(-50, m.z);
    HardIron none = {0, 0};
    EXPECT_NEAR(123.0f, heading_from_xy(m.x, m.y, none, false), 0.2f);
  }
  FakeRobot hmc;
  Magnetometer overflowing(hmc);
  ASSERT_EQ(MAG_HMC5883L, overflowing.detect(0));
  hmc.mag_overflow = true;
  MagReading o;
  EXPECT_EQ(MAG_FAILED, overflowing.read(&o, 0)) << "an overflowed reading is not a heading";
  FakeRobot fake;
  fake.chip = MAG_NONE;
  Magnetometer mag(fake);
  EXPECT_EQ(MAG_NONE, mag.detect(0));
  MagReading m;
  EXPECT_EQ(MAG_FAILED, mag.read(&m, 0));
}

/* Reads until a reading comes (or ms pass), stepping the fake 1 ms at a time. */
static MagResult read_within(FakeRobot &fake, Magnetometer &mag, MagReading *m, uint32_t ms) {
  MagResult r = mag.read(m, fake.now);
  for (uint32_t i = 0; i < ms && r != MAG_OK; ++i) {
    fake.advance(1);
    mag.maintain(fake.now);
    r = mag.read(m, fake.now);
  }
  return r;
}

static float heading_of(const MagReading &m) {
  HardIron none = {0, 0};
  return heading_from_xy(m.x, m.y, none, false);
}

TEST(Magnetometer, AChipThatLostPowerIsSetUpAgainBeforeItsDataCount) {
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    FakeRobot fake;
    fake.chip = chip;
    fake.heading = 40;
    Magnetometer mag(fake);
    ASSERT_EQ(chip, mag.detect(0));
    MagReading m;
    ASSERT_EQ(MAG_OK, read_within(fake, mag, &m, 50));
    fake.mag_fails = true; /* a loose lead */
    EXPECT_EQ(MAG_FAILED, mag.read(&m, fake.now));
    fake.advance(30);
    fake.mag_fails = false;
    fake.mag_power_on(); /* back, in its power-on mode, which does not measure */
    fake.heading = 200;  /* and the robot has turned meanwhile */
    ASSERT_EQ(MAG_OK, read_within(fake, mag, &m, 50)) << chip;
    EXPECT_EQ(2, fake.mag_setups) << chip;
    EXPECT_NEAR(200.0f, heading_of(m), 0.2f) << chip;
    fake.heading = 300; /* and it measures on */
    fake.advance(20);
    ASSERT_EQ(MAG_OK, mag.read(&m, fake.now));
    EXPECT_NEAR(300.0f, heading_of(m), 0.2f) << chip;
  }
}

TEST(Magnetometer, AChipResetBetweenTwoReadsIsNoticedAndSetUpAgain) {
  /* No transfer failed, but the chip is back in its power-on mode: its data would not change. */
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    FakeRobot fake;
    fake.chip = chip;
    fake.heading = 10;
    Magnetometer mag(fake);
    ASSERT_EQ(chip, mag.detect(0));
    MagReading m;
    ASSERT_EQ(MAG_OK, read_within(fake, mag, &m, 50));
    fake.mag_power_on();
    fake.heading = 100;
    EXPECT_EQ(MAG_FAILED, mag.read(&m, fake.now)) << "the frozen power-on data are not a reading";
    ASSERT_EQ(MAG_OK, read_within(fake, mag, &m, 50)) << chip;
    EXPECT_EQ(2, fake.mag_setups);
    EXPECT_NEAR(100.0f, heading_of(m), 0.2f) << chip;
  }
}

TEST(Magnetometer, ASetUpChipThatNeverMeasuresIsAFailureNotAReading) {
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    FakeRobot fake;
    fake.chip = chip;
    Magnetometer mag(fake);
    ASSERT_EQ(chip, mag.detect(0));
    MagReading m;
    ASSERT_EQ(MAG_OK, read_within(fake, mag, &m, 50));
    fake.mag_fails = true;
    EXPECT_EQ(MAG_FAILED, mag.read(&m, fake.now));
    fake.mag_fails = false;
    fake.mag_power_on();
    fake.mag_stalled = true; /* answers, takes its set-up, never measures */
    bool failed = false;
    for (uint32_t t = 0; t < 3 * MAG_SETTLE_MAX_MS; t += COMPASS_PERIOD_MS) {
      fake.advance(COMPASS_PERIOD_MS);
      mag.maintain(fake.now);
      MagResult r = mag.read(&m, fake.now);
      ASSERT_NE(MAG_OK, r) << chip << " at " << t << " ms";
      failed = failed || r == MAG_FAILED;
    }
    EXPECT_TRUE(failed) << chip;
  }
}
