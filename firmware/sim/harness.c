/* Run the p3dof controller firmware (.elf) on a simulated ATmega328P (simavr).
 *
 * UART0 is bridged to a pseudo-terminal (symlink /tmp/simavr-uart0, printed on start), so the
 * host driver talks to the real firmware over a real pty. STEP/DIR pins are watched: every rising
 * STEP edge counts +1 or -1 by its DIR level, and the counts are appended to a log every 20 ms of
 * simulated time ("t_s steps1 steps2 steps3"), so tests can check that the pulses the firmware
 * emits agree with the positions it reports. The simulation is paced to real time.
 *
 * usage: p3dof_sim FIRMWARE.elf [STEP_LOG]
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

static volatile sig_atomic_t stop_flag = 0;
static long steps[3];
static int dir_level[3];

static void on_signal(int sig) { (void)sig; stop_flag = 1; }

static void step_cb(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  int m = (int)(intptr_t)param;
  if (value) steps[m] += dir_level[m] ? 1 : -1;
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
    fprintf(stderr, "usage: %s FIRMWARE.elf [STEP_LOG]\n", argv[0]);
    return 2;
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

  static uart_pty_t pty;
  uart_pty_init(avr, &pty);
  uart_pty_connect(&pty, '0');
  printf("p3dof firmware on simulated ATmega328P @ 16 MHz; UART0 at %s (/tmp/simavr-uart0)\n", pty.port[0].slavename);
  fflush(stdout);

  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  FILE *log = argc > 2 ? fopen(argv[2], "w") : NULL;
  double t0 = now_s();
  avr_cycle_count_t next_log = 0, per_log = f.frequency / 50;
  int state = cpu_Running;
  while (!stop_flag && state != cpu_Done && state != cpu_Crashed) {
    state = avr_run(avr);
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
