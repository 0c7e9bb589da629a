/*
 * robot_sim: runs an Arduino Uno firmware image in simavr inside an emulated iAnt robot.
 *
 * The robot (spec section 6): an Ardumoto shield (PWM 3 right, 11 left; direction 12 right,
 * 13 left) driving a differential-drive model with wheel inertia and a PWM deadband; an
 * HMC5883L (0x1E) or QMC5883L (0x0D) magnetometer on TWI reporting the model's heading, with an
 * optional hard-iron offset; an SRF05/HC-SR04 ranger (trigger A3, echo A2) seeing a flat wall.
 *
 * The firmware's serial port is a raw pseudo-terminal whose path is announced on the control
 * channel.  The control channel is this process's stdin (commands, one per line) and stdout
 * (one JSON line per command); simavr's own chatter is sent to stderr.  The process exits when
 * stdin closes, so a test runner that dies cannot leave a simulator spinning.
 *
 * Control commands:
 *   state                   pose, odometer, motor duties, resets, serial counters (JSON)
 *   wait <sim-seconds> [<n>] reply once the simulated clock has advanced that far; with n (the
 *                           bytes a stepped host has written to the pty in all), first take
 *                           every one of them off the pty, so a line written before a wait is on
 *                           the wire in that wait whatever the kernel's pty delivery lags
 *   wall <cm> | wall none   put a wall <cm> ahead of the ranger, square to the current heading
 *   heading <deg>           turn the model to a compass heading (degrees clockwise from north)
 *   pose <x> <y> <deg>      place the model (cm, cm, degrees) and zero the odometer
 *   offset <x> <y>          hard-iron offset in milligauss, in the sensor's X/Y frame
 *   events <n>              motor changes with sequence number >= n: [seq, t, left, right]
 *   rxlines <n>             simulated times at which the n-th and later host lines ended
 *   reset                   press the reset button (an external reset, not counted in resets)
 *   mag off | mag on        unplug the magnetometer / plug it back in (power-on registers)
 *   twi stuck | twi ok      wedge the I2C bus (no transfer step ever completes) / free it
 *   eeprom <addr> [<value>] read, or write then read, one EEPROM byte
 *   go                      release the MCU from reset (with --hold: the host opens the port
 *                           first and then sees the boot banner, as an Uno resets on open)
 *   quit
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_core.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_time.h>
#include <sim_cycle_timers.h>
#include <avr_extint.h>
#include <avr_eeprom.h>
#include <avr_ioport.h>
#include <avr_twi.h>
#include <avr_uart.h>

/* ATmega328P data-space addresses of the registers the robot's hardware is wired to. */
enum {
	R_PINB = 0x23, R_DDRB = 0x24, R_PORTB = 0x25,
	R_DDRC = 0x27, R_PORTC = 0x28,
	R_DDRD = 0x2A, R_PORTD = 0x2B,
	R_TCCR2A = 0xB0, R_TCCR2B = 0xB1, R_OCR2A = 0xB3, R_OCR2B = 0xB4,
	R_TWCR = 0xBC,
	R_UCSR0B = 0xC1, R_UCSR0C = 0xC2, R_UBRR0L = 0xC4, R_UBRR0H = 0xC5, R_UCSR0A = 0xC0,
};

#define PI 3.14159265358979323846
#define MODEL_STEP_US 1000            /* the robot model integrates every simulated ms */
#define STICTION_CM_S 0.3             /* an unpowered wheel slower than this stops */
/* --speed R: over any stretch of wall time W the simulated clock advances at most
 * R x (W + THROTTLE_SLACK_S + THROTTLE_QUANTUM_S). A simulation that fell behind (a busy
 * machine, a stall) makes up at most THROTTLE_SLACK_S of it and then runs on at R from where
 * it is, so it never bursts ahead of a host that keeps a heartbeat by the wall clock. */
#define THROTTLE_SLACK_S 0.02
#define THROTTLE_QUANTUM_S 0.002           /* how far ahead it runs before it sleeps */

/* ---------------------------------------------------------------- options and model state */

static struct {
	const char *elf;
	const char *mcu;
	uint32_t freq;
	int mag;                   /* 0 none, 1 HMC5883L, 2 QMC5883L */
	double field_mg;           /* horizontal earth field, milligauss */
	double field_z_mg;         /* vertical component (points down in the north) */
	double offset_x, offset_y; /* hard-iron offset, milligauss, sensor frame */
	double speed;              /* max simulated seconds per wall second, 0 = unlimited */
	double vmax;               /* cm/s at PWM 255 */
	double deadband;           /* PWM below which a wheel does not turn */
	double tau;                /* wheel speed time constant, s */
	double track;              /* wheel separation, cm */
	double bias;               /* left wheel is (1+bias) as strong as the right one */
	int dir_forward_level;     /* direction pin level that drives a wheel forward */
	double wall_cm;            /* initial wall distance, < 0 = none */
	double heading;            /* initial heading, degrees */
	const char *link;          /* optional symlink to the pty */
	int hold;                  /* MCU held in reset until "go" */
	int stepped;               /* the MCU runs only while a "wait" is pending (a host's clock) */
} opt = {
	.mcu = "atmega328p", .freq = 16000000, .mag = 1, .field_mg = 250, .field_z_mg = 420,
	.vmax = 16.3, .deadband = 30, .tau = 0.08, .track = 14.0, .bias = 0.02,
	.dir_forward_level = 1, .wall_cm = -1, .heading = 0,
};

static avr_t *avr;

