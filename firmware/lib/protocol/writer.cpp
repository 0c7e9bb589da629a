#include "writer.h"

#include <math.h>

#include "crc8.h"
#include "progmem.h"

static char hex_digit(uint8_t n, char ten) { return (char)(n < 10 ? '0' + n : ten + (n - 10)); }

void FrameWriter::begin(char prefix) {
  crc_ = 0;
  ch(prefix);
}

void FrameWriter::ch(char c) {
  crc_ = crc8_update(crc_, (uint8_t)c);
  raw(c);
}

void FrameWriter::text(const char *s) {
  while (*s) ch(*s++);
}

void FrameWriter::textP(const char *s) {
  for (char c; (c = (char)pgm_read_byte(s)) != 0; ++s) ch(c);
}

static char safe_char(char c) { return (c == '"' || c == '*' || c < 0x20 || c > 0x7e) ? '\'' : c; }

void FrameWriter::quoted(const char *s) {
  ch('"');
  while (*s) ch(safe_char(*s++));
  ch('"');
}

void FrameWriter::quotedP(const char *s) {
  ch('"');
  for (char c; (c = (char)pgm_read_byte(s)) != 0; ++s) ch(safe_char(c));
  ch('"');
}

void FrameWriter::u32(uint32_t v) {
  char buf[11];
  uint8_t n = 0;
  do {
    buf[n++] = (char)('0' + v % 10);
    v /= 10;
  } while (v);
  while (n) ch(buf[--n]);
}

void FrameWriter::i32(int32_t v) {
  if (v < 0) {
    ch('-');
    u32((uint32_t)(-(v + 1)) + 1u);
  } else {
    u32((uint32_t)v);
  }
}

void FrameWriter::fixed1(float v) {
  if (isnan(v)) {
    text("nan");
    return;
  }
  int32_t tenths = (int32_t)lroundf(v * 10.0f);
  if (tenths < 0) {
    ch('-');
    tenths = -tenths;
  }
  u32((uint32_t)(tenths / 10));
  ch('.');
  ch((char)('0' + tenths % 10));
}

void FrameWriter::sci(float v) {
  if (isnan(v) || isinf(v)) {
    text(isnan(v) ? "nan" : (v > 0 ? "inf" : "-inf"));
    return;
  }
  if (v < 0) {
    ch('-');
    v = -v;
  }
  /* Bring v into [1, 10) by powers of ten (no pow/log: they cost flash on the AVR). */
  int exp10 = 0;
  uint32_t mant = 0; /* 7 significant digits */
  if (v != 0.0f) {
    while (v >= 10.0f) {
      v /= 10.0f;
      ++exp10;
    }
    while (v < 1.0f) {
      v *= 10.0f;
      --exp10;
    }
    mant = (uint32_t)lroundf(v * 1e6f);
    if (mant >= 10000000u) { /* 9.9999999 rounded up */
      mant /= 10u;
      ++exp10;
    }
  }
  char digits[7];
  for (int8_t i = 6; i >= 0; --i) {
    digits[i] = (char)('0' + mant % 10);
    mant /= 10;
  }
  ch(digits[0]);
  ch('.');
  for (uint8_t i = 1; i < 7; ++i) ch(digits[i]);
  ch('e');
  ch(exp10 < 0 ? '-' : '+');
  int e = exp10 < 0 ? -exp10 : exp10;
  ch((char)('0' + e / 10));
  ch((char)('0' + e % 10));
}

void FrameWriter::hex8(uint32_t v) {
  for (int shift = 28; shift >= 0; shift -= 4) ch(hex_digit((uint8_t)((v >> shift) & 0xF), 'a'));
}

void FrameWriter::keyP(const char *key) {
  ch(' ');
  textP(key);
  ch('=');
}

void FrameWriter::end() {
  uint8_t crc = crc_;
  raw('*');
  raw(hex_digit(crc >> 4, 'A'));
  raw(hex_digit(crc & 0xF, 'A'));
  raw('\n');
}
