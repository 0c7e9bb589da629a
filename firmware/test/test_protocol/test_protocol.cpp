/* The protocol: checksum, framing, number parsing, the writer, and the shared vectors in
 * firmware/protocol/vectors.txt run through a freshly booted robot. */
#include <gtest/gtest.h>

#include <fstream>
#include <random>
#include <sstream>

#include "../fake_robot.h"
#include "error_codes.h"
#include "frame.h"

TEST(Crc8, MatchesTheSmbusCheckValue) {
  EXPECT_EQ(0xF4, crc8("123456789", 9));
  EXPECT_EQ(0x00, crc8("", 0));
}

TEST(Numbers, ParsesTheProtocolsDecimals) {
  float v;
  ASSERT_TRUE(parse_decimal("12.5", &v));
  EXPECT_FLOAT_EQ(12.5f, v);
  ASSERT_TRUE(parse_decimal("-0.25", &v));
  EXPECT_FLOAT_EQ(-0.25f, v);
  ASSERT_TRUE(parse_decimal("359.9", &v));
  EXPECT_NEAR(359.9f, v, 1e-4);
  for (const char *bad : {"", "-", ".5", "5.", "1e2", "+1", "1.2.3", "12a", "1234567890", " 1"})
    EXPECT_FALSE(parse_decimal(bad, &v)) << bad;
  int32_t i;
  ASSERT_TRUE(parse_integer("-255", &i));
  EXPECT_EQ(-255, i);
  ASSERT_TRUE(parse_integer("999999999", &i));
  EXPECT_EQ(999999999, i);
  EXPECT_FALSE(parse_integer("1.0", &i));
  EXPECT_FALSE(parse_integer("--1", &i));
}

TEST(Writer, FormatsNumbers) {
  LineSink sink;
  FrameWriter w(sink);
  w.begin('<');
  w.fixed1(359.94f); w.space(); w.fixed1(-0.05f); w.space(); w.fixed1(12.0f); w.space();
  w.sci(0.1f); w.space(); w.sci(10.0f); w.space(); w.sci(0.0f); w.space(); w.sci(-1.5e-5f);
  w.space(); w.sci(9.9999999f); w.space(); w.i32(-2147483647 - 1); w.space(); w.hex8(0xde0e8d7a);
  w.space(); w.quoted("a\"b*c");
  w.end();
  ASSERT_EQ(1u, sink.lines.size());
  EXPECT_TRUE(crc_ok(sink.lines[0]));
  EXPECT_EQ("<359.9 -0.1 12.0 1.000000e-01 1.000000e+01 0.000000e+00 -1.500000e-05 1.000000e+01 "
            "-2147483648 de0e8d7a \"a'b'c\"",
            body_of(sink.lines[0]));
}

TEST(Writer, ScientificKeepsSevenDigitsAcrossMagnitudes) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> expo(-30, 30), mant(1, 10);
  for (int i = 0; i < 2000; ++i) {
    float v = (float)(mant(rng) * pow(10, (int)expo(rng)));
    LineSink sink;
    FrameWriter w(sink);
    w.begin('!');
    w.sci(v);
    w.end();
    double back = strtod(body_of(sink.lines[0]).c_str() + 1, nullptr);
    EXPECT_NEAR(1.0, back / v, 2e-6) << body_of(sink.lines[0]) << " for " << v;
  }
}

TEST(LineAssembler, DropsUnframedLinesAndFlagsOverlongOnes) {
  LineAssembler a;
  std::string noise = "hello\n\x00\xff>1 PING\n";
  for (char c : noise) EXPECT_EQ(LineAssembler::NONE, a.feed((uint8_t)c));
  std::string ok = ">2 PING*00\r\n";
  LineAssembler::Result last = LineAssembler::NONE;
  for (char c : ok) last = a.feed((uint8_t)c);
  EXPECT_EQ(LineAssembler::LINE, last);
  EXPECT_EQ(std::string(">2 PING*00"), std::string(a.line(), a.length()));
  std::string lng = ">" + std::string(100, '7') + "\n";
  for (char c : lng) last = a.feed((uint8_t)c);
  EXPECT_EQ(LineAssembler::TOO_LONG, last);
  /* the next line is whole again */
  for (char c : ok) last = a.feed((uint8_t)c);
  EXPECT_EQ(LineAssembler::LINE, last);
}

/* --- the shared vectors --- */

struct Vector {
  int lineno;
  std::string direction, line, meaning, reply;
};

static std::string unescape(const std::string &s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '\\' && i + 1 < s.size() && s[i + 1] == '\\') {
      out += '\\';
      ++i;
    } else if (s[i] == '\\' && i + 3 < s.size() && s[i + 1] == 'x') {
      out += (char)std::stoi(s.substr(i + 2, 2), nullptr, 16);
      i += 3;
    } else {
      out += s[i];
    }
  }
  return out;
}

static std::vector<std::string> split(const std::string &s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::istringstream in(s);
  while (std::getline(in, cur, sep)) out.push_back(cur);
  return out;
}