static struct {
	double x, y, theta;         /* cm, cm, radians clockwise from north (+y) */
	double v_left, v_right;     /* wheel ground speeds, cm/s */
	double odometer;            /* path length of the centre, cm */
	double turned;              /* rotation so far, radians, clockwise positive */
	int duty_left, duty_right;  /* signed PWM, -255..255, as the pins drive them */
	int wall;                   /* a wall is present */
	double wall_px, wall_py;    /* a point on the wall */
	double wall_nx, wall_ny;    /* unit normal, pointing to the robot's side */
	int collided;
} robot;

static double sim_time(void) { return (double)avr->cycle / avr->frequency; }

static double wrap_deg(double d) { d = fmod(d, 360.0); return d < 0 ? d + 360.0 : d; }

/* ---------------------------------------------------------------- logs for the tests */

#define LOG_N 4096
static struct { double t; int left, right; } motor_log[LOG_N];
static long motor_seq;            /* number of motor changes so far */
static long motor_on_changes;     /* changes that left a motor turning */
static double rx_line_t[LOG_N];
static long rx_lines;
static long resets;               /* restarts of the firmware after the first boot */
static double last_reset_t = -1;
static long rx_bytes, tx_bytes, rx_dropped;
static long pty_in;               /* bytes read from the pty: what the host wrote */

/* ---------------------------------------------------------------- motors */

static int pin_duty(int ddr, int ddr_bit, int port, int com_hi_bit, uint8_t ocr)
{
	if (!(avr->data[ddr] & (1 << ddr_bit)))
		return 0;                          /* an input pin drives nothing */
	uint8_t tccr = avr->data[R_TCCR2A];
	if (tccr & (1 << com_hi_bit)) {        /* pin connected to timer 2's compare output */
		int inverted = tccr & (1 << (com_hi_bit - 1));
		return inverted ? 255 - ocr : ocr;
	}
	return (avr->data[port] & (1 << ddr_bit)) ? 255 : 0;
}

static int dir_sign(int port_bit)
{
	int level = (avr->data[R_PORTB] >> port_bit) & 1;
	return level == opt.dir_forward_level ? 1 : -1;
}

/* Recomputed on every write to a register that can change what the motor pins drive. */
static void motors_update(void)
{
	int right = pin_duty(R_DDRD, 3, R_PORTD, 5, avr->data[R_OCR2B]) * dir_sign(4);
	int left = pin_duty(R_DDRB, 3, R_PORTB, 7, avr->data[R_OCR2A]) * dir_sign(5);
	if (left == robot.duty_left && right == robot.duty_right)
		return;
	robot.duty_left = left;
	robot.duty_right = right;
	int i = motor_seq % LOG_N;
	motor_log[i].t = sim_time();
	motor_log[i].left = left;
	motor_log[i].right = right;
	motor_seq++;
	if (left || right)
		motor_on_changes++;
}

static void motor_reg_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)value; (void)param;
	motors_update();
}

/* Wheel ground speed a steady PWM gives: nothing inside the deadband, then linear. */
static double wheel_target(int duty, double strength)
{
	double d = abs(duty);
	if (d <= opt.deadband)
		return 0;
	double v = opt.vmax * strength * (d - opt.deadband) / (255.0 - opt.deadband);
	return duty < 0 ? -v : v;
}

static double wall_distance(void);

static avr_cycle_count_t model_step(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)param;
	const double dt = MODEL_STEP_US * 1e-6;
	double k = 1.0 - exp(-dt / opt.tau);
	double tl = wheel_target(robot.duty_left, 1 + opt.bias / 2);
	double tr = wheel_target(robot.duty_right, 1 - opt.bias / 2);
	robot.v_left += (tl - robot.v_left) * k;
	robot.v_right += (tr - robot.v_right) * k;
	/* static friction holds a slow, unpowered wheel */
	if (tl == 0 && fabs(robot.v_left) < STICTION_CM_S)
		robot.v_left = 0;
	if (tr == 0 && fabs(robot.v_right) < STICTION_CM_S)
		robot.v_right = 0;
	double v = (robot.v_left + robot.v_right) / 2;
	double w = (robot.v_left - robot.v_right) / opt.track;   /* clockwise positive */
	double mid = robot.theta + w * dt / 2;
	robot.x += v * sin(mid) * dt;
	robot.y += v * cos(mid) * dt;
	robot.theta = fmod(robot.theta + w * dt, 2 * PI);
	if (robot.theta < 0)
		robot.theta += 2 * PI;
	robot.odometer += fabs(v) * dt;
	robot.turned += w * dt;
	if (robot.wall && wall_distance() <= 0)
		robot.collided = 1;
	return when + avr_usec_to_cycles(a, MODEL_STEP_US);
}

/* ---------------------------------------------------------------- ultrasonic ranger */

#define RANGER_CONE_DEG 15.0          /* beyond this incidence the echo is lost */
#define RANGER_NO_ECHO_US 30000       /* SRF05: 30 ms pulse when nothing is seen */
static avr_irq_t *echo_irq;
static uint64_t trig_rise;
static int echo_busy;

/* Perpendicular distance from the ranger (at the robot's centre) to the wall. */
static double wall_distance(void)
{
	return (robot.x - robot.wall_px) * robot.wall_nx + (robot.y - robot.wall_py) * robot.wall_ny;
}

/* What the ranger sees along its beam, cm; < 0 when nothing echoes. */
static double ranger_cm(void)
{
	if (!robot.wall)
		return -1;
	double fx = sin(robot.theta), fy = cos(robot.theta);
	double facing = -(fx * robot.wall_nx + fy * robot.wall_ny);   /* cos of incidence */
	if (facing < cos(RANGER_CONE_DEG * PI / 180))
		return -1;
	double d = wall_distance();
	if (d < 2)
		d = 2;                       /* closer than its blind zone it still reports ~2 cm */
	return d / facing;
}

