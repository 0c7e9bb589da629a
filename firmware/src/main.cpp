/* main.cpp: the Arduino glue. Everything the robot does lives in firmware/lib (Robot); this
 * file only connects it to the Uno's Serial, Wire, EEPROM, motor pins, ranger and watchdog. */
#include <Arduino.h>
#include <EEPROM.h>
#include <Wire.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "board.h"
#include "robot.h"

/* The reset cause, read before anything clears it. */
static uint8_t reset_flags __attribute__((section(".noinit")));
void read_reset_flags() __attribute__((naked, used, section(".init3")));
void read_reset_flags() {
  reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable(); /* a watchdog reset leaves the watchdog running: keep it off until set-up ends */
}

/* The ranger measures in the background: the main loop triggers it every RANGE_PERIOD_MS and
 * a pin-change interrupt on the echo pin times the pulse, so nothing waits for an echo. */
enum RangerState : uint8_t { RANGER_IDLE, RANGER_WAIT_RISE, RANGER_HIGH, RANGER_DONE };
static volatile RangerState ranger_state = RANGER_IDLE;
static volatile uint32_t ranger_rise_us, ranger_width_us;
static uint32_t ranger_trigger_ms;
static uint16_t ranger_latest_cm = RANGE_MAX_CM, ranger_count;

static void ranger_begin() {
  pinMode(PIN_RANGE_TRIGGER, OUTPUT);
  digitalWrite(PIN_RANGE_TRIGGER, LOW);
  pinMode(PIN_RANGE_ECHO, INPUT);
  *digitalPinToPCMSK(PIN_RANGE_ECHO) |= _BV(digitalPinToPCMSKbit(PIN_RANGE_ECHO));
  *digitalPinToPCICR(PIN_RANGE_ECHO) |= _BV(digitalPinToPCICRbit(PIN_RANGE_ECHO));
}

static void ranger_finish(uint16_t cm) {
  ranger_latest_cm = cm;
  ++ranger_count;
  ranger_state = RANGER_IDLE;
}

static void ranger_poll(uint32_t now_ms) {
  RangerState s = ranger_state;
  if (s == RANGER_DONE) {
    noInterrupts();
    uint32_t us = ranger_width_us;
    interrupts();
    uint32_t cm = us / RANGE_US_PER_CM;
    ranger_finish(cm > RANGE_MAX_CM ? RANGE_MAX_CM : (uint16_t)cm);
  } else if (s != RANGER_IDLE && now_ms - ranger_trigger_ms > RANGE_TIMEOUT_MS) {
    ranger_finish(RANGE_MAX_CM); /* no echo: nothing within range */
  }
  if (ranger_state == RANGER_IDLE && now_ms - ranger_trigger_ms >= RANGE_PERIOD_MS) {
    ranger_trigger_ms = now_ms;
    ranger_state = RANGER_WAIT_RISE;
    digitalWrite(PIN_RANGE_TRIGGER, HIGH);
    delayMicroseconds(RANGE_TRIGGER_US);
    digitalWrite(PIN_RANGE_TRIGGER, LOW);
  }
}

/* A2 (the echo) is on port C: PCINT1. */
ISR(PCINT1_vect) {
  bool high = digitalRead(PIN_RANGE_ECHO) == HIGH;
  uint32_t t = micros();
  if (high && ranger_state == RANGER_WAIT_RISE) {
    ranger_rise_us = t;
    ranger_state = RANGER_HIGH;
  } else if (!high && ranger_state == RANGER_HIGH) {
    ranger_width_us = t - ranger_rise_us;
    ranger_state = RANGER_DONE;
  }
}

static const char *reset_causeP() {
  if (reset_flags & _BV(WDRF)) return PSTR("watchdog");
  if (reset_flags & _BV(BORF)) return PSTR("brownout");
  if (reset_flags & _BV(EXTRF)) return PSTR("external");
  if (reset_flags & _BV(PORF)) return PSTR("power");
  return PSTR("unknown");
}

class UnoHardware : public Hardware {
 public:
  uint32_t millis() override { return ::millis(); }

  void set_motors(int16_t left, int16_t right) override {
    drive(PIN_MOTOR_LEFT_PWM, PIN_MOTOR_LEFT_DIR, left);
    drive(PIN_MOTOR_RIGHT_PWM, PIN_MOTOR_RIGHT_DIR, right);
  }

  uint16_t range_cm(uint16_t *count) override {
    *count = ranger_count;
    return ranger_latest_cm;
  }

