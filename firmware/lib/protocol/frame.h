/* frame.h: incoming command frames, `>SEQ CMD [ARG ...]*HH\n` (see firmware/README.md).
 * LineAssembler collects bytes into lines and drops unframed ones; parse_frame checks a line
 * in the documented order and splits it into sequence number, command and arguments. */
#ifndef HARVESTER_FRAME_H
#define HARVESTER_FRAME_H

#include <stdint.h>

#include "board.h"

#define FRAME_MAX_ARGS 4

class LineAssembler {
 public:
  enum Result : uint8_t { NONE, LINE, TOO_LONG };
  LineAssembler() : len_(0), state_(START) {}
  /* One byte in; LINE when line()/length() hold a complete framed line, TOO_LONG when a framed
   * line overflowed (it was discarded up to its '\n'). Lines not starting with '>' never
   * surface. */
  Result feed(uint8_t byte);
  char *line() { return buf_; }
  uint8_t length() const { return len_; }

 private:
  enum State : uint8_t { START, FRAMED, OVERFLOW, SKIP };
  char buf_[FRAME_MAX_LEN + 1];
  uint8_t len_;
  State state_;
};

struct Frame {
  uint16_t seq;
  const char *cmd;
  uint8_t argc; /* arguments present (may exceed FRAME_MAX_ARGS; only that many are kept) */
  const char *args[FRAME_MAX_ARGS];
};

/* Checks and splits a framed line in place (spaces become NULs). Returns 0 or an ERR_* code;
 * *seq_known says whether frame.seq may be echoed in the error reply. */
uint8_t parse_frame(char *line, uint8_t len, Frame &frame, bool *seq_known);

/* Decimal numbers as the protocol writes them: -?[0-9]+(.[0-9]+)?, at most 9 characters. */
bool parse_decimal(const char *s, float *out);
bool parse_integer(const char *s, int32_t *out);

#endif
