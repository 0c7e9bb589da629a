/* progmem.h: flash-resident strings on the AVR, plain memory on the desktop. */
#ifndef HARVESTER_PROGMEM_H
#define HARVESTER_PROGMEM_H

#ifdef __AVR__
#include <avr/pgmspace.h>
#else
#include <string.h>
#define PROGMEM
#define PSTR(s) (s)
#define pgm_read_byte(p) (*(const unsigned char *)(p))
#define strcmp_P(a, b) strcmp((a), (b))
#define strlen_P(a) strlen(a)
#define memcpy_P(d, s, n) memcpy((d), (s), (n))
#define pgm_read_float(p) (*(const float *)(p))
#endif

#endif
