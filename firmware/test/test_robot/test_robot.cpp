/* The robot as a whole: boot banner, identity, calibration kept in EEPROM across a reboot,
 * fallbacks, sensor commands, and random input that must never move a motor. */
#include <gtest/gtest.h>

#include <random>

#include "../fake_robot.h"
#include "cpfa_params.h"
#include "error_codes.h"

TEST(Boot, MotorsOffThenBannerWithVersionsChipAndHash) {
  Bench b;
  b.hw.left = 77; /* whatever the pins held before */
  b.boot();
  EXPECT_EQ(0, b.hw.left);
  auto lines = b.out.take();
  ASSERT_EQ(1u, lines.size());
  EXPECT_TRUE(crc_ok(lines[0]));
  EXPECT_EQ(0u, lines[0].rfind("!BOOT ", 0));
  EXPECT_EQ(FIRMWARE_VERSION, field(lines[0], "fw"));
  EXPECT_EQ(std::to_string(PROTOCOL_VERSION), field(lines[0], "proto"));
  EXPECT_EQ("HMC5883L", field(lines[0], "mag"));
  EXPECT_EQ(CPFA_PARAMS_HASH, field(lines[0], "hash"));
  EXPECT_EQ("none", field(lines[0], "cal"));
  EXPECT_EQ("power", field(lines[0], "reset"));
}

TEST(Boot, NamesTheChipFound) {
  for (auto [chip, name] : {std::pair{MAG_QMC5883L, "QMC5883L"}, std::pair{MAG_NONE, "none"}}) {
    Bench b;
    b.hw.chip = chip;
    b.boot();
    EXPECT_EQ(name, field(b.out.take()[0], "mag"));
  }
}

TEST(Params, ReportsTheSevenParametersConditionsAndHash) {
  Bench b;
  b.boot();
  b.out.take();
  b.send("PARAMS");
  auto lines = b.out.take();
  ASSERT_EQ(1u, lines.size());
  const std::string &r = lines[0];
  EXPECT_TRUE(crc_ok(r));
  const std::pair<const char *, float> want[] = {
      {"p_s", CPFA_PROBABILITY_SWITCH_TO_SEARCH}, {"p_r", CPFA_PROBABILITY_RETURN_TO_NEST},
      {"omega", CPFA_UNINFORMED_SEARCH_VARIATION}, {"lambda_id", CPFA_RATE_INFORMED_SEARCH_DECAY},
      {"lambda_sf", CPFA_RATE_SITE_FIDELITY}, {"lambda_lp", CPFA_RATE_LAYING_PHEROMONE},
      {"lambda_pd", CPFA_RATE_PHEROMONE_DECAY}};
  for (auto &[key, value] : want) {
    ASSERT_FALSE(field(r, key).empty()) << key;
    EXPECT_NEAR(value, std::stod(field(r, key)), 1e-6 * fabs(value) + 1e-30) << key;
  }
  EXPECT_EQ(CPFA_PARAMS_HASH, field(r, "hash"));
  EXPECT_EQ(std::to_string(CPFA_EVOLVED_ROBOTS), field(r, "robots"));
  EXPECT_NE(std::string::npos, r.find(" error=\"" CPFA_EVOLVED_ERROR "\""));
  EXPECT_NE(std::string::npos, r.find(" distribution=\""));
  EXPECT_NE(std::string::npos, r.find(" information=\"" CPFA_EVOLVED_INFORMATION "\""));
  EXPECT_EQ(std::to_string(CPFA_EVOLVED_SEED), field(r, "seed"));
}

TEST(Calibration, SpinsSavesAndIsUsedAfterAReboot) {
  Bench b;
  b.hw.iron_x = 150;
  b.hw.iron_y = -90;
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("CAL 8000"); /* more than one turn at 65 deg/s */
  std::string done = b.run_until("!DONE " + std::to_string(seq), 9000);
  ASSERT_FALSE(done.empty());
  EXPECT_NEAR(150, std::stoi(field(done, "ox")), 3);
  EXPECT_NEAR(-90, std::stoi(field(done, "oy")), 3);
  EXPECT_EQ(0, b.hw.left);

  Bench again; /* a reboot: same EEPROM, same iron */
  memcpy(again.hw.eeprom, b.hw.eeprom, sizeof again.hw.eeprom);
  again.hw.iron_x = 150;
  again.hw.iron_y = -90;
  again.hw.heading = 250;
  again.boot();
  EXPECT_EQ("ok", field(again.out.take()[0], "cal"));
  again.send("HEADING");
  auto r = again.out.take()[0];
  EXPECT_NEAR(250.0, std::stod(body_of(r).substr(body_of(r).rfind(' ') + 1)), 1.0) << r;
}

