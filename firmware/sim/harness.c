/* Run the p3dof controller firmware (.elf) on a simulated ATmega328P (simavr).
 *
 * UART0 is bridged to a pseudo-terminal (symlink /tmp/simavr-uart0, printed on start), so the
 * host driver talks to the real firmware over a real pty. STEP/DIR pins are watched: every rising
 * STEP edge counts +1 or -1 by its DIR level, and the counts are appended to a log every 20 ms of
 * simulated time ("t_s steps1 steps2 steps3"), so tests can check that the pulses the firmware
 * emits agree with the positions it reports. The simulation is paced to real time.
 *
 * Switches and e-stop (firmware built with P3DOF_SWITCHES / P3DOF_ESTOP_INPUT): the harness plays the
 * mechanics. Each shaft really sits at START[n] + (net pulses); motor n's homing switch (normally
 * closed: the pin reads LOW) opens (HIGH) while the shaft is at or below SWITCH_AT[n] ("none": a switch
 * that never trips, e.g. a broken lever). SIGUSR1 opens the e-stop loop (pin HIGH), SIGUSR2 closes it.
 *
 * usage: p3dof_sim FIRMWARE.elf [STEP_LOG] [--start A,B,C] [--switch-at A|none,B|none,C|none]
 */
#define _GNU_SOURCE
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_elf.h"

static volatile sig_atomic_t stop_flag = 0, estop_request = -1;
static long steps[3];
static int dir_level[3];
static long start[3], switch_at[3];
static int has_switch[3];
static avr_irq_t *switch_irq[3], *estop_irq;
static int switch_level[3] = {-1, -1, -1};

static void on_signal(int sig) { (void)sig; stop_flag = 1; }
static void on_usr1(int sig) { (void)sig; estop_request = 1; }
static void on_usr2(int sig) { (void)sig; estop_request = 0; }

static avr_t *g_avr;
static int estop_level = 0;

/* Drive the input pins from outside, overriding the firmware's pull-ups (what a closed switch does):
 * PB3 PB4 = switches 1 2, PC0 = switch 3, PC1 = e-stop; 1 = open (HIGH). */
static void drive_inputs(void) {
  avr_ioport_external_t b = {.name = 'B', .mask = (1 << 3) | (1 << 4),
                             .value = (uint8_t)(((switch_level[0] > 0) << 3) | ((switch_level[1] > 0) << 4))};
  avr_ioport_external_t c = {.name = 'C', .mask = (1 << 0) | (1 << 1),
                             .value = (uint8_t)((switch_level[2] > 0) | (estop_level << 1))};
  avr_ioctl(g_avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('B'), &b);
  avr_ioctl(g_avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('C'), &c);
  for (int m = 0; m < 3; m++) avr_raise_irq(switch_irq[m], switch_level[m] > 0 ? 1 : 0);
  avr_raise_irq(estop_irq, (uint32_t)estop_level);
}

static void update_switch(int m) {
  int open = has_switch[m] && start[m] + steps[m] <= switch_at[m];
  if (open != switch_level[m]) {
    switch_level[m] = open;
    drive_inputs();  /* NC switch: open = HIGH */
  }
}

static void step_cb(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  int m = (int)(intptr_t)param;
  if (value) steps[m] += dir_level[m] ? 1 : -1;
  if (value) update_switch(m);
}

static void parse3(const char *s, long out[3], int present[3]) {
  for (int m = 0; m < 3; m++) {
    if (present) present[m] = 1;
    if (strncmp(s, "none", 4) == 0) {
      if (present) present[m] = 0;
      out[m] = 0;
      s += 4;
    } else {
      out[m] = strtol(s, (char **)&s, 10);
    }
    if (*s == ',') s++;
  }
}

