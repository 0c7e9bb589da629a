#include "frame.h"

#include <string.h>

#include "crc8.h"
#include "error_codes.h"

LineAssembler::Result LineAssembler::feed(uint8_t byte) {
  if (byte == '\r') return NONE; /* ignored anywhere, so CRLF hosts work */
  if (byte == '\n') {
    State was = state_;
    state_ = START;
    if (was == FRAMED) {
      buf_[len_] = 0;
      return LINE;
    }
    return was == OVERFLOW ? TOO_LONG : NONE;
  }
  switch (state_) {
    case START:
      if (byte != '>') {
        state_ = SKIP;
        return NONE;
      }
      len_ = 0;
      state_ = FRAMED;
      /* store the '>' as the line's first byte */
      // fall through
    case FRAMED:
      if (len_ >= FRAME_MAX_LEN) {
        state_ = OVERFLOW;
        return NONE;
      }
      buf_[len_++] = (char)byte;
      return NONE;
    case OVERFLOW:
    case SKIP:
      return NONE;
  }
  return NONE;
}

static int8_t hex_value(char c) {
  if (c >= '0' && c <= '9') return (int8_t)(c - '0');
  if (c >= 'A' && c <= 'F') return (int8_t)(c - 'A' + 10);
  if (c >= 'a' && c <= 'f') return (int8_t)(c - 'a' + 10);
  return -1;
}

uint8_t parse_frame(char *line, uint8_t len, Frame &frame, bool *seq_known) {
  *seq_known = false;
  frame.cmd = 0;
  frame.argc = 0;
  for (uint8_t i = 0; i < len; ++i) {
    if ((uint8_t)line[i] < 0x20 || (uint8_t)line[i] > 0x7e) return ERR_BAD_FRAME;
  }
  if (len < 4 || line[len - 3] != '*') return ERR_BAD_FRAME;
  int8_t hi = hex_value(line[len - 2]), lo = hex_value(line[len - 1]);
  if (hi < 0 || lo < 0) return ERR_BAD_FRAME;
  uint8_t body_len = (uint8_t)(len - 3);
  if (crc8(line, body_len) != (uint8_t)((hi << 4) | lo)) return ERR_BAD_CHECKSUM;
  line[body_len] = 0;

  /* Split the body after the '>' into space-separated tokens. */
  const char *tokens[2 + FRAME_MAX_ARGS];
  uint8_t ntok = 0;
  for (char *p = line + 1; *p;) {
    while (*p == ' ') *p++ = 0;
    if (!*p) break;
    if (ntok < sizeof tokens / sizeof tokens[0]) tokens[ntok] = p;
    ++ntok;
    while (*p && *p != ' ') ++p;
  }
  if (ntok == 0) return ERR_BAD_SEQ;
  const char *s = tokens[0];
  uint8_t digits = (uint8_t)strlen(s);
  if (digits > 5) return ERR_BAD_SEQ;
  uint32_t seq = 0;
  for (uint8_t i = 0; i < digits; ++i) {
    if (s[i] < '0' || s[i] > '9') return ERR_BAD_SEQ;
    seq = seq * 10 + (uint32_t)(s[i] - '0');
  }
  if (seq > 65535u) return ERR_BAD_SEQ;
  frame.seq = (uint16_t)seq;
  *seq_known = true;
  if (ntok < 2) return ERR_UNKNOWN_COMMAND;
  frame.cmd = tokens[1];
  frame.argc = (uint8_t)(ntok - 2);
  for (uint8_t i = 0; i < FRAME_MAX_ARGS && i + 2u < ntok; ++i) frame.args[i] = tokens[i + 2];
  return 0;
}

/* Shared by both parsers: sign, integer digits, optional fraction. */
static bool scan_number(const char *s, bool allow_fraction, bool *negative, uint32_t *int_part,
                        uint32_t *frac, uint32_t *frac_scale) {
  uint8_t n = (uint8_t)strnlen(s, 10);
  if (n == 0 || n > 9) return false;
  *negative = (*s == '-');
  if (*negative) ++s;
  *int_part = 0;
  *frac = 0;
  *frac_scale = 1;
  const char *start = s;
  while (*s >= '0' && *s <= '9') *int_part = *int_part * 10 + (uint32_t)(*s++ - '0');
  if (s == start) return false;
  if (*s == '.') {
    if (!allow_fraction) return false;
    const char *fstart = ++s;
    while (*s >= '0' && *s <= '9') {
      *frac = *frac * 10 + (uint32_t)(*s++ - '0');
      *frac_scale *= 10;
    }
    if (s == fstart) return false;
  }
  return *s == 0;
}

bool parse_decimal(const char *s, float *out) {
  bool neg;
  uint32_t ip, fp, scale;
  if (!scan_number(s, true, &neg, &ip, &fp, &scale)) return false;
  float v = (float)ip + (float)fp / (float)scale;
  *out = neg ? -v : v;
  return true;
}

bool parse_integer(const char *s, int32_t *out) {
  bool neg;
  uint32_t ip, fp, scale;
  if (!scan_number(s, false, &neg, &ip, &fp, &scale)) return false;
  *out = neg ? -(int32_t)ip : (int32_t)ip;
  return true;
}
