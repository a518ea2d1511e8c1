// p3dof motor controller firmware for the Arduino UNO R3 (ATmega328P, 16 MHz).
//
// Speaks p3dof serial protocol v3 (v1/v2 to an older host; docs/protocol.md) at 115200 baud and drives
// three step/dir drives (DM860-class steppers, step/dir servo drives) under position control with
// trapezoidal speed profiles. Integer arithmetic only. Two layers, as GRBL (gnea/grbl,
// grbl/stepper.c) splits its stepper: the trapezoidal planner runs in loop() and queues 1 ms
// segments (steps per motor, directions); the Timer1 compare interrupt at STEP_TICK_HZ spreads each
// segment's steps evenly over its ticks with one Bresenham counter per motor (a DDA) and emits the
// pulses. Up to STEP_TICK_HZ / 2 microsteps/s per motor, all three at once (config.h).
//
// Pins: STEP D4 D6 D8, DIR D5 D7 D9, ENABLE D10 (active low, common to the three drivers).
// D2/D3 are left free (interrupt pins; simavr also slows down while INT0 is held low).
//
// Safety on the device, independent of the host: soft limits (setpoints beyond them are refused),
// a watchdog (no setpoint for watchdog_ms while enabled -> ease to 0, flag WATCHDOG), a latched
// e-stop (stop at once, disable), speed/acceleration limits.

#include <Arduino.h>
#include <util/crc16.h>

#include "config.h"

#define PROTOCOL_VERSION 3
#define FW_MAJOR 0
#define FW_MINOR 3
#define FW_PATCH 0
#define MAX_PAYLOAD 48

enum {
  T_HELLO = 0x01, T_SETPOINT = 0x02, T_ENABLE = 0x03, T_DISABLE = 0x04, T_HOME = 0x05, T_PARK = 0x06,
  T_ESTOP = 0x07, T_CONFIGURE = 0x08, T_STATUS_REQUEST = 0x09, T_RESET_ESTOP = 0x0A, T_CONFIG_REQUEST = 0x0B, T_MANUAL = 0x0C, T_SET_HOME = 0x0D,
  T_HELLO_REPLY = 0x81, T_STATUS = 0x82, T_ACK = 0x83, T_NACK = 0x84, T_CONFIG = 0x85
};
enum { N_UNKNOWN_TYPE = 1, N_BAD_LENGTH = 2, N_OUT_OF_LIMITS = 3, N_ESTOP_ACTIVE = 4, N_NOT_ENABLED = 5, N_BAD_VALUE = 8 };
// status stream, soft limits, watchdog, homing (to 0), retransmission; + switches, + e-stop input
#define CAPABILITIES (0x1F | (P3DOF_SWITCHES ? 0x20 : 0) | (P3DOF_ESTOP_INPUT ? 0x40 : 0))
enum { F_ENABLED = 0x01, F_HOMED = 0x02, F_ESTOP = 0x04, F_WATCHDOG = 0x08, F_LIMIT_HIT = 0x10, F_CONFIGURED = 0x20, F_MANUAL = 0x40, F_HOMING = 0x80 };

static const uint8_t STEP_PIN[3] = {4, 6, 8};
static const uint8_t DIR_PIN[3] = {5, 7, 9};
static const uint8_t ENABLE_PIN = 10;

// ------------------------------------------------------------------ configuration and state
static uint16_t cfg_steps_per_rev = 200;
static uint8_t cfg_microsteps = 8;
static int16_t cfg_soft_limit = 200;   // microsteps
static int32_t cfg_max_speed = 1600;   // microsteps/s (<= MAX_STEP_RATE)
static int32_t cfg_max_accel = 8000;   // microsteps/s^2
static uint16_t cfg_watchdog_ms = 500;

static volatile int16_t pos[3];        // steps emitted (the step ISR counts them)
static int16_t tgt[3];
static bool enabled = false, estop = false, watchdog = false, limit_hit = false, configured = false, manual = false;
static uint16_t crc_errors = 0, framing_errors = 0, rejected = 0;
static uint32_t accepted = 0, lost = 0;
static uint8_t last_seq = 0, expected_seq = 0, tx_seq = 0;
static bool have_expected = false;
// The last command and its answer: a repeat (same SEQ and TYPE: the host did not get the answer) is
// answered again without acting twice.
static uint8_t cmd_seq = 0, cmd_type = 0, cmd_reply_type = 0, cmd_reply_len = 0;
static uint8_t cmd_reply[16];
static bool have_cmd = false;
static uint32_t last_setpoint_ms = 0;
// From the step ISR: bit n-1: a step towards motor n's open switch was dropped; 0x80: the e-stop loop opened.
static volatile uint8_t stop_events = 0;

