"""The documented rig file (``p3dof rig init``): every section with its defaults and a comment per
key. :func:`p3dof.model.rig.template` fills its ``[motor]`` table from the motor library."""

from __future__ import annotations

__all__ = ["TEMPLATE"]

TEMPLATE = """\
# p3dof rig file: one per physical rig. Check it with `p3dof rig check FILE`.
# NOTE: the defaults below are the paper's rig (Table I) on direct drive, and its motors cannot hold a
# seated person (`p3dof rig check` says so first, exit 6; `p3dof size` agrees). Add a reduction before
# anyone sits on it: `p3dof size sample --rig FILE --write-fix NEW.toml` finds one and writes it
# (about 15:1 for a 34HS59 at 48 V; examples/rig-geared-34hs59.toml is such a file).
# Units are in the key names (mm, deg, s, ms). Every command that touches geometry, motors or the
# device takes --rig FILE (or $P3DOF_RIG, or ~/.config/p3dof/rig.toml); flags override this file.

[rig]
name = "my seat"

[geometry]
# Three motors at azimuth 0, 120, 240 deg around O (motor 1 in front of the driver), each turning a
# crank l1; a rod l2 joins it by a knee to a ball joint C_n on the plate (radius r).
R_mm = 281.33            # O to each motor axis A_n (base radius), 1 .. 1e5
r_mm = 230.0             # plate centre to each ball joint C_n (plate radius)
l1_mm = 90.0             # crank A_n B_n
l2_mm = 241.63           # rod B_n C_n (must span |R - l1 - r| at home)
motor_limit_deg = 45.0   # |crank angle| limit, the paper's eq. (14), 1 .. 90

[actuators]
# Defaults for the three motors; [actuators.motorN] tables override them per motor.
full_steps_per_rev = 200 # 200 for a 1.8 deg motor (the same for all three)
microsteps = 8           # driver microstepping: 1, 2, 4, ..., 128 (the same for all three)
gear_ratio = 1.0         # motor turns per crank turn (2.0 for a 2:1 reduction)
direction = 1            # 1, or -1 if positive steps lower the crank
zero_offset_deg = 0.0    # crank angle at the motor's step 0 (`p3dof device set-zero` measures it)
max_speed_deg_s = 180.0  # largest crank speed
max_accel_deg_s2 = 1800.0

# [actuators.motor2]
# direction = -1

[homing]
# HOME: without switches the device goes to crank 0 (the zero offsets above); with homing switches
# (firmware P3DOF_SWITCHES=1) each motor seeks its switch towards negative steps, backs off,
# re-seeks slowly, then knows where it is and goes to crank 0. Sent to the device in steps.
# The defaults:
# seek_speed_deg_s = 90.0   # crank speed towards the switch (at most max_speed_deg_s: the default is cut to it)
# reseek_speed_deg_s = 22.5 # the second, precise approach
# backoff_deg = 9.0         # off the switch between the two approaches
# max_travel_deg = 120.0    # a seek this long without the switch: homing fails, the drivers go limp
# switch_at_deg = -47.25    # crank angle where the switch opens (or [m1, m2, m3]), on the side of
#                           # negative steps (direction = -1: positive, +47.25 by default)

@MOTOR@
[payload]
mass_kg = 95.0           # seat + driver on the plate
com_height_m = 0.30      # their centre of mass above the seat pan

[vr]
# For VR motion compensation (--pose-out oxrmc://flypt, docs/vr.md): the centre of rotation the
# seat's achieved pose is written at, from the plate centre (x forward, y left, z up), and where your
# headset is (eyes) in the same frame; `p3dof vr-setup` prints OpenXR-MotionCompensation's settings.
cor_forward_mm = 0.0
cor_left_mm = 0.0
cor_up_mm = 0.0
# head_forward_mm = -150.0
# head_left_mm = 0.0
# head_up_mm = 750.0

[link]
port = ""                # /dev/ttyACM0, COM3, socket://127.0.0.1:5555 (the emulator)
baud = 115200
status_interval_s = 0.05 # STATUS request period
watchdog_ms = 500        # device watchdog: no setpoint for this long -> ease home (20..65535, or "off": warned)
grace_s = 2.0            # a link down for longer than this ends a run (exit 4)

[smc3]
# Only for --device smc3://PORT (an SMC3 board driving DC motors with pot feedback).
baud = 500000            # the SMC3 firmware's serial speed
# Per motor: the pot value (0..1023) at the crank's -limit and at +limit (swap them to reverse).
# [smc3.motor1]
# pot_at_min = 100
# pot_at_max = 923

[park]
heave_mm = 0.0           # the pose the platform parks at
roll_deg = 0.0
pitch_deg = 0.0

[cueing]
profile = "default"      # "default", a profile file (relative to this file), or a [cueing.profile] table

[cueing.sources]
# per source URL scheme, e.g. a calmer profile for Forza:
# forza = "calm.toml"

[solver]
name = "closed-form"     # closed-form, mink, newton, pinocchio-qp

[solver.options]

[cad]
# Part settings for `p3dof cad` (STEP, STL, DXF, the CAD check); all optional, in mm. The four
# numbers of [geometry] fix the joint centres; these give the parts their material. Defaults:
# base_thickness_mm = 10     plate_thickness_mm = 12    seat_offset_mm = 25 (plate above the balls)
# crank_thickness_mm = 15    crank_width_mm = 40        shaft_bore_mm = 14 (NEMA 34 shaft)
# knee_bore_mm = 26          knee_bolt_mm = 10          (a 6000 bearing, 10 x 26 x 8)
# rod_diameter_mm = 20       fork_cheek_mm = 8          side_gap_mm = 2
# ball_diameter_mm = 25      ball_stud_mm = 12          bolt_mm = 8.5
# seat_hole_mm = 8.5         seat_width_mm = 300        seat_depth_mm = 250 (seat-mount holes)
# motor_flange_mm = 86       motor_length_mm = 150      motor_bolt_square_mm = 69.58
# motor_bolt_mm = 5.5        motor_pilot_mm = 73        bracket_thickness_mm = 10
# flange_offset_mm = 30      motor_axis_height_mm = 120 base_margin_mm = 15   plate_margin_mm = 40
"""
"""The rig file's text with ``@MOTOR@`` where the ``[motor]`` table goes."""