static avr_cycle_count_t echo_end(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)when; (void)param;
	avr_raise_irq(echo_irq, 0);
	echo_busy = 0;
	return 0;
}

static avr_cycle_count_t echo_start(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)when; (void)param;
	double cm = ranger_cm();
	uint32_t width = cm < 0 ? RANGER_NO_ECHO_US : (uint32_t)(cm * 58.0 + 0.5);
	if (width > RANGER_NO_ECHO_US)
		width = RANGER_NO_ECHO_US;
	avr_raise_irq(echo_irq, 1);
	avr_cycle_timer_register_usec(a, width, echo_end, NULL);
	return 0;
}

static void trigger_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	static int level;
	if (!!value == level)
		return;                      /* a port write that did not change the pin */
	level = !!value;
	if (value) {
		trig_rise = avr->cycle;
		return;
	}
	uint32_t high_us = avr_cycles_to_usec(avr, avr->cycle - trig_rise);
	if (high_us < 8 || echo_busy)
		return;                      /* too short a trigger, or still measuring */
	echo_busy = 1;
	/* the 8-cycle 40 kHz burst goes out before the echo line rises */
	avr_cycle_timer_register_usec(avr, 200, echo_start, NULL);
}

/* ---------------------------------------------------------------- magnetometers */

static avr_irq_t *twi_to_avr;

static struct {
	uint8_t addr;              /* 7-bit */
	uint8_t reg[16];
	uint8_t ptr;
	int selected, index;
	int unplugged;             /* the chip does not answer */
	int have_data_since_read;
	uint64_t next_sample;
	int single_pending;
	int locked;                /* HMC: a read of the data registers is under way */
} mag;

/* Field in the sensor frame (X forward, Y to the left, Z up), milligauss. */
static void field_sensor(double *bx, double *by, double *bz)
{
	*bx = opt.field_mg * cos(robot.theta) + opt.offset_x;
	*by = opt.field_mg * sin(robot.theta) + opt.offset_y;
	*bz = -opt.field_z_mg;
}

static const double hmc_gain[8] = {1370, 1090, 820, 660, 440, 390, 330, 230};  /* LSB/G */
static const double hmc_rate_hz[8] = {0.75, 1.5, 3, 7.5, 15, 30, 75, 75};
static const double qmc_rate_hz[4] = {10, 50, 100, 200};

static int16_t hmc_count(double mg)
{
	double c = mg / 1000.0 * hmc_gain[mag.reg[1] >> 5];
	if (c > 2047 || c < -2048)
		return -4096;                /* the chip's overflow marker */
	return (int16_t)lrint(c);
}

static void mag_measure(void)
{
	double bx, by, bz;
	field_sensor(&bx, &by, &bz);
	if (opt.mag == 1) {
		int16_t v[3] = {hmc_count(bx), hmc_count(bz), hmc_count(by)};   /* X, Z, Y */
		for (int i = 0; i < 3; i++) {
			mag.reg[3 + 2 * i] = (uint16_t)v[i] >> 8;
			mag.reg[4 + 2 * i] = v[i] & 0xff;
		}
		mag.reg[9] |= 1;                                                 /* RDY */
	} else {
		double lsb_per_g = (mag.reg[9] & 0x30) ? 3000 : 12000;           /* 8 G or 2 G */
		double b[3] = {bx, by, bz};
		int overflow = 0;
		for (int i = 0; i < 3; i++) {
			double c = b[i] / 1000.0 * lsb_per_g;
			if (c > 32767 || c < -32768) { overflow = 1; c = c > 0 ? 32767 : -32768; }
			int16_t v = (int16_t)lrint(c);
			mag.reg[2 * i] = v & 0xff;                                   /* LSB first */
			mag.reg[2 * i + 1] = (uint16_t)v >> 8;
		}
		if (mag.reg[6] & 1)
			mag.reg[6] |= 4;                                             /* DOR: one skipped */
		mag.reg[6] = (mag.reg[6] & ~2) | 1 | (overflow ? 2 : 0);         /* DRDY, OVL */
		mag.reg[7] = 0x00; mag.reg[8] = 0x0a;                            /* ~25 C, uncalibrated */
	}
}

static void mag_reset_regs(void)
{
	memset(mag.reg, 0, sizeof mag.reg);
	mag.locked = 0;
	if (opt.mag == 1) {
		mag.reg[0] = 0x10; mag.reg[1] = 0x20; mag.reg[2] = 0x01;         /* 15 Hz, 1090, single */
		mag.reg[10] = 'H'; mag.reg[11] = '4'; mag.reg[12] = '3';
		mag.single_pending = 1;                                          /* power-on sample */
	} else {
		mag.reg[13] = 0xff;                                              /* chip id */
	}
	mag.ptr = 0;
}

/* Continuous modes sample at the configured output rate; HMC single mode samples once. */
static avr_cycle_count_t mag_tick(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (opt.mag == 1) {
		int md = mag.reg[2] & 3;
		/* The HMC5883L holds a new sample back while its data registers are being read, so
		 * a read never mixes the bytes of two samples (datasheet: output register lock). */
		if (md == 0 && a->cycle >= mag.next_sample && !mag.locked) {
			mag_measure();
			mag.next_sample = a->cycle + (uint64_t)(a->frequency / hmc_rate_hz[(mag.reg[0] >> 2) & 7]);
		}
		if (md == 1 && mag.single_pending && !mag.locked) {
			mag_measure();
			mag.single_pending = 0;
			mag.reg[2] = (mag.reg[2] & ~3) | 3;                              /* back to idle */
		}
	} else if ((mag.reg[9] & 3) == 1 && a->cycle >= mag.next_sample) {
		mag_measure();
		mag.next_sample = a->cycle + (uint64_t)(a->frequency / qmc_rate_hz[(mag.reg[9] >> 2) & 3]);
	}
	return when + avr_usec_to_cycles(a, 1000);
}

