// A tiny Uno sketch that exercises every peripheral the robot harness emulates, so the harness
// can be proven independently of the robot firmware. Plain text commands, one reply line each:
//   PING -> PONG | MOT <left> <right> (signed PWM) -> OK | MAG -> MAG <x> <y> <z> (raw counts)
//   RNG -> RNG <echo microseconds, 0 = timeout> | HID -> HID <3 identification bytes as hex>
//   HANG -> (no reply) spins with the watchdog armed, so the harness sees a watchdog reset
#include <Arduino.h>
#include <Wire.h>
#include <avr/wdt.h>

static const uint8_t PWM_RIGHT = 3, PWM_LEFT = 11, DIR_RIGHT = 12, DIR_LEFT = 13;
static const uint8_t TRIG = A3, ECHO = A2;
static const uint8_t HMC = 0x1E, QMC = 0x0D;
static uint8_t mag = 0;

static bool present(uint8_t addr) {
  Wire.beginTransmission(addr);
  return Wire.endTransmission() == 0;
}

static void writeReg(uint8_t addr, uint8_t reg, uint8_t v) {
  Wire.beginTransmission(addr);
  Wire.write(reg);
  Wire.write(v);
  Wire.endTransmission();
}

static uint8_t readRegs(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n) {
  Wire.beginTransmission(addr);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return 0;
  uint8_t got = Wire.requestFrom(addr, n);
  for (uint8_t i = 0; i < got; i++) buf[i] = Wire.read();
  return got;
}

static void motor(uint8_t pwmPin, uint8_t dirPin, int v) {
  digitalWrite(dirPin, v < 0 ? LOW : HIGH);  // HIGH drives the wheel forward
  analogWrite(pwmPin, constrain(abs(v), 0, 255));
}

void setup() {
  MCUSR = 0;
  wdt_disable();  // a watchdog reset leaves the watchdog armed
  pinMode(PWM_RIGHT, OUTPUT); pinMode(PWM_LEFT, OUTPUT);
  pinMode(DIR_RIGHT, OUTPUT); pinMode(DIR_LEFT, OUTPUT);
  pinMode(TRIG, OUTPUT); pinMode(ECHO, INPUT);
  Serial.begin(115200);
  Wire.begin();
  if (present(HMC)) {
    mag = HMC;
    writeReg(HMC, 0x00, 0x70);  // 8 samples averaged, 15 Hz
    writeReg(HMC, 0x01, 0x20);  // gain 1090 LSB/G
    writeReg(HMC, 0x02, 0x00);  // continuous measurement
  } else if (present(QMC)) {
    mag = QMC;
    writeReg(QMC, 0x0B, 0x01);  // set/reset period, as the datasheet asks
    writeReg(QMC, 0x09, 0x1D);  // OSR 512, 8 G, 200 Hz, continuous
  }
  Serial.print(F("BOOT mag="));
  Serial.println(mag == HMC ? F("hmc") : mag == QMC ? F("qmc") : F("none"));
}

static char line[48];
static uint8_t len = 0;

static void handle() {
  if (!strcmp(line, "PING")) { Serial.println(F("PONG")); return; }
  if (!strncmp(line, "MOT ", 4)) {
    char *end;
    int l = strtol(line + 4, &end, 10), r = strtol(end, 0, 10);
    motor(PWM_LEFT, DIR_LEFT, l);
    motor(PWM_RIGHT, DIR_RIGHT, r);
    Serial.println(F("OK"));
    return;
  }
  if (!strcmp(line, "MAG")) {
    uint8_t b[6];
    int16_t x, y, z;
    if (mag == HMC && readRegs(HMC, 0x03, b, 6) == 6) {  // X, Z, Y; MSB first
      x = (b[0] << 8) | b[1]; z = (b[2] << 8) | b[3]; y = (b[4] << 8) | b[5];
    } else if (mag == QMC && readRegs(QMC, 0x00, b, 6) == 6) {  // X, Y, Z; LSB first
      x = (b[1] << 8) | b[0]; y = (b[3] << 8) | b[2]; z = (b[5] << 8) | b[4];
    } else { Serial.println(F("ERR mag")); return; }
    Serial.print(F("MAG ")); Serial.print(x); Serial.print(' ');
    Serial.print(y); Serial.print(' '); Serial.println(z);
    return;
  }
  if (!strcmp(line, "HID")) {
    uint8_t b[3] = {0, 0, 0};
    if (mag == HMC) readRegs(HMC, 0x0A, b, 3);
    else if (mag == QMC) readRegs(QMC, 0x0D, b, 1);
    Serial.print(F("HID"));
    for (uint8_t i = 0; i < 3; i++) { Serial.print(' '); Serial.print(b[i], HEX); }
    Serial.println();
    return;
  }
  if (!strcmp(line, "RNG")) {
    digitalWrite(TRIG, LOW); delayMicroseconds(2);
    digitalWrite(TRIG, HIGH); delayMicroseconds(10);
    digitalWrite(TRIG, LOW);
    unsigned long us = pulseIn(ECHO, HIGH, 25000UL);
    Serial.print(F("RNG ")); Serial.println(us);
    return;
  }
  if (!strcmp(line, "HANG")) {
    wdt_enable(WDTO_250MS);
    for (;;) {}
  }
  Serial.println(F("ERR unknown"));
}

void loop() {
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\r') continue;
    if (c == '\n') { line[len] = 0; handle(); len = 0; continue; }
    if (len < sizeof(line) - 1) line[len++] = c;
  }
}