static void dir_cb(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  dir_level[(int)(intptr_t)param] = value ? 1 : 0;
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [STEP_LOG] [--start A,B,C] [--switch-at A,B,C]\n", argv[0]);
    return 2;
  }
  const char *log_path = NULL;
  for (int i = 2; i < argc; i++) {
    if (strcmp(argv[i], "--start") == 0 && i + 1 < argc) parse3(argv[++i], start, NULL);
    else if (strcmp(argv[i], "--switch-at") == 0 && i + 1 < argc) parse3(argv[++i], switch_at, has_switch);
    else log_path = argv[i];
  }
  elf_firmware_t f;
  memset(&f, 0, sizeof f);
  if (elf_read_firmware(argv[1], &f) != 0) {
    fprintf(stderr, "cannot read %s\n", argv[1]);
    return 1;
  }
  strcpy(f.mmcu, "atmega328p");  /* the Arduino .elf has no mmcu section */
  f.frequency = 16000000;
  avr_t *avr = avr_make_mcu_by_name(f.mmcu);
  if (!avr) return 1;
  avr_init(avr);
  avr_load_firmware(avr, &f);

  /* STEP D4 D6 D8 = PD4 PD6 PB0, DIR D5 D7 D9 = PD5 PD7 PB1 */
  const char port_step[3] = {'D', 'D', 'B'}, port_dir[3] = {'D', 'D', 'B'};
  const int pin_step[3] = {4, 6, 0}, pin_dir[3] = {5, 7, 1};
  for (int m = 0; m < 3; m++) {
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port_dir[m]), pin_dir[m]), dir_cb,
                            (void *)(intptr_t)m);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port_step[m]), pin_step[m]), step_cb,
                            (void *)(intptr_t)m);
  }

  /* homing switches D11 D12 A0 = PB3 PB4 PC0, e-stop A1 = PC1: all closed (LOW) to begin with */
  const char port_sw[3] = {'B', 'B', 'C'};
  const int pin_sw[3] = {3, 4, 0};
  g_avr = avr;
  for (int m = 0; m < 3; m++) switch_irq[m] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port_sw[m]), pin_sw[m]);
  estop_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), 1);
  for (int m = 0; m < 3; m++) update_switch(m);
  drive_inputs();

  static uart_pty_t pty;
  uart_pty_init(avr, &pty);
  uart_pty_connect(&pty, '0');
  printf("p3dof firmware on simulated ATmega328P @ 16 MHz; UART0 at %s (/tmp/simavr-uart0)\n", pty.port[0].slavename);
  fflush(stdout);

  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGUSR1, on_usr1);
  signal(SIGUSR2, on_usr2);
  FILE *log = log_path ? fopen(log_path, "w") : NULL;
  double t0 = now_s();
  avr_cycle_count_t next_log = 0, per_log = f.frequency / 50;
  int state = cpu_Running;
  while (!stop_flag && state != cpu_Done && state != cpu_Crashed) {
    state = avr_run(avr);
    if (estop_request >= 0) {
      estop_level = (int)estop_request; /* open (1) or close (0) the e-stop loop */
      drive_inputs();
      if (log)
        fprintf(log, "# estop %d at %.6f %ld %ld %ld\n", (int)estop_request, (double)avr->cycle / f.frequency,
                steps[0], steps[1], steps[2]);
      estop_request = -1;
    }
    double sim_t = (double)avr->cycle / f.frequency;
    if (avr->cycle >= next_log) {
      next_log += per_log;
      if (log) {
        fprintf(log, "%.3f %ld %ld %ld\n", sim_t, steps[0], steps[1], steps[2]);
        fflush(log);
      }
      double ahead = sim_t - (now_s() - t0);
      if (ahead > 0.001) usleep((useconds_t)(ahead * 1e6)); /* pace to real time */
    }
  }
  if (log) {
    fprintf(log, "%.3f %ld %ld %ld\n", (double)avr->cycle / f.frequency, steps[0], steps[1], steps[2]);
    fclose(log);
  }
  unlink("/tmp/simavr-uart0");
  fflush(stdout);
  _exit(state == cpu_Crashed ? 1 : 0); /* uart_pty_stop() can hang: leave without it */
}