// ---------------------------------------------------------------- switches, homing, e-stop input
// Where crank 0 is (the rig's zero, protocol v3 SET_HOME): park, homing without switches, the
// watchdog's ease and HOMED all go to home_pos; with switches, a motor's count is set to
// switch_at[] where its switch opens. Until a v3 host sends SET_HOME: step 0 and config.h.
static int16_t home_pos[3] = {0, 0, 0};
static int16_t switch_at[3] = HOME_SWITCH_AT;
static uint16_t home_seek[3] = {HOME_SEEK_SPEED, HOME_SEEK_SPEED, HOME_SEEK_SPEED};  // steps/s
static uint16_t home_slow[3] = {HOME_SLOW_SPEED, HOME_SLOW_SPEED, HOME_SLOW_SPEED};
static uint16_t home_backoff[3] = {HOME_BACKOFF, HOME_BACKOFF, HOME_BACKOFF};       // steps
static uint16_t home_max_travel[3] = {HOME_MAX_TRAVEL, HOME_MAX_TRAVEL, HOME_MAX_TRAVEL};
enum { H_IDLE = 0, H_SEEK, H_BACKOFF, H_RESEEK, H_DONE };
static uint8_t home_state[3];
static uint16_t home_travel[3];
static uint16_t home_acc[3];
static bool homing = false, switch_fault = false;
static uint8_t homing_failed = 0;  // 0, or the motor (1..3) whose switch never triggered
#if P3DOF_SWITCHES
static const uint8_t HOME_PIN[3] = {HOME_PIN_1, HOME_PIN_2, HOME_PIN_3};
static bool triggered(uint8_t i) { return digitalRead(HOME_PIN[i]) == HIGH; }  // NC: open = HIGH
#else
static bool triggered(uint8_t) { return false; }
#endif
static uint8_t inputs() {
  uint8_t b = 0;
  for (uint8_t i = 0; i < 3; i++) if (triggered(i)) b |= 1 << i;
#if P3DOF_ESTOP_INPUT
  if (digitalRead(ESTOP_PIN) == HIGH) b |= 0x08;
#endif
  return b;
}

// --------------------------------------------------------------------------- CRC-16/CCITT
// avr-libc's _crc_xmodem_update is this update (poly 0x1021, MSB first) in hand-written assembly: a
// few times faster than the bit loop, which matters at 11 520 bytes/s next to the step interrupt.
static uint16_t crc_update(uint16_t crc, uint8_t b) { return _crc_xmodem_update(crc, b); }

// ------------------------------------------------------------------------------- sending
static bool is_command(uint8_t type) {
  return type == T_HELLO || (type >= T_ENABLE && type <= T_CONFIGURE) || type == T_RESET_ESTOP ||
         type == T_CONFIG_REQUEST || type == T_MANUAL || type == T_SET_HOME;
}

static bool recording = false;  // while handling a command: keep a copy of the answer
static void service();  // keep the step engine fed (called while waiting for the UART)

// One byte into the TX ring; while it is full, the planner keeps the step ISR's queue filled.
static void tx(uint8_t b) {
  while (!Serial.availableForWrite()) service();
  Serial.write(b);
}

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len) {
  if (recording && len <= sizeof(cmd_reply)) {
    cmd_reply_type = type;
    cmd_reply_len = len;
    for (uint8_t i = 0; i < len; i++) cmd_reply[i] = payload[i];
  }
  uint8_t hdr[3] = {len, type, ++tx_seq};
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 0; i < 3; i++) crc = crc_update(crc, hdr[i]);
  for (uint8_t i = 0; i < len; i++) crc = crc_update(crc, payload[i]);
  tx(0xA5);
  tx(0x5A);
  for (uint8_t i = 0; i < 3; i++) tx(hdr[i]);
  for (uint8_t i = 0; i < len; i++) tx(payload[i]);
  tx((uint8_t)(crc & 0xFF));
  tx((uint8_t)(crc >> 8));
}

