/* The motion state machine on the simulated plant: align converges all around the circle,
 * turn follows the accumulated rotation, drive timing and heading hold, the obstacle stop,
 * stop and heartbeat preemption. */
#include <gtest/gtest.h>

#include "../fake_robot.h"
#include "heading.h"

static double error_to(double heading, double target) { return fabs(wrap180((float)(heading - target))); }

class AlignAround : public ::testing::TestWithParam<int> {};

TEST_P(AlignAround, SettlesWithinTwoDegrees) {
  int target = GetParam();
  for (double start : {0.0, 90.0, 181.0, 359.0}) {
    Bench b;
    b.hw.heading = start;
    b.boot();
    b.send("HB 10000"); /* these tests leave the host quiet; the heartbeat has its own */
    uint16_t seq = b.send("ALIGN " + std::to_string(target));
    std::string done = b.run_until("!DONE " + std::to_string(seq), 20000);
    ASSERT_FALSE(done.empty()) << "from " << start << " to " << target;
    EXPECT_TRUE(crc_ok(done));
    EXPECT_LE(error_to(b.hw.heading, target), 2.0) << "from " << start;
    EXPECT_LE(error_to(std::stod(field(done, "heading")), target), 2.0);
    EXPECT_EQ(0, b.hw.left);
    EXPECT_EQ(0, b.hw.right);
    b.run(500); /* and it stays there, motors off */
    EXPECT_LE(error_to(b.hw.heading, target), 2.0);
  }
}

INSTANTIATE_TEST_SUITE_P(Targets, AlignAround, ::testing::Values(0, 1, 45, 90, 179, 180, 225, 270, 315, 359));

TEST(Align, SettlesDespiteALaggyPlant) {
  Bench b;
  b.hw.lag_s = 0.2; /* coasts far, so it has to brake early or come back */
  b.hw.deadband = 10;
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("ALIGN 200");
  std::string done = b.run_until("!DONE " + std::to_string(seq), 20000);
  ASSERT_FALSE(done.empty());
  EXPECT_LE(error_to(b.hw.heading, 200), 2.0);
}

TEST(Align, GivesUpWhenThePlantCannotTurn) {
  Bench b;
  b.hw.deadband = 1000; /* wheels never move */
  b.boot();
  uint16_t seq = b.send("ALIGN 90");
  std::string end;
  for (uint32_t t = 0; t < ALIGN_TIMEOUT_MS + 1000 && end.empty(); t += 100) {
    b.send("PING");
    end = b.run_until("!STOPPED " + std::to_string(seq), 100);
  }
  EXPECT_EQ("timeout", field(end, "reason"));
  EXPECT_EQ(0, b.hw.left);
}

TEST(Turn, FollowsTheAccumulatedRotation) {
  for (int delta : {270, -270, 45, -90, 360}) {
    Bench b;
    b.hw.heading = 10;
    b.boot();
    b.send("HB 10000");
    double unwrapped = 0, last = b.hw.heading;
    uint16_t seq = b.send("TURN " + std::to_string(delta));
    std::string done;
    for (int i = 0; i < 20000 && done.empty(); ++i) {
      b.run(1);
      unwrapped += wrap180((float)(b.hw.heading - last));
      last = b.hw.heading;
      for (auto &l : b.out.lines)
        if (l.rfind("!DONE " + std::to_string(seq), 0) == 0) done = l;
    }
    ASSERT_FALSE(done.empty()) << delta;
    EXPECT_NEAR(delta, unwrapped, 2.0) << delta;
  }
}

TEST(Turn, AfterTheCompassCameBackTurnsByTheAngle) {
  /* a compass unplugged and plugged back in while idle: the turn must not spin on frozen data */
  Bench b;
  b.hw.heading = 10;
  b.boot();
  b.send("HB 10000");
  b.hw.mag_fails = true;
  b.send("HEADING");
  b.run(100);
  b.hw.mag_fails = false;
  b.hw.mag_power_on();
  b.run(100);
  double unwrapped = 0, last = b.hw.heading;
  uint16_t seq = b.send("TURN 270");
  std::string done;
  for (int i = 0; i < 10000 && done.empty(); ++i) {
    b.run(1);
    unwrapped += wrap180((float)(b.hw.heading - last));
    last = b.hw.heading;
    for (auto &l : b.out.lines)
      if (l.rfind("!DONE " + std::to_string(seq), 0) == 0) done = l;
  }
  ASSERT_FALSE(done.empty());
  EXPECT_NEAR(270, unwrapped, 2.0);
}