static void mag_write(uint8_t r, uint8_t v)
{
	if (opt.mag == 1) {
		if (r > 2)
			return;                                                      /* read-only */
		mag.reg[r] = v;
		if (r == 2 && (v & 3) == 1)
			mag.single_pending = 1;
		if (r == 2 && (v & 3) == 0)
			mag.next_sample = avr->cycle;
	} else {
		if (r == 0x0a && (v & 0x80)) {                                   /* soft reset */
			mag_reset_regs();
			return;
		}
		if (r < 0x09 || r > 0x0b)
			return;
		mag.reg[r] = v;
		if (r == 0x09)
			mag.next_sample = avr->cycle;
	}
}

static uint8_t mag_read(void)
{
	uint8_t r = mag.ptr, v = r < sizeof mag.reg ? mag.reg[r] : 0;
	if (opt.mag == 1) {
		if (r >= 3 && r <= 7)
			mag.locked = 1;
		if (r == 8) {
			mag.reg[9] &= ~1;                                            /* all six read */
			mag.locked = 0;
		}
		mag.ptr = r == 8 ? 3 : r >= 12 ? 0 : r + 1;
	} else {
		if (r <= 5)
			mag.reg[6] &= ~5;                                            /* DRDY, DOR cleared */
		int roll = mag.reg[0x0a] & 0x40;
		mag.ptr = (roll && r == 6) ? 0 : (r + 1) & 0x0f;
	}
	return v;
}

/* A stuck bus (SDA held low by a wedged slave): the TWI never finishes a step, so TWINT never
 * rises again.  The TWI module advances through cycle timers it registers on each TWCR write;
 * while stuck, they are cancelled right after that write. */
static int twi_stuck;
static void *twi_module;

static void twi_cancel_steps(void)
{
	for (int again = 1; again;) {
		again = 0;
		for (avr_cycle_timer_slot_p t = avr->cycle_timers.timer; t; t = t->next) {
			if (t->param == twi_module) {
				avr_cycle_timer_cancel(avr, t->timer, t->param);
				again = 1;
				break;
			}
		}
	}
}

static void twcr_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)value; (void)param;
	if (twi_stuck)
		twi_cancel_steps();
}

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	avr_twi_msg_irq_t m;
	m.u.v = value;
	if (m.u.twi.msg & TWI_COND_STOP)
		mag.selected = 0;
	if (m.u.twi.msg & TWI_COND_START) {
		mag.selected = opt.mag && !mag.unplugged && (m.u.twi.addr >> 1) == mag.addr;
		mag.index = 0;
		if (mag.selected)
			avr_raise_irq(twi_to_avr, avr_twi_irq_msg(TWI_COND_ACK, m.u.twi.addr, 1));
	}
	if (!mag.selected)
		return;
	if (m.u.twi.msg & TWI_COND_WRITE) {
		avr_raise_irq(twi_to_avr, avr_twi_irq_msg(TWI_COND_ACK, m.u.twi.addr, 1));
		if (mag.index++ == 0) {
			mag.ptr = m.u.twi.data & 0x0f;
			mag.locked = 0;                  /* a new read starts: an abandoned one frees the lock */
		} else
			mag_write(mag.ptr++ & 0x0f, m.u.twi.data);
	}
	if (m.u.twi.msg & TWI_COND_READ)
		avr_raise_irq(twi_to_avr, avr_twi_irq_msg(TWI_COND_READ, m.u.twi.addr, mag_read()));
}

/* ---------------------------------------------------------------- serial port and pty */

static int pty_master = -1, pty_slave = -1;
static char pty_name[128];
static avr_irq_t *uart_in;
static int uart_xoff;
static uint8_t rxq[1 << 16];
static size_t rxq_head, rxq_tail;      /* bytes from the host waiting for the wire */
static int feeding;
static uint8_t txbuf[4096];
static size_t txlen;

static uint32_t byte_usec(void)
{
	uint32_t ubrr = avr->data[R_UBRR0L] | (avr->data[R_UBRR0H] << 8);
	uint32_t div = (avr->data[R_UCSR0A] & 2) ? 8 : 16;
	double baud = (double)avr->frequency / (div * (ubrr + 1));
	uint32_t us = (uint32_t)(10.0 * 1e6 / baud + 0.5);    /* start + 8 data + stop */
	return us ? us : 1;
}

/* Puts the next waiting byte on the wire at the line's own pace. */
static avr_cycle_count_t uart_feed(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (rxq_head == rxq_tail) {
		feeding = 0;
		return 0;
	}
	if (!uart_xoff) {
		uint8_t b = rxq[rxq_tail++ % sizeof rxq];
		if (a->data[R_UCSR0B] & (1 << 4)) {                /* RXEN0: receiver listening */
			avr_raise_irq(uart_in, b);
			rx_bytes++;
			if (b == '\n')
				rx_line_t[rx_lines++ % LOG_N] = sim_time();
		} else {
			rx_dropped++;                                   /* a real line loses it too */
		}
	}
	return when + avr_usec_to_cycles(a, byte_usec());
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	uart_xoff = value == 1;
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	if (value)
		uart_xoff = 0;
}