  void eeprom_read(uint16_t addr, uint8_t *buf, uint8_t n) override {
    for (uint8_t i = 0; i < n; ++i) buf[i] = EEPROM.read(addr + i);
  }

  void eeprom_write(uint16_t addr, const uint8_t *buf, uint8_t n) override {
    for (uint8_t i = 0; i < n; ++i) {
      EEPROM.update(addr + i, buf[i]);
      wdt_reset(); /* each byte written takes 3.4 ms */
    }
  }

  bool write_reg(uint8_t addr, uint8_t reg, uint8_t value) override {
    Wire.beginTransmission(addr);
    Wire.write(reg);
    Wire.write(value);
    return Wire.endTransmission() == 0;
  }

  bool read_regs(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n) override {
    Wire.beginTransmission(addr);
    Wire.write(reg);
    if (Wire.endTransmission() != 0) return false;
    if (Wire.requestFrom(addr, n) != n) return false;
    for (uint8_t i = 0; i < n; ++i) buf[i] = (uint8_t)Wire.read();
    return true;
  }

 private:
  /* The H-bridge is never reversed under load: a wheel that stops keeps its direction pin,
   * and one that reverses gets PWM 0 before its direction pin flips. */
  static void drive(uint8_t pwm_pin, uint8_t dir_pin, int16_t speed) {
    bool forward = speed >= 0;
    uint16_t duty = forward ? speed : -speed;
    if (duty > MOTOR_PWM_MAX) duty = MOTOR_PWM_MAX;
    if (duty == 0) {
      analogWrite(pwm_pin, 0);
      return;
    }
    uint8_t level = forward == (MOTOR_DIR_FORWARD_LEVEL != 0) ? HIGH : LOW;
    if (digitalRead(dir_pin) != level) { /* an output pin reads back the level it drives */
      analogWrite(pwm_pin, 0);
      digitalWrite(dir_pin, level);
    }
    analogWrite(pwm_pin, duty);
  }
};

class SerialSink : public ByteSink {
 public:
  void put(uint8_t byte) override { Serial.write(byte); }
};

static UnoHardware hardware;
static SerialSink serial_sink;
static Robot robot(hardware, serial_sink);

/* Between interrupts the loop has nothing to do: idle until the next one, which is a byte, an
 * echo's edge, or timer 0's tick that advances millis() every 1.024 ms. Idle mode keeps the
 * timers, the UART and the TWI running. Interrupts are off from the check to the SLEEP, and SEI
 * lets the one instruction after it run first, so a byte that came after the check wakes the
 * loop at once instead of a tick later. (It also lets an emulator skip the idle cycles.) */
static void idle_until_interrupt() {
  noInterrupts();
  if (Serial.available() == 0 && ranger_state != RANGER_DONE) {
    sleep_enable();
    interrupts();
    sleep_cpu();
    sleep_disable();
  } else {
    interrupts();
  }
}

void setup() {
  /* Motors off before anything else. */
  pinMode(PIN_MOTOR_LEFT_PWM, OUTPUT);
  pinMode(PIN_MOTOR_RIGHT_PWM, OUTPUT);
  pinMode(PIN_MOTOR_LEFT_DIR, OUTPUT);
  pinMode(PIN_MOTOR_RIGHT_DIR, OUTPUT);
  hardware.set_motors(0, 0);
  ranger_begin();

  Serial.begin(SERIAL_BAUD);
  Wire.begin();
  Wire.setClock(I2C_CLOCK_HZ);
  Wire.setWireTimeout(I2C_TIMEOUT_US, true); /* a stuck bus must not hang the loop */
  wdt_enable(WDTO_250MS);
  set_sleep_mode(SLEEP_MODE_IDLE); /* the loop's idle_until_interrupt() */
  robot.begin(reset_causeP());
}

void loop() {
#ifdef HARVESTER_HANG_AFTER_MS
  /* Test builds only (env uno_watchdog_test): a loop that hangs, for the watchdog to end. */
  if (millis() > HARVESTER_HANG_AFTER_MS && reset_flags == _BV(PORF))
    for (;;) {
    }
#endif
  wdt_reset();
  /* Bytes first, so a STOP is handled before the motion is stepped again. */
  for (int n = Serial.available(); n > 0; --n) robot.feed((uint8_t)Serial.read());
  ranger_poll(millis());
  robot.poll();
  idle_until_interrupt();
}
