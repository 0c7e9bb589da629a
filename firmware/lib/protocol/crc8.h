/* crc8.h: the protocol's checksum, CRC-8/SMBUS (poly 0x07, init 0, no reflection, no xorout). */
#ifndef HARVESTER_CRC8_H
#define HARVESTER_CRC8_H

#include <stddef.h>
#include <stdint.h>

static inline uint8_t crc8_update(uint8_t crc, uint8_t byte) {
  crc ^= byte;
  for (uint8_t i = 0; i < 8; ++i) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
  return crc;
}

static inline uint8_t crc8(const void *data, size_t len) {
  const uint8_t *p = (const uint8_t *)data;
  uint8_t crc = 0;
  while (len--) crc = crc8_update(crc, *p++);
  return crc;
}

#endif
