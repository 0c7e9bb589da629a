/* writer.h: writes one outgoing frame (reply or event) byte by byte to a sink, keeping its
 * CRC as it goes, so no line buffer is needed (the Uno has 2 KB of RAM). */
#ifndef HARVESTER_WRITER_H
#define HARVESTER_WRITER_H

#include <stdint.h>

class ByteSink {
 public:
  virtual void put(uint8_t byte) = 0;
};

class FrameWriter {
 public:
  explicit FrameWriter(ByteSink &sink) : sink_(sink), crc_(0) {}
  void begin(char prefix);    /* starts a frame: '<' reply, '!' event */
  void ch(char c);
  void text(const char *s);   /* RAM string */
  void textP(const char *s);  /* flash string (PSTR / PROGMEM) */
  void quoted(const char *s); /* "s", with '"' and '*' and non-printables as '\'' */
  void quotedP(const char *s);
  void space() { ch(' '); }
  void u32(uint32_t v);
  void i32(int32_t v);
  void fixed1(float v);       /* one decimal: -12.3 */
  void sci(float v);          /* d.dddddde+XX, 7 significant digits */
  void hex8(uint32_t v);      /* 8 lower-case hex digits */
  void keyP(const char *key); /* " key=" (flash key) */
  void end();                 /* '*', CRC as two upper-case hex digits, '\n' */

 private:
  ByteSink &sink_;
  uint8_t crc_;
  void raw(char c) { sink_.put((uint8_t)c); }
};

#endif