static void txflush(void)
{
	size_t off = 0;
	while (off < txlen) {
		ssize_t n = write(pty_master, txbuf + off, txlen - off);
		if (n <= 0)
			break;                   /* nobody reads the port: the bytes are lost, as on a wire */
		off += n;
	}
	txlen = 0;
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	tx_bytes++;
	txbuf[txlen++] = (uint8_t)value;
	if (txlen == sizeof txbuf || value == '\n')
		txflush();
}

static void pty_read(void)
{
	uint8_t buf[4096];
	for (;;) {
		ssize_t n = read(pty_master, buf, sizeof buf);
		if (n <= 0)
			return;
		pty_in += n;
		for (ssize_t i = 0; i < n; i++) {
			if (rxq_head - rxq_tail < sizeof rxq)
				rxq[rxq_head++ % sizeof rxq] = buf[i];
			else
				rx_dropped++;
		}
		if (!feeding) {
			feeding = 1;
			avr_cycle_timer_register_usec(avr, byte_usec(), uart_feed, NULL);
		}
	}
}

/* Reads the pty until `total` bytes have come off it in all. A stepped host writes a line and
 * then asks for a wait on another channel; the kernel hands a pty's bytes to this side a moment
 * later, and a sleeping MCU can run the whole wait in that moment. */
#define PTY_TAKE_MS 5000
static int pty_take(double total)
{
	struct pollfd p = {.fd = pty_master, .events = POLLIN};
	struct timespec t0, t;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	for (;;) {
		pty_read();
		if (pty_in >= total)
			return 1;
		clock_gettime(CLOCK_MONOTONIC, &t);
		if ((t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000 >= PTY_TAKE_MS)
			return 0;
		poll(&p, 1, 10);
	}
}

static void pty_open(void)
{
	struct termios t;
	memset(&t, 0, sizeof t);
	cfmakeraw(&t);                   /* raw from the start: no echo of the firmware's output */
	cfsetspeed(&t, B115200);
	if (openpty(&pty_master, &pty_slave, pty_name, &t, NULL) < 0) {
		perror("robot_sim: openpty");
		exit(1);
	}
	fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
	/* pty_slave stays open so the master never reads EIO between host connections */
	if (opt.link) {
		unlink(opt.link);
		if (symlink(pty_name, opt.link) < 0) {
			perror("robot_sim: symlink");
			exit(1);
		}
	}
}

/* ---------------------------------------------------------------- resets */

static int at_reset_vector = 1;      /* the first pass through address 0 is the power-on boot */

static void after_reset(void)
{
	resets++;
	last_reset_t = sim_time();
	motors_update();                 /* pins went back to inputs */
}

static void start_timers(void);

/* The reset button, or DTR when a host opens the Uno's port: not counted as a firmware reset. */
static long external_resets;

static void external_reset(void)
{
	avr_reset(avr);
	avr->data[0x54] = 1 << 1;        /* MCUSR: EXTRF */
	at_reset_vector = 1;
	external_resets++;
	motors_update();
}

/* avr_reset() (a watchdog reset) cancels every cycle timer: the robot's must restart. */
static void harness_io_reset(avr_io_t *io)
{
	(void)io;
	feeding = 0;
	echo_busy = 0;
	uart_xoff = 0;
	start_timers();
}

static avr_io_t harness_io = {.kind = "robot", .reset = harness_io_reset};

/* ---------------------------------------------------------------- control channel */

static FILE *ctl;
static char ctl_buf[4096];
static size_t ctl_len;
static double wait_until = -1;
static int quitting;

/* A sleeping MCU jumps straight to the next cycle timer: this one ends a sleep at the wait's end,
 * so a stepped harness stops there and not at the robot model's next millisecond. */
static avr_cycle_count_t wait_end(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)param;
	return 0;
}

static void arm_wait_end(void)
{
	avr_cycle_timer_cancel(avr, wait_end, NULL);
	if (wait_until >= 0) {
		avr_cycle_count_t end = (avr_cycle_count_t)ceil(wait_until * avr->frequency);
		if (end > avr->cycle)
			avr_cycle_timer_register(avr, end - avr->cycle, wait_end, NULL);
	}
}

static void reply(const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vfprintf(ctl, fmt, ap);
	va_end(ap);
	fputc('\n', ctl);
	fflush(ctl);
}

static void set_wall(double cm)
{
	if (cm < 0) {
		robot.wall = 0;
		return;
	}
	double fx = sin(robot.theta), fy = cos(robot.theta);
	robot.wall = 1;
	robot.collided = 0;
	robot.wall_px = robot.x + fx * cm;
	robot.wall_py = robot.y + fy * cm;
	robot.wall_nx = -fx;
	robot.wall_ny = -fy;
}

static void reply_state(void)
{
	const char *cpu = opt.hold ? "held" : avr->state == cpu_Crashed ? "crashed" : avr->state == cpu_Done ? "done"
		: avr->state == cpu_Sleeping ? "sleeping" : "running";
	double range = ranger_cm();
	reply("{\"ok\":true,\"t\":%.6f,\"x\":%.4f,\"y\":%.4f,\"heading\":%.4f,\"odometer\":%.4f,"
	      "\"turned\":%.4f,\"left\":%d,\"right\":%d,\"v_left\":%.4f,\"v_right\":%.4f,\"motor_changes\":%ld,"
	      "\"motor_on_changes\":%ld,\"resets\":%ld,\"external_resets\":%ld,\"last_reset_t\":%.6f,\"range_cm\":%.3f,"
	      "\"wall\":%s,\"collided\":%s,\"rx_bytes\":%ld,\"rx_dropped\":%ld,\"rx_lines\":%ld,"
	      "\"rx_pending\":%zu,\"pty_in\":%ld,\"tx_bytes\":%ld,\"cpu\":\"%s\",\"pty\":\"%s\"}",
	      sim_time(), robot.x, robot.y, wrap_deg(robot.theta * 180 / PI), robot.odometer,
	      robot.turned * 180 / PI, robot.duty_left, robot.duty_right, robot.v_left, robot.v_right, motor_seq,
	      motor_on_changes, resets, external_resets, last_reset_t, range, robot.wall ? "true" : "false",
	      robot.collided ? "true" : "false", rx_bytes, rx_dropped, rx_lines,
	      rxq_head - rxq_tail, pty_in, tx_bytes, cpu, pty_name);
}