TEST(Calibration, ADamagedRecordFallsBackToNoneAndSaysSo) {
  Bench b;
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("CAL 3000");
  ASSERT_FALSE(b.run_until("!DONE " + std::to_string(seq), 4000).empty());
  Bench again;
  memcpy(again.hw.eeprom, b.hw.eeprom, sizeof again.hw.eeprom);
  again.hw.eeprom[CAL_EEPROM_ADDR + 5] ^= 1;
  again.boot();
  EXPECT_EQ("bad", field(again.out.take()[0], "cal"));
  again.send("INFO");
  EXPECT_EQ("bad", field(again.out.take()[0], "cal"));
  /* a record written for the other chip is not used either */
  Bench other;
  memcpy(other.hw.eeprom, b.hw.eeprom, sizeof other.hw.eeprom);
  other.hw.chip = MAG_QMC5883L;
  other.boot();
  EXPECT_EQ("bad", field(other.out.take()[0], "cal"));
}

TEST(Calibration, WithoutAFieldChangeIsRefused) {
  Bench b;
  b.hw.deadband = 1000; /* stuck: the field never changes */
  b.boot();
  b.send("HB 10000");
  uint16_t seq = b.send("CAL 2000");
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 3000);
  EXPECT_EQ("spread", field(end, "reason"));
  EXPECT_EQ(0xFF, b.hw.eeprom[CAL_EEPROM_ADDR]) << "nothing stored";
}

TEST(Sensors, NoCompassMeansErrorsNotMotion) {
  Bench b;
  b.hw.chip = MAG_NONE;
  b.boot();
  b.out.take();
  for (const char *cmd : {"HEADING", "MAG", "ALIGN 10", "TURN 10", "CAL 3000"}) {
    uint16_t s = b.send(cmd);
    auto lines = b.out.take();
    ASSERT_EQ(1u, lines.size());
    EXPECT_EQ(framed("<" + std::to_string(s) + " ERR 9 NO_COMPASS"), lines[0]) << cmd;
  }
  EXPECT_EQ(0, b.hw.moving_writes);
  /* but it can still drive, straight */
  b.send("DRIVE 10");
  b.run(5);
  EXPECT_EQ(DRIVE_PWM, b.hw.left);
}

TEST(Sensors, ACompassThatStopsAnsweringEndsTheAlign) {
  Bench b;
  b.boot();
  b.hw.mag_fails = true;
  b.out.take();
  uint16_t h = b.send("HEADING");
  EXPECT_EQ(framed("<" + std::to_string(h) + " ERR 10 SENSOR_FAILED"), b.out.take()[0]);
  uint16_t seq = b.send("ALIGN 90");
  std::string end = b.run_until("!STOPPED " + std::to_string(seq), 200);
  EXPECT_EQ("sensor", field(end, "reason"));
  EXPECT_EQ(0, b.hw.left);
}

static double heading_reply(const std::string &line) {
  std::string b = body_of(line);
  return std::stod(b.substr(b.rfind(' ') + 1));
}

TEST(Sensors, ACompassThatComesBackIsSetUpAgain) {
  for (MagChip chip : {MAG_HMC5883L, MAG_QMC5883L}) {
    Bench b;
    b.hw.chip = chip;
    b.hw.heading = 30;
    b.boot();
    b.run(20);
    b.out.take();
    b.send("HEADING");
    EXPECT_NEAR(30.0, heading_reply(b.out.take()[0]), 1.0) << chip;
    b.hw.mag_fails = true; /* unplugged */
    uint16_t h = b.send("HEADING");
    EXPECT_EQ(framed("<" + std::to_string(h) + " ERR 10 SENSOR_FAILED"), b.out.take()[0]);
    b.run(200);
    b.hw.mag_fails = false; /* plugged back in: power-on registers, not measuring */
    b.hw.mag_power_on();
    for (double heading : {90.0, 200.0}) {
      b.hw.heading = heading;
      b.run(200);
      b.send("HEADING");
      auto r = b.out.take()[0];
      ASSERT_EQ(std::string::npos, r.find("ERR")) << chip << ": " << r;
      EXPECT_NEAR(heading, heading_reply(r), 1.0) << chip << ": " << r;
    }
    EXPECT_EQ(2, b.hw.mag_setups) << "set up at boot and once more when it came back";
  }
}

