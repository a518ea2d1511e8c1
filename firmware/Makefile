# Firmware build with Debian's arduino-mk (packages: arduino-mk arduino-core-avr gcc-avr avr-libc)
# and the simavr harness (simavr libsimavr-dev libsimavrparts1).
#   make -C firmware            -> build-uno/p3dof_controller.elf / .hex
#   make -C firmware sim        -> sim/p3dof_sim (runs the .elf on a simulated ATmega328P)
BOARD_TAG     = uno
ARDUINO_DIR   = /usr/share/arduino
ARDMK_DIR     = /usr/share/arduino
AVR_TOOLS_DIR = /usr
TARGET        = p3dof_controller
LOCAL_INO_SRCS = p3dof_controller/p3dof_controller.ino
CXXFLAGS     += -DDECIMAL_DIG=__DECIMAL_DIG__ -I$(CURDIR)/p3dof_controller $(EXTRA_FLAGS)

include /usr/share/arduino/Arduino.mk

sim: sim/p3dof_sim

sim/p3dof_sim: sim/harness.c
	gcc -O2 -Wall -I/usr/include/simavr -o $@ $< -lsimavrparts -lsimavr -lpthread
