// p3dof controller firmware: build-time configuration. Override any of these on the command line,
// e.g. `make -C firmware EXTRA_FLAGS="-DP3DOF_SWITCHES=1 -DP3DOF_ESTOP_INPUT=1"`.
#pragma once

// Homing / limit switches, one per motor, wired NORMALLY CLOSED between the pin and GND (the pin's
// pull-up reads HIGH when the switch opens: a broken wire reads "triggered", which is the safe side).
#ifndef P3DOF_SWITCHES
#define P3DOF_SWITCHES 0
#endif
#define HOME_PIN_1 11  // PB3
#define HOME_PIN_2 12  // PB4
#define HOME_PIN_3 A0  // PC0
// Where each switch trips, in microsteps from the crank's zero (negative: below zero).
#ifndef HOME_SWITCH_AT
#define HOME_SWITCH_AT {-210, -210, -210}
#endif
#define HOME_SEEK_SPEED 400      // microsteps/s towards the switch
#define HOME_SLOW_SPEED 100      // microsteps/s for the second, precise approach
#define HOME_BACKOFF 40          // microsteps off the switch between the two approaches
#ifndef HOME_MAX_TRAVEL
#define HOME_MAX_TRAVEL 1200     // microsteps of seeking before the motor's homing fails
#endif

// Hardware e-stop: a NORMALLY CLOSED loop between the pin and GND; opening it latches ESTOP within one
// planner tick (0.5 ms) and disables the drivers, independent of the host.
#ifndef P3DOF_ESTOP_INPUT
#define P3DOF_ESTOP_INPUT 0
#endif
#define ESTOP_PIN A1  // PC1