TEST(Sensors, RangeAndStatus) {
  Bench b;
  b.hw.wall_cm = 123.4;
  b.boot();
  b.out.take();
  uint16_t s = b.send("RANGE");
  EXPECT_EQ(framed("<" + std::to_string(s) + " OK 300"), b.out.take()[0]) << "no reading yet";
  b.run(RANGE_PERIOD_MS);
  s = b.send("RANGE");
  EXPECT_EQ(framed("<" + std::to_string(s) + " OK 123"), b.out.take()[0]);
  b.send("HB 700");
  b.out.take();
  b.run(1234);
  b.send("FLY");
  b.out.take();
  b.send("STATUS");
  auto st = b.out.take()[0];
  EXPECT_EQ("IDLE", field(st, "state"));
  EXPECT_EQ(std::to_string(b.hw.now), field(st, "uptime"));
  EXPECT_EQ(std::to_string(ERR_UNKNOWN_COMMAND), field(st, "err"));
  EXPECT_EQ("700", field(st, "hb"));
  EXPECT_EQ("0", field(st, "left"));
}

TEST(Noise, RandomAndMalformedInputNeverMovesAMotor) {
  std::mt19937 rng(20240611);
  std::uniform_int_distribution<int> byte(0, 255), len(0, 80), kind(0, 5);
  const char *cmds[] = {"DRIVE", "ALIGN", "TURN", "MOTORS", "CAL", "PING", "STOP", "HB"};
  Bench b;
  b.boot();
  b.out.take();
  int framed_lines = 0, replies = 0;
  for (int i = 0; i < 10000; ++i) {
    std::string line;
    switch (kind(rng)) {
      case 0: /* binary noise */
        for (int n = len(rng); n > 0; --n) line += (char)byte(rng);
        break;
      case 1: /* a motion command with a corrupted checksum */
        line = framed(">" + std::to_string(i) + " " + cmds[byte(rng) % 5] + " 100");
        line[line.size() - 1] = line[line.size() - 1] == '0' ? '1' : '0';
        break;
      case 2: /* a motion command with arguments out of range or malformed */
        line = framed(">" + std::to_string(i) + " " + cmds[byte(rng) % 5] + " " +
                      (byte(rng) % 2 ? "-9999" : "1e5"));
        break;
      case 3: /* a motion command with a byte flipped after framing */
        line = framed(">" + std::to_string(i) + " MOTORS 200 200 1000");
        line[1 + byte(rng) % (line.size() - 4)] ^= (char)(1 << (byte(rng) % 7));
        break;
      case 4: /* overlong framed lines */
        line = ">" + std::string(49 + len(rng), 'A' + byte(rng) % 26);
        break;
      default: /* printable garbage after a '>' */
        line = ">";
        for (int n = len(rng) % 40; n > 0; --n) line += (char)(0x20 + byte(rng) % 95);
        break;
    }
    /* the test needs its lines intact: strip newlines out of the noise */
    for (auto &c : line) if (c == '\n') c = ' ';
    bool is_framed = !line.empty() && line[0] == '>';
    /* (CRC-8 catches every single-bit error, so not even case 3 may ever act) */
    framed_lines += is_framed;
    b.send_raw(line + "\n");
    b.run(1);
    auto out = b.out.take();
    for (auto &l : out) {
      ASSERT_TRUE(crc_ok(l)) << l;
      if (l[0] == '<') ++replies;
    }
    ASSERT_EQ(is_framed ? 1u : 0u, out.size()) << "line " << i << ": " << line;
    EXPECT_EQ(0, b.hw.moving_writes) << "line " << i << ": " << line;
  }
  EXPECT_EQ(framed_lines, replies);
  EXPECT_GT(framed_lines, 5000);
}