static void reply_events(long from)
{
	if (from < motor_seq - LOG_N)
		from = motor_seq - LOG_N;
	if (from < 0)
		from = 0;
	fprintf(ctl, "{\"ok\":true,\"next\":%ld,\"events\":[", motor_seq);
	for (long s = from; s < motor_seq; s++) {
		int i = s % LOG_N;
		fprintf(ctl, "%s[%ld,%.6f,%d,%d]", s == from ? "" : ",", s, motor_log[i].t,
		        motor_log[i].left, motor_log[i].right);
	}
	reply("]}");
}

static void reply_rxlines(long from)
{
	if (from < rx_lines - LOG_N)
		from = rx_lines - LOG_N;
	if (from < 0)
		from = 0;
	fprintf(ctl, "{\"ok\":true,\"next\":%ld,\"times\":[", rx_lines);
	for (long s = from; s < rx_lines; s++)
		fprintf(ctl, "%s%.6f", s == from ? "" : ",", rx_line_t[s % LOG_N]);
	reply("]}");
}

static void ctl_command(char *line)
{
	char cmd[32] = "";
	double a = 0, b = 0, c = 0;
	char word[32] = "";
	int n = sscanf(line, "%31s %lf %lf %lf", cmd, &a, &b, &c);
	if (n <= 0)
		return;
	if (!strcmp(cmd, "state")) {
		reply_state();
	} else if (!strcmp(cmd, "wait") && (n == 2 || n == 3) && a >= 0) {
		if (n == 3 && !pty_take(b)) {
			reply("{\"ok\":false,\"error\":\"the host's bytes did not come off the pty within %d ms "
			      "(%ld of %.0f)\"}", PTY_TAKE_MS, pty_in, b);
			return;
		}
		wait_until = sim_time() + a;             /* replied to from the main loop */
		arm_wait_end();
	} else if (!strcmp(cmd, "wall") && sscanf(line, "%*s %31s", word) == 1 && !strcmp(word, "none")) {
		set_wall(-1);
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "wall") && n == 2 && a >= 0) {
		set_wall(a);
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "heading") && n == 2) {
		robot.theta = wrap_deg(a) * PI / 180;
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "pose") && n == 4) {
		robot.x = a; robot.y = b; robot.theta = wrap_deg(c) * PI / 180;
		robot.odometer = 0;
		robot.turned = 0;
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "offset") && n == 3) {
		opt.offset_x = a; opt.offset_y = b;
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "events")) {
		reply_events(n >= 2 ? (long)a : 0);
	} else if (!strcmp(cmd, "rxlines")) {
		reply_rxlines(n >= 2 ? (long)a : 0);
	} else if (!strcmp(cmd, "reset")) {
		external_reset();
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "mag") && sscanf(line, "%*s %31s", word) == 1
	           && (!strcmp(word, "on") || !strcmp(word, "off"))) {
		mag.unplugged = !strcmp(word, "off");
		if (!mag.unplugged)
			mag_reset_regs();            /* a chip powered up again starts from its defaults */
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "twi") && sscanf(line, "%*s %31s", word) == 1
	           && (!strcmp(word, "stuck") || !strcmp(word, "ok"))) {
		twi_stuck = !strcmp(word, "stuck");
		if (twi_stuck)
			twi_cancel_steps();
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "eeprom") && n >= 2 && a >= 0 && a < 1024) {
		avr_eeprom_desc_t d = {.ee = NULL, .offset = (uint16_t)a, .size = 1};
		if (n == 3) {
			uint8_t v = (uint8_t)b;
			d.ee = &v;
			avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
		}
		d.ee = NULL;
		avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
		reply("{\"ok\":true,\"value\":%d}", d.ee ? *d.ee : -1);
	} else if (!strcmp(cmd, "go")) {
		opt.hold = 0;
		reply("{\"ok\":true}");
	} else if (!strcmp(cmd, "quit")) {
		reply("{\"ok\":true}");
		quitting = 1;
	} else {
		reply("{\"ok\":false,\"error\":\"unknown or malformed command\"}");
	}
}

static void ctl_read(void)
{
	ssize_t n = read(0, ctl_buf + ctl_len, sizeof ctl_buf - 1 - ctl_len);
	if (n <= 0) {
		if (n == 0 || (errno != EAGAIN && errno != EINTR))
			quitting = 1;            /* the controlling process is gone */
		return;
	}
	ctl_len += n;
	char *nl;
	while (wait_until < 0 && !quitting && (nl = memchr(ctl_buf, '\n', ctl_len))) {
		*nl = 0;
		ctl_command(ctl_buf);
		size_t used = nl + 1 - ctl_buf;
		memmove(ctl_buf, nl + 1, ctl_len - used);
		ctl_len -= used;
	}
	if (ctl_len == sizeof ctl_buf - 1)
		ctl_len = 0;                 /* an absurdly long line: drop it */
}