TEST(Align, SettlesWhenTheCompassResetsOnTheWay) {
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    Bench b;
    b.hw.chip = chip;
    b.boot();
    b.send("HB 10000");
    uint16_t seq = b.send("ALIGN 180");
    b.run(300);
    ASSERT_NE(0, b.hw.left) << "turning";
    b.hw.mag_power_on(); /* a brown-out of the compass alone: no transfer fails */
    std::string done = b.run_until("!DONE " + std::to_string(seq), 20000);
    ASSERT_FALSE(done.empty()) << chip;
    EXPECT_LE(error_to(b.hw.heading, 180), 2.0) << chip;
    EXPECT_EQ(2, b.hw.mag_setups) << chip;
  }
}

TEST(Align, ACompassThatComesBackButNeverMeasuresEndsItWithSensor) {
  Bench b;
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("ALIGN 180");
  b.run(300);
  b.hw.mag_power_on();
  b.hw.mag_stalled = true;
  uint32_t t0 = b.hw.now;
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 2000);
  EXPECT_EQ("sensor", field(end, "reason")) << end;
  EXPECT_LE(b.hw.now - t0, 4 * MAG_SETTLE_MAX_MS);
  EXPECT_EQ(0, b.hw.left);
  EXPECT_EQ(0, b.hw.right);
}

TEST(Drive, LastsDistanceOverSpeedAndReportsIt) {
  Bench b;
  b.hw.heading = 30;
  b.boot();
  uint32_t t0 = b.hw.now;
  uint16_t seq = b.send("DRIVE 100");
  std::string done;
  for (int i = 0; i < 10000 && done.empty(); ++i) {
    if (i % 100 == 0) b.send("PING"); /* heartbeat */
    b.run(1);
    for (auto &l : b.out.lines)
      if (l.rfind("!DONE " + std::to_string(seq), 0) == 0) done = l;
  }
  ASSERT_FALSE(done.empty());
  double expected_ms = 100.0 / ROBOT_SPEED_CM_PER_S * 1000;
  EXPECT_NEAR(expected_ms, b.hw.now - t0, 2);
  EXPECT_NEAR(100.0, std::stod(field(done, "cm")), 0.1);
  /* the plant starts and stops with a lag, so it lands close to but not exactly on 100 cm */
  EXPECT_NEAR(100.0, b.hw.travelled_cm, 1.5);
  EXPECT_EQ(0, b.hw.left);
}

TEST(Drive, HoldsItsHeadingAgainstDrift) {
  Bench b;
  b.hw.heading = 90;
  b.hw.bias = 0.05; /* the robot pulls to the right */
  b.boot();
  uint16_t seq = b.send("DRIVE 200");
  double worst = 0;
  std::string done;
  for (int i = 0; i < 15000 && done.empty(); ++i) {
    if (i % 100 == 0) b.send("PING");
    b.run(1);
    worst = std::max(worst, error_to(b.hw.heading, 90));
    for (auto &l : b.out.lines)
      if (l.rfind("!DONE " + std::to_string(seq), 0) == 0) done = l;
  }
  ASSERT_FALSE(done.empty());
  EXPECT_LT(worst, 3.0);
  /* without the hold the same bias turns it 0.05 x 16.3 / 14 rad/s: 3.3 deg/s, 40 deg in all */
}

TEST(Drive, StopsAtAnObstacleAndSaysHowFarItGot) {
  Bench b;
  b.hw.wall_cm = 80;
  b.boot();
  uint16_t seq = b.send("DRIVE 200");
  std::string end;
  for (int i = 0; i < 15000 && end.empty(); ++i) {
    if (i % 100 == 0) b.send("PING");
    b.run(1);
    for (auto &l : b.out.lines)
      if (l.rfind("!STOPPED " + std::to_string(seq), 0) == 0) end = l;
  }
  ASSERT_FALSE(end.empty());
  EXPECT_EQ("obstacle", field(end, "reason"));
  int range = std::stoi(field(end, "range"));
  EXPECT_LT(range, OBSTACLE_CM);
  /* a reading every 60 ms: at 16.3 cm/s it stops within 1 cm past the 30 cm line */
  EXPECT_GE(range, OBSTACLE_CM - 2);
  EXPECT_NEAR(80 - OBSTACLE_CM, std::stod(field(end, "cm")), 2.0);
  EXPECT_EQ(0, b.hw.left);
  EXPECT_EQ(0, b.hw.right);
}