static std::vector<Vector> load_vectors() {
  std::ifstream in(HARVESTER_PROTOCOL_DIR "/vectors.txt");
  EXPECT_TRUE(in.good()) << "cannot open " HARVESTER_PROTOCOL_DIR "/vectors.txt";
  std::vector<Vector> out;
  std::string text;
  for (int n = 1; std::getline(in, text); ++n) {
    if (text.empty() || text[0] == '#') continue;
    auto f = split(text, '\t');
    /* Sequences over time (commands, replies, events) run against the stand-in and the Uno
     * image in the emulator: tests/robot/test_conformance.py. */
    if (!f.empty() && f[0] == "sequence") continue;
    EXPECT_TRUE(f.size() == 3 || f.size() == 4) << "vectors.txt:" << n;
    if (f.size() < 3) continue;
    out.push_back({n, f[0], unescape(f[1]), f[2], f.size() > 3 ? unescape(f[3]) : ""});
  }
  return out;
}

TEST(Vectors, FileHoldsBothDirectionsAndEveryErrorCode) {
  auto vs = load_vectors();
  ASSERT_GT(vs.size(), 50u);
  std::set<std::string> codes;
  for (auto &v : vs) {
    if (v.direction == "to_robot" && v.meaning.rfind("error ", 0) == 0) codes.insert(split(v.meaning, ' ')[1]);
  }
  /* 8 BUSY, 9 NO_COMPASS and 10 SENSOR_FAILED depend on state; the robot tests cover them. */
  for (const char *c : {"1", "2", "3", "4", "5", "6", "7"}) EXPECT_TRUE(codes.count(c)) << c;
}

TEST(Vectors, CommandsGetTheirMeaningAndExactReply) {
  int checked = 0;
  for (auto &v : load_vectors()) {
    if (v.direction != "to_robot") continue;
    SCOPED_TRACE("vectors.txt:" + std::to_string(v.lineno) + " " + v.meaning);
    Bench b;
    b.boot();
    b.out.take();
    b.send_raw(v.line + "\n");
    auto replies = b.out.take();
    auto m = split(v.meaning, ' ');
    if (m[0] == "drop") {
      EXPECT_TRUE(replies.empty());
      continue;
    }
    ASSERT_EQ(1u, replies.size()) << "exactly one reply";
    const std::string &r = replies[0];
    EXPECT_TRUE(crc_ok(r)) << r;
    if (m[0] == "ok") {
      EXPECT_EQ("<" + m[1] + " OK", body_of(r).substr(0, m[1].size() + 4)) << r;
      /* and the frame splits into the listed command and arguments */
      std::string line = v.line;
      while (!line.empty() && line.back() == '\r') line.pop_back();
      std::vector<char> buf(line.begin(), line.end());
      buf.push_back(0);
      Frame f;
      bool seq_known;
      ASSERT_EQ(0, parse_frame(buf.data(), (uint8_t)line.size(), f, &seq_known));
      EXPECT_EQ(std::stoi(m[1]), f.seq);
      EXPECT_EQ(m[2], f.cmd);
      ASSERT_EQ(m.size() - 3, f.argc);
      for (size_t i = 3; i < m.size(); ++i) EXPECT_EQ(m[i], f.args[i - 3]);
    } else {
      ASSERT_EQ("error", m[0]);
      std::string want = "<" + m[2] + " ERR " + m[1] + " ";
      EXPECT_EQ(want, body_of(r).substr(0, want.size())) << r;
      /* no error ever moves a motor */
      b.run(50);
      EXPECT_EQ(0, b.hw.moving_writes);
    }
    if (!v.reply.empty()) {
      EXPECT_EQ(v.reply, r);
    }
    ++checked;
  }
  EXPECT_GT(checked, 50);
}

TEST(Vectors, RobotLinesCarryTheirChecksumAndKind) {
  int checked = 0;
  for (auto &v : load_vectors()) {
    if (v.direction != "from_robot") continue;
    SCOPED_TRACE("vectors.txt:" + std::to_string(v.lineno));
    auto m = split(v.meaning, ' ');
    if (m[0] == "corrupt") {
      EXPECT_FALSE(crc_ok(v.line));
    } else {
      EXPECT_TRUE(crc_ok(v.line));
      std::string body = body_of(v.line);
      if (m[0] == "reply") {
        EXPECT_EQ('<', body[0]);
        std::vector<std::string> want(m.begin() + 1, m.end());
        for (auto &w : want) if (w == "ok") w = "OK"; else if (w == "err") w = "ERR";
        std::string joined;
        for (auto &w : want) joined += (joined.empty() ? "" : " ") + w;
        EXPECT_EQ(joined, body.substr(1));
      } else {
        ASSERT_EQ("event", m[0]);
        std::string joined;
        for (size_t i = 1; i < m.size(); ++i) joined += (joined.empty() ? "" : " ") + m[i];
        EXPECT_EQ("!" + joined, body);
      }
    }
    ++checked;
  }
  EXPECT_GT(checked, 10);
}

TEST(Vectors, TheFirmwareWritesTheBootBannerAsListed) {
  /* the vectors' banner is the one this build prints with an HMC5883L and no calibration */
  Bench b;
  b.boot();
  auto lines = b.out.take();
  ASSERT_EQ(1u, lines.size());
  bool found = false;
  for (auto &v : load_vectors())
    if (v.direction == "from_robot" && v.meaning.rfind("event BOOT", 0) == 0) found = found || v.line == lines[0];
  EXPECT_TRUE(found) << lines[0];
}