/* Commands that arrived while a wait was pending. */
static void ctl_drain(void)
{
	char *nl;
	while (wait_until < 0 && !quitting && (nl = memchr(ctl_buf, '\n', ctl_len))) {
		*nl = 0;
		ctl_command(ctl_buf);
		size_t used = nl + 1 - ctl_buf;
		memmove(ctl_buf, nl + 1, ctl_len - used);
		ctl_len -= used;
	}
}

/* ---------------------------------------------------------------- main */

/* simavr's ATmega328P timer tables lack the phase-correct PWM mode Arduino sets on timer 2
 * (motor pins 3 and 11), so simavr warns "TIMER: avr_timer_write_ocr-2 mode 0 UNSUPPORTED" on
 * every compare-register write: hundreds a second while the motors run. The harness reads the
 * duty from those very writes (motor_reg_hook), so the warning says nothing new: it is shown
 * once, with why, and then only counted. Every other warning and error is printed. */
static unsigned long timer_warnings;

static void quiet_logger(struct avr_t *a, const int level, const char *fmt, va_list ap)
{
	(void)a;
	if (level > LOG_WARNING)
		return;
	char text[256];
	vsnprintf(text, sizeof text, fmt, ap);
	if (!strncmp(text, "TIMER: ", 7) && (strstr(text, "UNSUPPORTED") || strstr(text, "unsupported timer mode"))) {
		if (timer_warnings++ == 0)
			fprintf(stderr, "%s(robot_sim: simavr does not simulate the phase-correct PWM of timer 2; the "
			        "motor duties are read from its compare registers instead. Further such warnings "
			        "are not shown.)\n", text);
		return;
	}
	fputs(text, stderr);
}

static void start_timers(void)
{
	avr_cycle_timer_register_usec(avr, MODEL_STEP_US, model_step, NULL);
	avr_cycle_timer_register_usec(avr, 1000, mag_tick, NULL);
	if (rxq_head != rxq_tail) {
		feeding = 1;
		avr_cycle_timer_register_usec(avr, byte_usec(), uart_feed, NULL);
	}
	arm_wait_end();
}

static void sleep_skips(avr_t *a, avr_cycle_count_t how_long)
{
	(void)a; (void)how_long;
}