TEST(Drive, DoesNotStartIntoAWall) {
  Bench b;
  b.hw.wall_cm = 20;
  b.boot();
  b.run(100); /* the ranger has seen the wall */
  uint16_t seq = b.send("DRIVE 50");
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 1);
  EXPECT_EQ("obstacle", field(end, "reason"));
  EXPECT_LT(b.hw.travelled_cm, 0.1);
}

TEST(Stop, PreemptsARunningMotionAtOnce) {
  for (const char *cmd : {"DRIVE 300", "ALIGN 180", "TURN -300", "MOTORS 200 200 5000", "CAL 5000"}) {
    Bench b;
    b.boot();
    uint16_t seq = b.send(cmd);
    b.run(80);
    EXPECT_TRUE(b.hw.left != 0 || b.hw.right != 0) << cmd;
    b.out.take();
    uint16_t stop = b.send("STOP");
    /* the motors are off before the STOP's reply is even written */
    EXPECT_EQ(0, b.hw.left) << cmd;
    EXPECT_EQ(0, b.hw.right) << cmd;
    auto lines = b.out.take();
    ASSERT_EQ(2u, lines.size()) << cmd;
    EXPECT_EQ(framed("<" + std::to_string(stop) + " OK"), lines[0]);
    EXPECT_EQ("!STOPPED " + std::to_string(seq), lines[1].substr(0, 9 + std::to_string(seq).size()));
    EXPECT_EQ("stop", field(lines[1], "reason"));
    b.run(200);
    EXPECT_EQ(0, b.hw.left);
    EXPECT_TRUE(b.out.take().empty()) << "exactly one end event";
  }
}

TEST(Heartbeat, StopsTheMotorsWhenTheHostGoesQuiet) {
  Bench b;
  b.boot();
  uint16_t seq = b.send("DRIVE 300");
  b.run(HEARTBEAT_DEFAULT_MS - 10);
  EXPECT_EQ(DRIVE_PWM, b.hw.left);
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 50);
  ASSERT_FALSE(end.empty());
  EXPECT_EQ("heartbeat", field(end, "reason"));
  EXPECT_EQ(0, b.hw.left);
  EXPECT_EQ(0, b.hw.right);
  EXPECT_NEAR(HEARTBEAT_DEFAULT_MS, std::stoi(field(end, "ms")), 2);
}

TEST(Heartbeat, IsKeptByAnyChecksummedFrameAndIsConfigurable) {
  Bench b;
  b.boot();
  b.send("HB 1000");
  uint16_t seq = b.send("MOTORS 100 100 10000");
  for (int i = 0; i < 8; ++i) {
    b.run(900);
    b.send("NOSUCH"); /* an error reply, but a good checksum: the host is alive */
  }
  EXPECT_EQ(100, b.hw.left);
  /* noise and bad checksums do not count */
  for (int i = 0; i < 11; ++i) {
    b.send_raw(">1 PING*00\nxyz\n");
    b.run(100);
  }
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 10);
  EXPECT_EQ("heartbeat", field(end, "reason"));
  EXPECT_EQ(0, b.hw.left);
}

TEST(Motors, RunForTheirDurationThenStop) {
  Bench b;
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("MOTORS -120 80 700");
  b.run(10);
  EXPECT_EQ(-120, b.hw.left);
  EXPECT_EQ(80, b.hw.right);
  std::string done = b.run_until("!DONE " + std::to_string(seq), 1000);
  EXPECT_EQ("700", field(done, "ms"));
  EXPECT_EQ(0, b.hw.left);
}

TEST(Busy, ASecondMotionIsRefusedAndTheFirstGoesOn) {
  Bench b;
  b.boot();
  b.send("HB 10000");
  b.send("MOTORS 100 100 3000");
  b.run(10);
  b.out.take();
  uint16_t s = b.send("DRIVE 10");
  auto lines = b.out.take();
  ASSERT_EQ(1u, lines.size());
  EXPECT_EQ(framed("<" + std::to_string(s) + " ERR 8 BUSY"), lines[0]);
  EXPECT_EQ(100, b.hw.left);
}
