// p3dof motor controller firmware for the Arduino UNO R3 (ATmega328P, 16 MHz).
//
// Speaks p3dof serial protocol v1 (docs/protocol.md) at 115200 baud and drives three step/dir
// stepper drivers (e.g. DM860 with 34HS59-5004D motors) under position control with trapezoidal
// speed profiles. Integer arithmetic only; the motion planner runs at 2 kHz from loop().
//
// Pins: STEP D4 D6 D8, DIR D5 D7 D9, ENABLE D10 (active low, common to the three drivers).
// D2/D3 are left free (interrupt pins; simavr also slows down while INT0 is held low).
//
// Safety on the device, independent of the host: soft limits (setpoints beyond them are refused),
// a watchdog (no setpoint for watchdog_ms while enabled -> ease to 0, flag WATCHDOG), a latched
// e-stop (stop at once, disable), speed/acceleration limits.

#include <Arduino.h>

#include "config.h"

#define PROTOCOL_VERSION 1
#define FW_MAJOR 0
#define FW_MINOR 1
#define FW_PATCH 0
#define MAX_PAYLOAD 48
#define TICK_HZ 2000
#define TICK_US (1000000UL / TICK_HZ)

enum {
  T_HELLO = 0x01, T_SETPOINT = 0x02, T_ENABLE = 0x03, T_DISABLE = 0x04, T_HOME = 0x05, T_PARK = 0x06,
  T_ESTOP = 0x07, T_CONFIGURE = 0x08, T_STATUS_REQUEST = 0x09, T_RESET_ESTOP = 0x0A, T_CONFIG_REQUEST = 0x0B, T_MANUAL = 0x0C,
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
static int32_t cfg_max_speed = 1600;   // microsteps/s (<= TICK_HZ: at most one step per tick)
static int32_t cfg_max_accel = 8000;   // microsteps/s^2
static uint16_t cfg_watchdog_ms = 500;
static int32_t dv_per_tick = 4;        // max_accel / TICK_HZ

static int16_t pos[3], tgt[3];
static int32_t vel[3];                 // microsteps/s
static int32_t acc[3];                 // step phase accumulator, one step per TICK_HZ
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

// ---------------------------------------------------------------- switches, homing, e-stop input
enum { H_IDLE = 0, H_SEEK, H_BACKOFF, H_RESEEK, H_DONE };
static uint8_t home_state[3];
static int16_t home_travel[3];
static int32_t home_acc[3];
static bool homing = false, switch_fault = false;
static uint8_t homing_failed = 0;  // 0, or the motor (1..3) whose switch never triggered
#if P3DOF_SWITCHES
static const uint8_t HOME_PIN[3] = {HOME_PIN_1, HOME_PIN_2, HOME_PIN_3};
static const int16_t SWITCH_AT[3] = HOME_SWITCH_AT;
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
static uint16_t crc_update(uint16_t crc, uint8_t b) {
  crc ^= (uint16_t)b << 8;
  for (uint8_t i = 0; i < 8; i++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  return crc;
}

// ------------------------------------------------------------------------------- sending
static bool is_command(uint8_t type) {
  return type == T_HELLO || (type >= T_ENABLE && type <= T_CONFIGURE) || type == T_RESET_ESTOP ||
         type == T_CONFIG_REQUEST || type == T_MANUAL;
}

static bool recording = false;  // while handling a command: keep a copy of the answer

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
  Serial.write(0xA5);
  Serial.write(0x5A);
  Serial.write(hdr, 3);
  if (len) Serial.write(payload, len);
  Serial.write((uint8_t)(crc & 0xFF));
  Serial.write((uint8_t)(crc >> 8));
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

static uint8_t flags() {
  bool homed = !pos[0] && !pos[1] && !pos[2] && !tgt[0] && !tgt[1] && !tgt[2];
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

static void handle(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len) {
  bool command = is_command(type);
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
    case T_HELLO: {
      uint8_t r[7] = {PROTOCOL_VERSION, FW_MAJOR, FW_MINOR, FW_PATCH, CAPABILITIES, 0x00, 3};
      send_frame(T_HELLO_REPLY, r, 7);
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
      if (!spr || spr > 10000 || !ms || (ms & (ms - 1)) || lim <= 0 || !spd || spd > TICK_HZ || acl < TICK_HZ ||
          acl > 100000000UL) {
        nack(seq, type, N_BAD_VALUE);  // the same rules as p3dof.driver.protocol.Config.problems (+ 2 kHz planner)
        return;
      }
      cfg_steps_per_rev = spr; cfg_microsteps = ms; cfg_soft_limit = lim;
      cfg_max_speed = spd; cfg_max_accel = acl; cfg_watchdog_ms = wd;
      dv_per_tick = acl / TICK_HZ;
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
      for (uint8_t i = 0; i < 3; i++) { home_state[i] = H_SEEK; home_travel[i] = 0; home_acc[i] = 0; vel[i] = 0; }
      homing = true; homing_failed = 0; switch_fault = false; limit_hit = false;
      last_setpoint_ms = millis();
      ack(seq, type);
      return;
#endif
    case T_PARK:
      if (estop) { nack(seq, type, N_ESTOP_ACTIVE); return; }
      noInterrupts();
      tgt[0] = tgt[1] = tgt[2] = 0;
      interrupts();
      last_setpoint_ms = millis();
      ack(seq, type);
      return;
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

// ------------------------------------------------------------------------------- motion
static void do_estop() {
  estop = true;
  set_enabled(false);
  homing = false;
  for (uint8_t i = 0; i < 3; i++) { tgt[i] = pos[i]; vel[i] = 0; acc[i] = 0; }
}

static void pulse(uint8_t i, int8_t step) {
  digitalWrite(DIR_PIN[i], step > 0 ? HIGH : LOW);
  digitalWrite(STEP_PIN[i], HIGH);
  delayMicroseconds(3);  // DM860-class drivers need >= 2.5 us pulses
  digitalWrite(STEP_PIN[i], LOW);
  pos[i] += step;
}

#if P3DOF_SWITCHES
// The homing sequence, one planner tick: seek the switch, back off, re-seek slowly, then the switch
// position is known (SWITCH_AT) and the normal planner takes the motor to zero.
static void homing_tick() {
  bool all_done = true;
  for (uint8_t i = 0; i < 3; i++) {
    uint8_t st = home_state[i];
    if (st == H_DONE) continue;
    all_done = false;
    int32_t speed = st == H_RESEEK ? HOME_SLOW_SPEED : HOME_SEEK_SPEED;
    int8_t dir = st == H_BACKOFF ? 1 : -1;
    bool trig = triggered(i);
    if (st == H_SEEK && trig) { home_state[i] = H_BACKOFF; home_travel[i] = 0; continue; }
    if (st == H_BACKOFF && !trig && home_travel[i] >= HOME_BACKOFF) { home_state[i] = H_RESEEK; home_travel[i] = 0; continue; }
    if (st == H_RESEEK && trig) {
      noInterrupts();
      pos[i] = SWITCH_AT[i];  // now the position is known
      tgt[i] = pos[i];
      interrupts();
      home_state[i] = H_DONE;
      continue;
    }
    if (home_travel[i] > HOME_MAX_TRAVEL) {  // no switch: stop everything, report which motor
      homing = false;
      homing_failed = i + 1;
      for (uint8_t j = 0; j < 3; j++) { tgt[j] = pos[j]; vel[j] = 0; }
      set_enabled(false);  // positions unknown: the drivers go limp until the host acts
      return;
    }
    home_acc[i] += speed;
    if (home_acc[i] >= (int32_t)TICK_HZ) {
      home_acc[i] -= TICK_HZ;
      pulse(i, dir);
      home_travel[i]++;
    }
  }
  if (all_done) {
    homing = false;
    noInterrupts();
    tgt[0] = tgt[1] = tgt[2] = 0;  // the normal planner takes the motors to zero
    interrupts();
    last_setpoint_ms = millis();
  }
}
#endif

static void motion_tick() {
#if P3DOF_ESTOP_INPUT
  if (!estop && digitalRead(ESTOP_PIN) == HIGH) do_estop();  // latched in the device itself
#endif
#if P3DOF_SWITCHES
  if (homing) {
    if (enabled && !estop) homing_tick();
    return;
  }
#endif
  bool at_rest = !pos[0] && !pos[1] && !pos[2] && !tgt[0] && !tgt[1] && !tgt[2];  // nothing to ease home
  if (enabled && !manual && !at_rest && !watchdog && cfg_watchdog_ms && (uint32_t)(millis() - last_setpoint_ms) > cfg_watchdog_ms) {
    watchdog = true;  // host silent: ease home at the configured speed and acceleration
    tgt[0] = tgt[1] = tgt[2] = 0;
  }
  if (!enabled || estop) return;
  for (uint8_t i = 0; i < 3; i++) {
    int32_t err = (int32_t)tgt[i] - pos[i];
    int32_t v = vel[i];
    if (err == 0) { vel[i] = 0; acc[i] = 0; continue; }  // arrived (the profile brakes before it)
    int32_t stop = (v * v) / (2 * cfg_max_accel);  // stopping distance [microsteps]
    int32_t dir = err > 0 ? 1 : -1;
    bool towards = (v >= 0) == (err > 0);
    if (!towards || (err > 0 ? err : -err) > stop) v += dir * dv_per_tick;      // speed up towards the target
    else v -= (v > 0 ? 1 : -1) * dv_per_tick;                                    // brake
    if (v > cfg_max_speed) v = cfg_max_speed;
    if (v < -cfg_max_speed) v = -cfg_max_speed;
    vel[i] = v;
    acc[i] += v;
    int8_t step = 0;
    if (acc[i] >= (int32_t)TICK_HZ) { acc[i] -= TICK_HZ; step = 1; }
    else if (acc[i] <= -(int32_t)TICK_HZ) { acc[i] += TICK_HZ; step = -1; }
    if (step && (step > 0) != (err > 0)) { vel[i] = 0; acc[i] = 0; step = 0; }  // never step away from the target
    if (step) {
      int16_t np = pos[i] + step;
      // beyond the soft limit only on the way back in (after homing, the switch sits outside the range)
      if ((np > cfg_soft_limit && step > 0) || (np < -cfg_soft_limit && step < 0)) {
        vel[i] = 0; acc[i] = 0; limit_hit = true;
        continue;
      }
      if (triggered(i) && step < 0) {  // a limit switch in normal motion: stop this motor, latch the fault
        vel[i] = 0; acc[i] = 0; tgt[i] = pos[i]; limit_hit = true; switch_fault = true;
        continue;
      }
      pulse(i, step);
    }
  }
}

void setup() {
  for (uint8_t i = 0; i < 3; i++) {
    pinMode(STEP_PIN[i], OUTPUT);
    pinMode(DIR_PIN[i], OUTPUT);
    digitalWrite(STEP_PIN[i], LOW);
  }
  pinMode(ENABLE_PIN, OUTPUT);
  set_enabled(false);
#if P3DOF_SWITCHES
  for (uint8_t i = 0; i < 3; i++) pinMode(HOME_PIN[i], INPUT_PULLUP);
#endif
#if P3DOF_ESTOP_INPUT
  pinMode(ESTOP_PIN, INPUT_PULLUP);
#endif
  Serial.begin(115200);
}

void loop() {
  static uint32_t next_tick = micros();
  while (Serial.available()) parse((uint8_t)Serial.read());
  if ((int32_t)(micros() - next_tick) >= 0) {
    next_tick += TICK_US;
    motion_tick();
  }
}