static double wall_clock(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(void)
{
	fprintf(stderr,
	        "usage: robot_sim [options] firmware.elf\n"
	        "  --mag hmc|qmc|none     magnetometer on the TWI bus (default hmc)\n"
	        "  --offset X,Y           hard-iron offset, milligauss (default 0,0)\n"
	        "  --field MG             horizontal earth field, milligauss (default 250)\n"
	        "  --heading DEG          initial compass heading (default 0)\n"
	        "  --wall CM              a wall CM ahead of the ranger (default none)\n"
	        "  --speed R              at most R simulated seconds per second; 0 = flat out (default 0)\n"
	        "  --forward-level 0|1    direction pin level that drives a wheel forward (default 1)\n"
	        "  --bias B               left wheel (1+B) times as strong as the right (default 0.02)\n"
	        "  --deadband PWM         PWM below which a wheel does not move (default 30)\n"
	        "  --tau S                wheel speed time constant, seconds (default 0.08)\n"
	        "  --hold                 keep the MCU in reset until the control command 'go'\n"
	        "  --stepped              run the MCU only while a 'wait' is pending: time is the host's\n"
	        "  --link PATH            also make PATH a symlink to the serial pty\n");
	exit(2);
}

int main(int argc, char **argv)
{
	static const struct option longopts[] = {
		{"mag", 1, 0, 'm'}, {"offset", 1, 0, 'o'}, {"field", 1, 0, 'f'},
		{"heading", 1, 0, 'h'}, {"wall", 1, 0, 'w'}, {"speed", 1, 0, 's'},
		{"forward-level", 1, 0, 'F'}, {"bias", 1, 0, 'b'}, {"deadband", 1, 0, 'd'},
		{"tau", 1, 0, 't'}, {"link", 1, 0, 'l'}, {"hold", 0, 0, 'H'}, {"stepped", 0, 0, 'S'},
		{0, 0, 0, 0},
	};
	int c;
	while ((c = getopt_long(argc, argv, "", longopts, NULL)) != -1) {
		switch (c) {
		case 'm':
			if (!strcmp(optarg, "hmc")) opt.mag = 1;
			else if (!strcmp(optarg, "qmc")) opt.mag = 2;
			else if (!strcmp(optarg, "none")) opt.mag = 0;
			else usage();
			break;
		case 'o': if (sscanf(optarg, "%lf,%lf", &opt.offset_x, &opt.offset_y) != 2) usage(); break;
		case 'f': opt.field_mg = atof(optarg); break;
		case 'h': opt.heading = atof(optarg); break;
		case 'w': opt.wall_cm = atof(optarg); break;
		case 's': opt.speed = atof(optarg); break;
		case 'F': opt.dir_forward_level = atoi(optarg) ? 1 : 0; break;
		case 'b': opt.bias = atof(optarg); break;
		case 'd': opt.deadband = atof(optarg); break;
		case 't': opt.tau = atof(optarg); if (opt.tau <= 0) usage(); break;
		case 'l': opt.link = optarg; break;
		case 'H': opt.hold = 1; break;
		case 'S': opt.stepped = 1; break;
		default: usage();
		}
	}
	if (optind != argc - 1)
		usage();
	opt.elf = argv[optind];

	/* Die with the process that started us, and keep simavr's printf off the control channel. */
	prctl(PR_SET_PDEATHSIG, SIGTERM);
	signal(SIGPIPE, SIG_IGN);
	int ctl_fd = dup(1);
	dup2(2, 1);
	ctl = fdopen(ctl_fd, "w");
	avr_global_logger_set(quiet_logger);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof fw);
	if (elf_read_firmware(opt.elf, &fw) != 0) {
		fprintf(stderr, "robot_sim: cannot read firmware %s\n", opt.elf);
		return 1;
	}
	avr = avr_make_mcu_by_name(fw.mmcu[0] ? fw.mmcu : opt.mcu);
	if (!avr) {
		fprintf(stderr, "robot_sim: unknown MCU\n");
		return 1;
	}
	avr_init(avr);
	/* simavr's own sleep keeps a sleeping MCU in step with the wall clock; this harness keeps its
	 * clock itself (--speed, or the host's waits), so a sleep only skips the idle cycles. */
	avr->sleep = sleep_skips;
	/* INT0 and INT1 are pins 2 and 3, and pin 3 is a motor's PWM: simavr polls a low pin every
	 * cycle in case the (reset-default) low-level interrupt is enabled, which made every cycle
	 * cost a timer. The firmware enables neither, so edges are all simavr needs to watch. */
	avr_extint_set_strict_lvl_trig(avr, 0, 0);
	avr_extint_set_strict_lvl_trig(avr, 1, 0);
	fw.frequency = fw.frequency ? fw.frequency : opt.freq;
	avr_load_firmware(avr, &fw);
	avr->frequency = fw.frequency;

	robot.theta = wrap_deg(opt.heading) * PI / 180;

	/* serial */
	uint32_t flags = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
	                        uart_out_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
	                        uart_xoff_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
	                        uart_xon_hook, NULL);
	pty_open();

	/* motors: any write that can change what pins 3, 11, 12, 13 drive */
	const int motor_regs[] = {R_TCCR2A, R_OCR2A, R_OCR2B, R_PORTB, R_PORTD, R_DDRB, R_DDRD};
	for (size_t i = 0; i < sizeof motor_regs / sizeof *motor_regs; i++)
		avr_irq_register_notify(avr_iomem_getirq(avr, motor_regs[i], NULL, AVR_IOMEM_IRQ_ALL),
		                        motor_reg_hook, NULL);

	/* ranger: trigger A3 = PC3, echo A2 = PC2 */
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), 3), trigger_hook, NULL);
	echo_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), 2);

	/* magnetometer */
	mag.addr = opt.mag == 2 ? 0x0D : 0x1E;
	mag_reset_regs();
	twi_to_avr = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT),
	                        twi_hook, NULL);
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && !strcmp(io->kind, "twi"))
			twi_module = io;
	avr_irq_register_notify(avr_iomem_getirq(avr, R_TWCR, NULL, AVR_IOMEM_IRQ_ALL), twcr_hook, NULL);

	start_timers();
	avr_register_io(avr, &harness_io);
	if (opt.wall_cm >= 0)
		set_wall(opt.wall_cm);

	fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
	reply("{\"ok\":true,\"pty\":\"%s\",\"mcu\":\"%s\",\"frequency\":%u,\"mag\":\"%s\"}",
	      pty_name, fw.mmcu[0] ? fw.mmcu : opt.mcu, avr->frequency,
	      opt.mag == 1 ? "hmc" : opt.mag == 2 ? "qmc" : "none");

	/* The throttle's reference: simulated time sim0 was due at wall time wall0. */
	double wall0 = wall_clock(), sim0 = sim_time();
	struct pollfd pfd[2] = {{.fd = 0, .events = POLLIN}, {.fd = pty_master, .events = POLLIN}};
	while (!quitting) {
		int cpu_alive = !opt.hold && avr->state != cpu_Crashed && avr->state != cpu_Done;
		double sim_limit = HUGE_VAL;
		if (opt.speed > 0 && cpu_alive) {
			double wall = wall_clock();
			double behind = (wall - wall0) - (sim_time() - sim0) / opt.speed;
			if (behind > THROTTLE_SLACK_S)   /* never race to catch up more than the slack */
				wall0 += behind - THROTTLE_SLACK_S;
			sim_limit = sim0 + (wall - wall0 + THROTTLE_QUANTUM_S) * opt.speed;
		}
		if (opt.stepped)          /* the host's clock: run exactly to the pending wait's end */
			sim_limit = wait_until >= 0 ? wait_until : sim_time();
		for (int i = 0; cpu_alive && i < 20000 && sim_time() < sim_limit; i++) {
			int state = avr_run(avr);
			if (avr->pc == 0) {
				if (!at_reset_vector)
					after_reset();
				at_reset_vector = 1;
			} else {
				at_reset_vector = 0;
			}
			if (state == cpu_Done || state == cpu_Crashed)
				cpu_alive = 0;
		}
		int timeout = cpu_alive && !(opt.stepped && wait_until < 0) ? 0 : 20;
		if (opt.speed > 0 && cpu_alive) {
			double ahead = (sim_time() - sim0) / opt.speed - (wall_clock() - wall0);
			if (ahead > 0.001)
				timeout = (int)(ahead * 1000);
		}
		if (poll(pfd, 2, timeout) > 0) {
			if (pfd[0].revents & (POLLIN | POLLHUP | POLLERR))
				ctl_read();
			if (pfd[1].revents & POLLIN)
				pty_read();
		}
		if (txlen)
			txflush();
		if (wait_until >= 0 && (sim_time() >= wait_until || (!cpu_alive && !opt.hold))) {
			wait_until = -1;
			reply_state();
			ctl_drain();
		}
	}
	if (opt.link)
		unlink(opt.link);
	return 0;
}