static void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put32(uint8_t *p, uint32_t v) { for (uint8_t i = 0; i < 4; i++) p[i] = (v >> (8 * i)) & 0xFF; }
static int16_t get16(const uint8_t *p) { return (int16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static uint32_t get32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void ack(uint8_t seq, uint8_t type) { uint8_t p[2] = {seq, type}; send_frame(T_ACK, p, 2); }
static void nack(uint8_t seq, uint8_t type, uint8_t reason) {
  uint8_t p[3] = {seq, type, reason};
  send_frame(T_NACK, p, 3);
}

static bool at_home() {
  noInterrupts();
  bool z = pos[0] == home_pos[0] && pos[1] == home_pos[1] && pos[2] == home_pos[2];
  interrupts();
  return z && tgt[0] == home_pos[0] && tgt[1] == home_pos[1] && tgt[2] == home_pos[2];
}

static void target_home() {  // the three targets to home (crank 0), atomically for the ISR's reader
  noInterrupts();
  for (uint8_t i = 0; i < 3; i++) tgt[i] = home_pos[i];
  interrupts();
}

static uint8_t flags() {
  bool homed = at_home();
  return (enabled ? F_ENABLED : 0) | (homed && !homing ? F_HOMED : 0) | (estop ? F_ESTOP : 0) |
         (watchdog ? F_WATCHDOG : 0) | (limit_hit ? F_LIMIT_HIT : 0) | (configured ? F_CONFIGURED : 0) |
         (manual ? F_MANUAL : 0) | (homing ? F_HOMING : 0);
}

static void send_status() {
  uint8_t p[30];
  noInterrupts();
  for (uint8_t i = 0; i < 3; i++) { put16(p + 2 * i, pos[i]); put16(p + 6 + 2 * i, tgt[i]); }
  interrupts();
  p[12] = flags();
  put16(p + 13, crc_errors);
  put16(p + 15, framing_errors);
  put16(p + 17, rejected);
  put32(p + 19, accepted);
  put32(p + 23, lost);
  p[27] = last_seq;
#if P3DOF_SWITCHES || P3DOF_ESTOP_INPUT
  p[28] = inputs();
  p[29] = homing_failed;
  send_frame(T_STATUS, p, 30);
#else
  send_frame(T_STATUS, p, 28);
#endif
}

static void set_enabled(bool on) {
  enabled = on;
  digitalWrite(ENABLE_PIN, on ? LOW : HIGH);
}

// ------------------------------------------------------------------------------ handling
static void execute(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len);
static void do_estop();
static void flush_steps();
static void apply_speeds();
#define MIN_ACCEL 16  // microsteps/s^2: one unit of the planner's per-segment speed change (Q16)

static void handle(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len) {
  bool command = is_command(type);
  if (type == T_HELLO) {  // a host (re)starts its session (a new connection without a reset): its SEQ
    have_cmd = false;     // books start over, so its HELLO is not taken for a retransmission of the
    have_expected = false;  // previous host's last command, nor its first frames for losses
  }
  if (command && have_cmd && seq == cmd_seq && type == cmd_type) {  // a retransmission
    send_frame(cmd_reply_type, cmd_reply, cmd_reply_len);
    return;
  }
  uint8_t behind = (uint8_t)(expected_seq - seq);
  if (!(have_expected && behind > 0 && behind < 128)) {  // a late frame was already counted as lost
    if (have_expected) lost += (uint8_t)(seq - expected_seq);
    expected_seq = seq + 1;
    have_expected = true;
  }
  if (command) {
    cmd_seq = seq;
    cmd_type = type;
    have_cmd = true;
    cmd_reply_len = 0;
    recording = true;
  }
  execute(type, seq, p, len);
  recording = false;
}

static void execute(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len) {
  switch (type) {
    case T_HELLO: {  // the older of the two versions; v2+ adds u32 max step rate per motor [microsteps/s]
      uint8_t want = len >= 1 ? p[0] : 1;
      bool v2 = want >= 2;
      uint8_t v = want >= PROTOCOL_VERSION ? PROTOCOL_VERSION : (v2 ? want : 1);
      uint8_t r[11] = {v, FW_MAJOR, FW_MINOR, FW_PATCH, CAPABILITIES, 0x00, 3};
      put32(r + 7, MAX_STEP_RATE);
      send_frame(T_HELLO_REPLY, r, v2 ? 11 : 7);
      return;
    }
    case T_STATUS_REQUEST: send_status(); return;
    case T_SETPOINT: {
      if (len != 6) { rejected++; nack(seq, type, N_BAD_LENGTH); return; }
      if (estop) { rejected++; nack(seq, type, N_ESTOP_ACTIVE); return; }
      if (!enabled) { rejected++; nack(seq, type, N_NOT_ENABLED); return; }
      if (homing || switch_fault) { rejected++; limit_hit = true; nack(seq, type, N_OUT_OF_LIMITS); return; }
      int16_t s[3];
      for (uint8_t i = 0; i < 3; i++) {
        s[i] = get16(p + 2 * i);
        if (s[i] > cfg_soft_limit || s[i] < -cfg_soft_limit) {
          rejected++;
          limit_hit = true;
          nack(seq, type, N_OUT_OF_LIMITS);
          return;
        }
      }
      noInterrupts();
      for (uint8_t i = 0; i < 3; i++) tgt[i] = s[i];
      interrupts();
      accepted++;
      last_seq = seq;
      watchdog = false;
      last_setpoint_ms = millis();
      return;  // setpoints are counted in STATUS, not acknowledged one by one
    }
    case T_CONFIGURE: {
      if (len != 15) { nack(seq, type, N_BAD_LENGTH); return; }
      uint16_t spr = (uint16_t)get16(p);
      uint8_t ms = p[2];
      int16_t lim = get16(p + 3);
      uint32_t spd = get32(p + 5), acl = get32(p + 9);
      uint16_t wd = (uint16_t)get16(p + 13);
      // the rules of p3dof.driver.protocol.Config.problems, + the step engine's rate and the planner's resolution
      if (!spr || spr > 10000 || !ms || (ms & (ms - 1)) || lim <= 0 || !spd || spd > MAX_STEP_RATE ||
          acl < MIN_ACCEL || acl > 100000000UL) {
        nack(seq, type, N_BAD_VALUE);
        return;
      }
      cfg_steps_per_rev = spr; cfg_microsteps = ms; cfg_soft_limit = lim;
      cfg_max_speed = spd; cfg_max_accel = acl; cfg_watchdog_ms = wd;
      apply_speeds();
      configured = true;
      ack(seq, type);
      return;
    }
    case T_ENABLE:
      if (estop) { nack(seq, type, N_ESTOP_ACTIVE); return; }
      set_enabled(true); watchdog = false; last_setpoint_ms = millis();
      ack(seq, type);
      return;
    case T_DISABLE: set_enabled(false); ack(seq, type); return;
    case T_HOME:
#if P3DOF_SWITCHES
      if (estop) { nack(seq, type, N_ESTOP_ACTIVE); return; }
      if (!enabled) { nack(seq, type, N_NOT_ENABLED); return; }
      noInterrupts();
      flush_steps();
      interrupts();
      for (uint8_t i = 0; i < 3; i++) { home_state[i] = H_SEEK; home_travel[i] = 0; home_acc[i] = 0; }
      homing = true; homing_failed = 0; switch_fault = false; limit_hit = false;
      last_setpoint_ms = millis();
      ack(seq, type);
      return;
#endif
    case T_PARK:
      if (estop) { nack(seq, type, N_ESTOP_ACTIVE); return; }
      target_home();
      last_setpoint_ms = millis();
      ack(seq, type);
      return;
    case T_SET_HOME: {  // v3: home [steps], switch position [steps], seek/re-seek [steps/s], back-off/travel [steps]
      if (len != 36) { nack(seq, type, N_BAD_LENGTH); return; }
      if (homing) { nack(seq, type, N_BAD_VALUE); return; }
      int16_t h[3], sw[3];
      uint16_t u[12];
      for (uint8_t i = 0; i < 3; i++) { h[i] = get16(p + 2 * i); sw[i] = get16(p + 6 + 2 * i); }
      for (uint8_t k = 0; k < 12; k++) u[k] = (uint16_t)get16(p + 12 + 2 * k);
      for (uint8_t i = 0; i < 3; i++) {
        // the rules of p3dof.driver.protocol.HomeConfig.problems, + the step engine's rate
        if (h[i] > cfg_soft_limit || h[i] < -cfg_soft_limit || sw[i] >= h[i] || !u[i] || u[i] > MAX_STEP_RATE ||
            !u[3 + i] || u[3 + i] > MAX_STEP_RATE || !u[6 + i] || u[6 + i] >= u[9 + i]) {
          nack(seq, type, N_BAD_VALUE);
          return;
        }
      }
      for (uint8_t i = 0; i < 3; i++) {
        home_pos[i] = h[i]; switch_at[i] = sw[i];
        home_seek[i] = u[i]; home_slow[i] = u[3 + i]; home_backoff[i] = u[6 + i]; home_max_travel[i] = u[9 + i];
      }
      ack(seq, type);
      return;
    }
    case T_ESTOP:
      noInterrupts();
      do_estop();
      interrupts();
      ack(seq, type);
      return;
    case T_RESET_ESTOP:
#if P3DOF_ESTOP_INPUT
      if (digitalRead(ESTOP_PIN) == HIGH) { nack(seq, type, N_ESTOP_ACTIVE); return; }  // loop still open
#endif
      noInterrupts();
      stop_events = 0;  // the ISR's notes of the open loop / open switches are dealt with
      interrupts();
      estop = false; switch_fault = false; ack(seq, type); return;
    case T_MANUAL:  // the watchdog is suspended while a person jogs; limits and e-stop stay
      if (len != 1) { nack(seq, type, N_BAD_LENGTH); return; }
      manual = p[0] != 0;
      last_setpoint_ms = millis();
      ack(seq, type);
      return;
    case T_CONFIG_REQUEST: {  // what this device runs with, so the host can compare with its rig file
      uint8_t r[16];
      r[0] = seq;
      put16(r + 1, cfg_steps_per_rev);
      r[3] = cfg_microsteps;
      put16(r + 4, (uint16_t)cfg_soft_limit);
      put32(r + 6, (uint32_t)cfg_max_speed);
      put32(r + 10, (uint32_t)cfg_max_accel);
      put16(r + 14, cfg_watchdog_ms);
      send_frame(T_CONFIG, r, 16);
      return;
    }
    default: nack(seq, type, N_UNKNOWN_TYPE); return;
  }
}

// ------------------------------------------------------------------------------- parser
static uint8_t rx_state = 0, rx_len, rx_type, rx_seq, rx_n;
static uint8_t rx_buf[MAX_PAYLOAD];
static uint16_t rx_crc, rx_crc_got;

static void parse(uint8_t b) {
  switch (rx_state) {
    case 0: if (b == 0xA5) rx_state = 1; else framing_errors++; break;
    case 1: if (b == 0x5A) rx_state = 2; else if (b != 0xA5) { rx_state = 0; framing_errors += 2; } break;
    case 2:
      if (b > MAX_PAYLOAD) { rx_state = 0; framing_errors++; break; }
      rx_len = b; rx_crc = crc_update(0xFFFF, b); rx_state = 3; break;
    case 3: rx_type = b; rx_crc = crc_update(rx_crc, b); rx_state = 4; break;
    case 4: rx_seq = b; rx_crc = crc_update(rx_crc, b); rx_n = 0; rx_state = rx_len ? 5 : 6; break;
    case 5: rx_buf[rx_n++] = b; rx_crc = crc_update(rx_crc, b); if (rx_n == rx_len) rx_state = 6; break;
    case 6: rx_crc_got = b; rx_state = 7; break;
    case 7:
      rx_crc_got |= (uint16_t)b << 8;
      rx_state = 0;
      if (rx_crc_got == rx_crc) handle(rx_type, rx_seq, rx_buf, rx_len);
      else crc_errors++;
      break;
  }
}

// ------------------------------------------------------------------------ the step engine
// STEP D4 D6 D8 = PD4 PD6 PB0, DIR D5 D7 D9 = PD5 PD7 PB1: each DIR bit is its STEP bit shifted by one.
#define S1 _BV(4)
#define S2 _BV(6)
#define S3 _BV(0)
#define SD_MASK (S1 | S2)
#define SB_MASK (S3)
#define DD_MASK (SD_MASK << 1)
#define DB_MASK (SB_MASK << 1)
#define IDLE_D (STEP_ACTIVE_LOW ? SD_MASK : 0)
#define IDLE_B (STEP_ACTIVE_LOW ? SB_MASK : 0)
#define T_TICKS (STEP_TICK_HZ / SEGMENT_HZ)  // step ticks per planner segment

static_assert(F_CPU % STEP_TICK_HZ == 0, "STEP_TICK_HZ must divide the 16 MHz clock");
static_assert(STEP_TICK_HZ % SEGMENT_HZ == 0 && T_TICKS >= 2 && T_TICKS <= 170, "STEP_TICK_HZ: 2..170 kHz, whole kHz");
static_assert(1e6 / STEP_TICK_HZ >= DRIVE_PULSE_MIN_US, "STEP pulse shorter than the drive needs: lower STEP_TICK_HZ");
static_assert(1e6 / STEP_TICK_HZ - STEP_ISR_DIR_US >= DRIVE_DIR_SETUP_US,
              "DIR set-up shorter than the drive needs: lower STEP_TICK_HZ");

struct Segment {
  uint8_t n[3];         // steps per motor in this segment, <= T_TICKS / 2
  uint8_t dir_d, dir_b; // DIR pin levels (PORTD, PORTB bits)
};
#define SEG_SLOTS 4     // ring; at most SEGMENTS_AHEAD queued
static_assert(SEGMENTS_AHEAD < SEG_SLOTS, "SEGMENTS_AHEAD must be < SEG_SLOTS");
static Segment seg_buf[SEG_SLOTS];
static volatile uint8_t seg_head = 0, seg_tail = 0;  // the planner writes head, the ISR tail
static volatile uint8_t out_d = 0, out_b = 0;        // STEP bits for the next tick
static volatile uint8_t isr_dir_d = 0, isr_dir_b = 0; // DIR levels of the segment in execution
static uint8_t isr_n[3], isr_c[3], isr_ticks = 0;    // ISR only: steps per segment, Bresenham counters
static volatile bool planner_moving = false;

#define DIR_POSITIVE(level) (DIR_INVERT ? !(level) : (level))

ISR(TIMER1_COMPA_vect) {
  // 1. The previous tick's pulses fall; every DIR takes its level for this tick's steps (a motor
  //    whose pulse was high gets its new level now, as its pulse falls: hold = one tick).
  uint8_t dd = isr_dir_d, db = isr_dir_b;
  PORTD = (PORTD & ~(SD_MASK | DD_MASK)) | IDLE_D | dd;
  PORTB = (PORTB & ~(SB_MASK | DB_MASK)) | IDLE_B | db;
  // 2. This tick's pulses rise (computed one tick ago; their DIR was set then: set-up ~ one tick).
  uint8_t od = out_d, ob = out_b;
#if P3DOF_ESTOP_INPUT
  if (PINC & _BV(1)) {  // the e-stop loop is open: not one more pulse; the planner latches ESTOP
    od = ob = 0;
    seg_tail = seg_head;
    isr_ticks = 0;
    isr_n[0] = isr_n[1] = isr_n[2] = 0;
    stop_events |= 0x80;
  }
#endif
#if P3DOF_SWITCHES
  // never a step towards an open homing/limit switch (PB3 PB4 PC0), whatever the planner queued
  if ((od & S1) && !DIR_POSITIVE(dd & _BV(5)) && (PINB & _BV(3))) { od &= ~S1; stop_events |= 1; }
  if ((od & S2) && !DIR_POSITIVE(dd & _BV(7)) && (PINB & _BV(4))) { od &= ~S2; stop_events |= 2; }
  if ((ob & S3) && !DIR_POSITIVE(db & _BV(1)) && (PINC & _BV(0))) { ob &= ~S3; stop_events |= 4; }
#endif
#if STEP_ACTIVE_LOW
  PORTD &= ~od;
  PORTB &= ~ob;
#else
  PORTD |= od;
  PORTB |= ob;
#endif
  if (od | ob) {
    if (od & S1) { if (DIR_POSITIVE(dd & _BV(5))) pos[0]++; else pos[0]--; }
    if (od & S2) { if (DIR_POSITIVE(dd & _BV(7))) pos[1]++; else pos[1]--; }
    if (ob & S3) { if (DIR_POSITIVE(db & _BV(1))) pos[2]++; else pos[2]--; }
  }
  // 3. The next tick's steps: a new segment when this one is done, then one Bresenham step per motor.
  if (!isr_ticks) {
    uint8_t t = seg_tail;
    if (t != seg_head) {
      const Segment *s = &seg_buf[t];
      isr_n[0] = s->n[0];
      isr_n[1] = s->n[1];
      isr_n[2] = s->n[2];
      uint8_t nd = s->dir_d, nb = s->dir_b;
      isr_dir_d = nd;
      isr_dir_b = nb;
      // DIR for the next tick now, except for motors whose pulse is high (they follow in step 1)
      uint8_t kd = (uint8_t)(od << 1), kb = (uint8_t)(ob << 1);
      PORTD = (PORTD & ~(DD_MASK & ~kd)) | (nd & ~kd);
      PORTB = (PORTB & ~(DB_MASK & ~kb)) | (nb & ~kb);
      seg_tail = (t + 1) & (SEG_SLOTS - 1);
      isr_ticks = T_TICKS;
    } else {
      isr_n[0] = isr_n[1] = isr_n[2] = 0;  // nothing queued: no steps
    }
  }
  if (isr_ticks) isr_ticks--;
  // n <= T_TICKS/2 and c < T_TICKS after a step, so a motor never steps on two ticks in a row
  uint8_t nd = 0, nb = 0, c;
  c = isr_c[0] + isr_n[0];
  if (c >= T_TICKS) { c -= T_TICKS; nd |= S1; }
  isr_c[0] = c;
  c = isr_c[1] + isr_n[1];
  if (c >= T_TICKS) { c -= T_TICKS; nd |= S2; }
  isr_c[1] = c;
  c = isr_c[2] + isr_n[2];
  if (c >= T_TICKS) { c -= T_TICKS; nb |= S3; }
  isr_c[2] = c;
  out_d = nd;
  out_b = nb;
}

// ------------------------------------------------------------------------------- planner
static int16_t plan[3];     // planned position: pos + the steps queued and not yet emitted
static uint32_t spd[3];     // |speed| [steps per segment, Q16]
static int8_t mdir[3];      // direction of motion (+1, -1; 0 at rest)
static uint16_t frac[3];    // sub-step phase [Q16]
static uint8_t dir_level_d = 0, dir_level_b = 0;  // DIR levels of the last queued segment
static uint32_t cfg_vmax_q, cfg_dv_q, cfg_two_dv, cfg_err_cap;

static void apply_speeds() {
  cfg_vmax_q = (uint32_t)cfg_max_speed * 65536UL / SEGMENT_HZ;  // <= 25000 * 65536: fits
  uint32_t dv = (uint32_t)(((uint64_t)cfg_max_accel << 16) / (SEGMENT_HZ * SEGMENT_HZ));
  cfg_dv_q = dv ? dv : 1;
  cfg_two_dv = 2 * cfg_dv_q;
  cfg_err_cap = 0xFFFFFFFFUL / cfg_two_dv;
}

// Drop every queued step (interrupts off): the planner resumes from what was really emitted.
static void flush_steps() {
  seg_tail = seg_head;
  isr_ticks = 0;
  isr_n[0] = isr_n[1] = isr_n[2] = 0;
  out_d = out_b = 0;
  for (uint8_t i = 0; i < 3; i++) plan[i] = pos[i];
}

static uint8_t queued() { return (uint8_t)(seg_head - seg_tail) & (SEG_SLOTS - 1); }

static void stop_motor(uint8_t i) { spd[i] = 0; mdir[i] = 0; frac[i] = 0; }

static void do_estop() {  // interrupts off
  estop = true;
  set_enabled(false);
  homing = false;
  flush_steps();
  for (uint8_t i = 0; i < 3; i++) { tgt[i] = pos[i]; stop_motor(i); }
}

// Queue one segment: n[i] steps of motor i in direction d[i] (+1/-1).
static void push_segment(const uint8_t *n, const int8_t *d) {
  static const uint8_t DBIT[3] = {_BV(5), _BV(7), _BV(1)};
  for (uint8_t i = 0; i < 3; i++) {
    if (!n[i]) continue;  // keep the DIR level: no needless DIR edges
    bool high = (d[i] > 0) != (DIR_INVERT != 0);
    if (i < 2) dir_level_d = high ? (dir_level_d | DBIT[i]) : (dir_level_d & ~DBIT[i]);
    else dir_level_b = high ? (dir_level_b | DBIT[i]) : (dir_level_b & ~DBIT[i]);
    plan[i] += d[i] * (int16_t)n[i];
  }
  Segment *s = &seg_buf[seg_head];
  s->n[0] = n[0]; s->n[1] = n[1]; s->n[2] = n[2];
  s->dir_d = dir_level_d;
  s->dir_b = dir_level_b;
  seg_head = (seg_head + 1) & (SEG_SLOTS - 1);
}

#if P3DOF_SWITCHES
// The homing sequence, one segment: seek the switch, back off, re-seek slowly, then the switch
// position is known (SWITCH_AT) and the normal planner takes the motor to zero. The step ISR drops
// any queued step towards an open switch, so the shaft stops exactly where the switch opened.
static void homing_segment() {
  uint8_t n[3] = {0, 0, 0};
  int8_t d[3] = {1, 1, 1};
  bool all_done = true;
  for (uint8_t i = 0; i < 3; i++) {
    uint8_t st = home_state[i];
    if (st == H_DONE) continue;
    all_done = false;
    uint16_t speed = st == H_RESEEK ? home_slow[i] : home_seek[i];
    int8_t dir = st == H_BACKOFF ? 1 : -1;
    bool trig = triggered(i);
    if (st == H_SEEK && trig) {
      home_state[i] = H_BACKOFF; home_travel[i] = 0;
      noInterrupts(); flush_steps(); interrupts();
      continue;
    }
    if (st == H_BACKOFF && !trig && home_travel[i] >= home_backoff[i]) {
      home_state[i] = H_RESEEK; home_travel[i] = 0;
      noInterrupts(); flush_steps(); interrupts();
      continue;
    }
    if (st == H_RESEEK && trig) {
      noInterrupts();
      flush_steps();
      pos[i] = switch_at[i];  // now the position is known
      plan[i] = tgt[i] = pos[i];
      interrupts();
      home_state[i] = H_DONE;
      continue;
    }
    if (home_travel[i] >= home_max_travel[i]) {  // no switch: stop everything, report which motor
      homing = false;
      homing_failed = i + 1;
      noInterrupts();
      flush_steps();
      for (uint8_t j = 0; j < 3; j++) { tgt[j] = pos[j]; stop_motor(j); }
      interrupts();
      set_enabled(false);  // positions unknown: the drivers go limp until the host acts
      return;
    }
    // speed / SEGMENT_HZ steps per segment (<= T_TICKS / 2: speed <= MAX_STEP_RATE), never beyond max travel
    uint32_t acc = (uint32_t)home_acc[i] + speed;
    uint16_t k = (uint16_t)(acc / SEGMENT_HZ);
    home_acc[i] = (uint16_t)(acc % SEGMENT_HZ);
    if (st != H_BACKOFF && k > home_max_travel[i] - home_travel[i]) k = home_max_travel[i] - home_travel[i];
    if (k) {
      n[i] = (uint8_t)k;
      d[i] = dir;
      home_travel[i] += k;
    }
  }
  if (all_done) {
    homing = false;
    target_home();  // the normal planner takes the motors to crank 0
    for (uint8_t i = 0; i < 3; i++) stop_motor(i);
    last_setpoint_ms = millis();
    return;
  }
  push_segment(n, d);
}
#endif

// One planner segment (1 ms of motion) per call, while the queue has room: per motor the
// trapezoidal profile towards its target (accelerate while the stopping distance is shorter than
// the way left, else brake), never a step away from the target, never beyond the soft limits.
static void plan_segment() {
#if P3DOF_ESTOP_INPUT
  if (!estop && ((stop_events & 0x80) || digitalRead(ESTOP_PIN) == HIGH)) {  // latched in the device itself
    noInterrupts(); do_estop(); stop_events &= ~0x80; interrupts();
  }
#endif
  if (!enabled || estop) { planner_moving = false; return; }
#if P3DOF_SWITCHES
  if (homing) {
    planner_moving = true;
    homing_segment();
    return;
  }
  uint8_t ev = stop_events & 0x07;
  if (ev) {  // the ISR dropped a step towards an open switch: stop that motor, latch the fault
    noInterrupts();
    stop_events &= ~ev;
    flush_steps();
    for (uint8_t i = 0; i < 3; i++) if (ev & (1 << i)) { tgt[i] = pos[i]; stop_motor(i); }
    interrupts();
    limit_hit = true; switch_fault = true;
  }
#endif
  bool at_rest = at_home();  // nothing to ease home
  if (!manual && !at_rest && !watchdog && cfg_watchdog_ms && (uint32_t)(millis() - last_setpoint_ms) > cfg_watchdog_ms) {
    watchdog = true;  // host silent: ease home at the configured speed and acceleration
    target_home();
  }
  uint8_t n[3] = {0, 0, 0};
  int8_t d[3] = {1, 1, 1};
  bool moving = false;
  for (uint8_t i = 0; i < 3; i++) {
    int32_t err = (int32_t)tgt[i] - plan[i];
    if (err == 0) { stop_motor(i); continue; }  // arrived (the profile brakes before it)
    int8_t dir = err > 0 ? 1 : -1;
    uint32_t ae = err > 0 ? err : -err;
    if (mdir[i] != dir) { stop_motor(i); mdir[i] = dir; }  // never a step away from the target
    moving = true;
    if (triggered(i) && dir < 0) {  // a limit switch in normal motion: stop this motor, latch the fault
      tgt[i] = plan[i]; stop_motor(i); limit_hit = true; switch_fault = true;
      continue;
    }
    uint32_t v = spd[i];
    uint32_t v8 = v >> 8;  // stopping distance v^2 / (2 a) >= way left (Q8 speed, Q16 accel: no overflow)
    if (ae <= cfg_err_cap && v8 * v8 >= cfg_two_dv * ae) v = v > cfg_dv_q ? v - cfg_dv_q : 0;  // brake
    else if ((v += cfg_dv_q) > cfg_vmax_q) v = cfg_vmax_q;                                       // speed up
    uint32_t f = (uint32_t)frac[i] + v;
    uint16_t k = (uint16_t)(f >> 16);
    frac[i] = (uint16_t)f;
    spd[i] = v;
    if (k >= ae) { k = ae; stop_motor(i); }  // there: the last steps of the way
    int16_t np = plan[i] + dir * (int16_t)k;
    // beyond the soft limit only on the way back in (after homing, the switch sits outside the range)
    if (dir > 0 && np > cfg_soft_limit) { k = plan[i] < cfg_soft_limit ? cfg_soft_limit - plan[i] : 0; stop_motor(i); limit_hit = true; }
    if (dir < 0 && np < -cfg_soft_limit) { k = plan[i] > -cfg_soft_limit ? plan[i] + cfg_soft_limit : 0; stop_motor(i); limit_hit = true; }
    if (k > T_TICKS / 2) k = T_TICKS / 2;  // cannot happen (max speed <= MAX_STEP_RATE); the ISR relies on it
    n[i] = (uint8_t)k;
    d[i] = dir;
  }
  planner_moving = moving;
  if (moving) push_segment(n, d);
}

// Called after every received byte: plan when the queue has room; at rest (nothing to queue) at most
// once per millisecond, so a saturated line leaves the UART's ring time to drain.
static void service() {
  static uint8_t idle_ms;
  if (queued() >= SEGMENTS_AHEAD) return;
  if (!planner_moving && !homing) {
    uint8_t now = (uint8_t)millis();
    if (now == idle_ms) return;
    idle_ms = now;
  }
  plan_segment();
}

void setup() {
  for (uint8_t i = 0; i < 3; i++) {
    pinMode(STEP_PIN[i], OUTPUT);
    pinMode(DIR_PIN[i], OUTPUT);
    digitalWrite(STEP_PIN[i], STEP_ACTIVE_LOW ? HIGH : LOW);
  }
  pinMode(ENABLE_PIN, OUTPUT);
  set_enabled(false);
#if P3DOF_SWITCHES
  for (uint8_t i = 0; i < 3; i++) pinMode(HOME_PIN[i], INPUT_PULLUP);
#endif
#if P3DOF_ESTOP_INPUT
  pinMode(ESTOP_PIN, INPUT_PULLUP);
#endif
  apply_speeds();
  Serial.begin(115200);
  // Timer1: CTC at STEP_TICK_HZ, no prescaler, compare-A interrupt (the core had set it up for PWM)
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS10);
  TCNT1 = 0;
  OCR1A = F_CPU / STEP_TICK_HZ - 1;
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
  interrupts();
}

void loop() {
  while (Serial.available()) {
    parse((uint8_t)Serial.read());
    service();
  }
  service();
}
