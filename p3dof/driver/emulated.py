"""The emulated device: the p3dof protocol in Python with the stepper model behind it.

:class:`EmulatedDevice` behaves like the firmware on the UNO would: answers HELLO, takes CONFIGURE,
ENABLE, SETPOINT, HOME, PARK, ESTOP, reports STATUS with its error counters, enforces its own soft
limits and a watchdog (no setpoint for ``watchdog_ms`` while enabled -> flag WATCHDOG and ease
home); with switches it homes to them, with an e-stop input it latches ESTOP when the loop opens.
It is independent of the transport (``receive(bytes) -> bytes``): :class:`p3dof.driver.emulator.Emulator`
serves it on a pty or a TCP port.
"""

from __future__ import annotations

import csv
import math
import threading
import time
from pathlib import Path

from p3dof.driver import protocol as P
from p3dof.model.actuators import Actuator
from p3dof.runtime.motor import StepperBank, StepperSettings

__all__ = ["CAPABILITIES", "FIRMWARE_VERSION", "MAX_STEP_RATE", "EmulatedDevice"]

FIRMWARE_VERSION = (0, 3, 0)
MAX_STEP_RATE = 25_000
"""Microsteps/s per motor the emulated device reports (protocol v2) and accepts in CONFIGURE: the
firmware's default (config.h: STEP_TICK_HZ 50 kHz / 2)."""
CAPABILITIES = int(
    P.Capability.STATUS_STREAM
    | P.Capability.SOFT_LIMITS
    | P.Capability.WATCHDOG
    | P.Capability.HOMING
    | P.Capability.RETRANSMIT
)


class EmulatedDevice:
    """The device logic, independent of the transport: ``receive(bytes) -> bytes`` to send back."""

    HOME_SEEK_SPEED = 400  # microsteps/s, as the firmware's config.h
    HOME_SLOW_SPEED = 100
    HOME_BACKOFF = 40
    HOME_MAX_TRAVEL = 1200

    def __init__(
        self,
        protocol_version: int = P.PROTOCOL_VERSION,
        log_path: str | Path | None = None,
        config: P.Config | None = None,
        switches: tuple[int | None, int | None, int | None] | None = None,
        start: tuple[int, int, int] = (0, 0, 0),
        estop_input: bool = False,
        max_step_rate: int = MAX_STEP_RATE,
    ) -> None:
        """``switches``: per motor, the microstep (from the zero) where its normally-closed homing
        switch trips (None: a switch that never trips), or None for a device without switches;
        ``start``: where the shafts really are at power-up, in microsteps from the zero (the device
        counts from 0 wherever that is); ``estop_input``: the device has a hardware e-stop loop;
        ``max_step_rate``: the most microsteps/s per motor it steps (HELLO, protocol v2) and accepts
        as CONFIGURE's max speed (more: NACK BAD_VALUE)."""
        self.protocol_version = protocol_version
        self.max_step_rate = int(max_step_rate)
        self.switches = switches
        self.start = list(start)
        self.has_estop_input = estop_input
        self.estop_loop_open = False
        self.homing = False
        self.switch_fault = False
        self.homing_failed = 0
        self._home: list[list[float]] = [[0, 0.0, 0.0] for _ in range(3)]  # phase, travel, step accumulator
        # where crank 0 is and how to home (protocol v3 SET_HOME); until then step 0 and config.h's
        # figures, with the switch positions of ``switches``
        sw = tuple(x if x is not None else -210 for x in switches) if switches is not None else (-210,) * 3
        self.home_config = P.HomeConfig(
            (0, 0, 0),
            (int(sw[0]), int(sw[1]), int(sw[2])),
            (self.HOME_SEEK_SPEED,) * 3,
            (self.HOME_SLOW_SPEED,) * 3,
            (self.HOME_BACKOFF,) * 3,
            (self.HOME_MAX_TRAVEL,) * 3,
        )
        self.home_pulses = [0, 0, 0]
        self.parser = P.Parser()
        self.config = config or P.Config()
        self.configured = False
        self.enabled = False
        self.homed = False
        self.estop = False
        self.watchdog = False
        self.limit_hit = False
        self.manual = False
        self.target = [0, 0, 0]
        self.accepted = 0
        self.rejected = 0
        self.lost = 0
        self.frames_ok = 0
        self.last_seq = 0
        self._expected: int | None = None
        self._last_command: tuple[int, int, bytes] | None = None  # (seq, type, reply) for retransmissions
        self.duplicates = 0
        self._tx_seq = 0
        self._last_setpoint = time.monotonic()
        self._lock = threading.RLock()
        self._bank = self._make_bank()
        self._log = None
        self._log_writer = None
        self._t0 = time.monotonic()
        if log_path:
            self._log = open(log_path, "w", newline="")  # noqa: SIM115 - closed in close()
            self._log_writer = csv.writer(self._log)
            self._log_writer.writerow(
                [
                    "t_s",
                    "seq",
                    "target1_steps",
                    "target2_steps",
                    "target3_steps",
                    "pos1_steps",
                    "pos2_steps",
                    "pos3_steps",
                ]
            )

    def _make_bank(self) -> StepperBank:
        c = self.config
        step = 2 * math.pi / (c.steps_per_rev * c.microsteps)
        drive = Actuator(full_steps_per_rev=c.steps_per_rev, microsteps=c.microsteps)
        return StepperBank(StepperSettings(drive, c.max_speed * step, c.max_accel * step))

    @property
    def step_angle(self) -> float:
        return 2 * math.pi / (self.config.steps_per_rev * self.config.microsteps)

    @property
    def positions(self) -> list[int]:
        return [int(x) for x in self._bank.steps]

    def new_connection(self) -> None:
        """A host connected afresh (TCP): parse from a clean state, the SEQ books start over (its
        first command is not a retransmission of the previous host's last one, even with the same SEQ)."""
        with self._lock:
            self.parser.reset()
            self._expected = None
            self._last_command = None

    def close(self) -> None:
        if self._log:
            self._log.close()
            self._log = None

    # ------------------------------------------------------------------ simulation
    def real_position(self, n: int) -> int:
        """Where shaft n (0-based) really is, in microsteps from the zero (the switches see this)."""
        return self.start[n] + self.positions[n]

    def switch_triggered(self, n: int) -> bool:
        sw = self.switches
        return sw is not None and sw[n] is not None and self.real_position(n) <= sw[n]  # type: ignore[operator]

    def open_estop_loop(self, open_: bool = True) -> None:
        """The hardware e-stop (an open loop latches ESTOP at the next tick)."""
        self.estop_loop_open = open_

    def _estop_now(self) -> None:
        self.estop = True
        self.enabled = False
        self.homing = False
        self.target = self.positions  # stop where it is, at once
        self._bank.velocity[:] = 0.0

    def _step(self, n: int, d: int) -> None:
        self._bank.steps[n] += d
        self._bank._pos[n] = self._bank.steps[n] * self.step_angle
        self._bank.velocity[n] = 0.0

    def _homing_tick(self, dt: float) -> None:
        done = True
        assert self.switches is not None
        for n in range(3):
            h = self._home[n]
            if h[0] == 4:
                continue
            done = False
            trig = self.switch_triggered(n)
            if h[0] == 1 and trig:
                h[0], h[1] = 2, 0
                continue
            hc = self.home_config
            if h[0] == 2 and not trig and h[1] >= hc.backoff[n]:
                h[0], h[1] = 3, 0
                continue
            if h[0] == 3 and trig:
                at = hc.switch_at[n]  # where the device believes the switch is (SET_HOME)
                self.start[n] += self.positions[n] - at  # now the counter is the rig's frame
                self._bank.steps[n] = at
                self._bank._pos[n] = at * self.step_angle
                h[0] = 4
                continue
            if h[1] >= hc.max_travel[n]:
                self.homing = False
                self.homing_failed = n + 1
                self.enabled = False
                self.target = self.positions
                return
            h[2] += (hc.reseek_speed[n] if h[0] == 3 else hc.seek_speed[n]) * dt
            while h[2] >= 1.0 and (h[0] == 2 or h[1] < hc.max_travel[n]):
                h[2] -= 1.0
                self._step(n, 1 if h[0] == 2 else -1)
                self.home_pulses[n] += 1
                h[1] += 1
        if done:
            self.homing = False
            self.target = list(self.home_config.home)
            self._last_setpoint = time.monotonic()

    def tick(self, dt: float) -> None:
        with self._lock:
            if self.has_estop_input and self.estop_loop_open and not self.estop:
                self._estop_now()
            if self.homing:
                if self.enabled and not self.estop:
                    self._homing_tick(dt)
                return
            home = list(self.home_config.home)
            at_rest = self.target == home and self.positions == home
            if (
                self.enabled
                and not self.manual
                and not at_rest  # resting at zero there is nothing to ease home: no alarm
                and not self.watchdog
                and self.config.watchdog_ms > 0  # 0 = off, as in the firmware (protocol.Config)
                and time.monotonic() - self._last_setpoint > self.config.watchdog_ms / 1000.0
            ):
                self.watchdog = True
                self.target = list(home)
            if self.enabled and not self.estop:
                before = list(self.positions)
                self._bank.update([t * self.step_angle for t in self.target], dt)
                for n in range(3):  # a limit switch in normal motion stops that motor and latches
                    if self.positions[n] < before[n] and self.switch_triggered(n):
                        sw = self.switches[n] if self.switches is not None else None
                        # stop where the switch opened (a long tick may have carried it further)
                        if sw is not None:
                            self._step(n, max(0, sw - self.start[n] - self.positions[n]))
                        self.target[n] = self.positions[n]
                        self.limit_hit = self.switch_fault = True
            if self.target == home and self.positions == home:
                self.homed = True

    # ----------------------------------------------------------------- protocol
    def _frame(self, msg_type: int, payload: bytes = b"") -> bytes:
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        return P.encode_frame(msg_type, self._tx_seq, payload)

    def _ack(self, f: P.Frame) -> bytes:
        return self._frame(P.MsgType.ACK, P.ACK.pack(f.seq, f.type))

    def _nack(self, f: P.Frame, reason: P.Refusal) -> bytes:
        return self._frame(P.MsgType.NACK, P.NACK.pack(f.seq, f.type, int(reason)))

    def status(self) -> P.Status:
        flags = (
            (P.Flags.ENABLED if self.enabled else 0)
            | (P.Flags.HOMED if self.homed else 0)
            | (P.Flags.ESTOP if self.estop else 0)
            | (P.Flags.WATCHDOG if self.watchdog else 0)
            | (P.Flags.LIMIT_HIT if self.limit_hit else 0)
            | (P.Flags.CONFIGURED if self.configured else 0)
            | (P.Flags.MANUAL if self.manual else 0)
            | (P.Flags.HOMING if self.homing else 0)
        )
        inputs = sum(1 << n for n in range(3) if self.switch_triggered(n)) | (8 if self.estop_loop_open else 0)
        return P.Status(
            (self.positions[0], self.positions[1], self.positions[2]),
            (self.target[0], self.target[1], self.target[2]),
            flags,
            self.parser.crc_errors,
            self.parser.framing_errors,
            self.rejected,
            self.accepted,
            self.lost,
            self.last_seq,
            inputs,
            self.homing_failed,
        )

    @property
    def capabilities(self) -> int:
        c = CAPABILITIES
        if self.switches is not None:
            c |= P.Capability.HOME_SWITCHES
        if self.has_estop_input:
            c |= P.Capability.ESTOP_INPUT
        return int(c)

    def _hello(self, payload: bytes) -> P.HelloReply:
        """The answer to HELLO: a device of a known version answers in the host's version if it
        is older (a v1 host gets the v1 reply, without the step rate); an unknown version is
        reported as it is (the host refuses it)."""
        version = self.protocol_version
        if version in P.SUPPORTED_VERSIONS and payload:
            version = max(1, min(version, payload[0]))
        rate = self.max_step_rate if version >= 2 and version in P.SUPPORTED_VERSIONS else None
        return P.HelloReply(version, FIRMWARE_VERSION, self.capabilities, 3, rate)

    def receive(self, data: bytes) -> bytes:
        out = bytearray()
        with self._lock:
            for f in self.parser.feed(data):
                out += self._handle(f)
        return bytes(out)

    def _handle(self, f: P.Frame) -> bytes:
        self.frames_ok += 1
        if f.type == P.MsgType.HELLO:  # a host (re)starts its session: its SEQ books start over (as the firmware)
            self._expected = None
            self._last_command = None
        last = self._last_command
        if last is not None and f.type in P.COMMANDS and (f.seq, f.type) == last[:2]:
            # a retransmission of the last command (its answer was lost): answer again, do not act again
            self.duplicates += 1
            return last[2]
        if self._expected is not None and 0 < (self._expected - f.seq) & 0xFF < 128:
            pass  # a late frame (a retransmission whose original was lost and already counted as lost)
        else:
            if self._expected is not None:
                self.lost += (f.seq - self._expected) & 0xFF
            self._expected = (f.seq + 1) & 0xFF
        reply = self._dispatch(f)
        if f.type in P.COMMANDS:
            self._last_command = (f.seq, f.type, reply)
        return reply

    def _dispatch(self, f: P.Frame) -> bytes:
        T = P.MsgType
        try:
            if f.type == T.HELLO:
                return self._frame(T.HELLO_REPLY, self._hello(f.payload).payload())
            if f.type == T.STATUS_REQUEST:
                extended = self.switches is not None or self.has_estop_input
                return self._frame(T.STATUS, self.status().payload(with_inputs=extended))
            if f.type == T.SETPOINT:
                steps = P.decode_setpoint(f.payload)
                if self.estop:
                    self.rejected += 1
                    return self._nack(f, P.Refusal.ESTOP_ACTIVE)
                if not self.enabled:
                    self.rejected += 1
                    return self._nack(f, P.Refusal.NOT_ENABLED)
                if self.homing or self.switch_fault:  # homing, or a limit switch tripped: re-home first
                    self.rejected += 1
                    return self._nack(f, P.Refusal.OUT_OF_LIMITS)
                lim = self.config.soft_limit_steps
                if any(abs(s) > lim for s in steps):
                    self.rejected += 1
                    self.limit_hit = True
                    return self._nack(f, P.Refusal.OUT_OF_LIMITS)
                self.target = list(steps)
                self.accepted += 1
                self.last_seq = f.seq
                self.watchdog = False
                self.homed = False
                self._last_setpoint = time.monotonic()
                if self._log_writer:
                    self._log_writer.writerow([f"{time.monotonic() - self._t0:.4f}", f.seq, *steps, *self.positions])
                    if self.accepted % 100 == 0 and self._log is not None:
                        self._log.flush()
                return b""  # setpoints are not acknowledged one by one (STATUS counts them)
            if f.type == T.CONFIGURE:
                cfg = P.Config.decode(f.payload)
                if cfg.problems() or cfg.max_speed > self.max_step_rate:
                    return self._nack(f, P.Refusal.BAD_VALUE)
                self.config = cfg
                self.configured = True
                pos = [p * self.step_angle for p in self.positions]
                self._bank = self._make_bank()
                self._bank.reset(pos)
                return self._ack(f)
            if f.type == T.ENABLE:
                if self.estop:
                    return self._nack(f, P.Refusal.ESTOP_ACTIVE)
                self.enabled = True
                self.watchdog = False
                self._last_setpoint = time.monotonic()
                return self._ack(f)
            if f.type == T.DISABLE:
                self.enabled = False
                return self._ack(f)
            if f.type == T.HOME and self.switches is not None:
                if self.estop:
                    return self._nack(f, P.Refusal.ESTOP_ACTIVE)
                if not self.enabled:
                    return self._nack(f, P.Refusal.NOT_ENABLED)
                self._home = [[1, 0.0, 0.0] for _ in range(3)]
                self.home_pulses = [0, 0, 0]
                self.homing, self.homing_failed, self.limit_hit, self.switch_fault = True, 0, False, False
                return self._ack(f)
            if f.type in (T.HOME, T.PARK):
                if self.estop:
                    return self._nack(f, P.Refusal.ESTOP_ACTIVE)
                self.target = list(self.home_config.home)
                self._last_setpoint = time.monotonic()
                return self._ack(f)
            if f.type == T.ESTOP:
                self._estop_now()
                return self._ack(f)
            if f.type == T.RESET_ESTOP:
                if self.has_estop_input and self.estop_loop_open:
                    return self._nack(f, P.Refusal.ESTOP_ACTIVE)  # the loop is still open
                self.estop = self.switch_fault = False
                return self._ack(f)
            if f.type == T.MANUAL:
                if len(f.payload) != 1:
                    return self._nack(f, P.Refusal.BAD_LENGTH)
                self.manual = bool(f.payload[0])
                self._last_setpoint = time.monotonic()
                return self._ack(f)
            if f.type == T.SET_HOME and self.protocol_version >= 3:
                hc = P.HomeConfig.decode(f.payload)
                lim = self.config.soft_limit_steps
                if self.homing or hc.problems(self.max_step_rate) or any(abs(h) > lim for h in hc.home):
                    return self._nack(f, P.Refusal.BAD_VALUE)
                self.home_config = hc
                return self._ack(f)
            if f.type == T.CONFIG_REQUEST:
                self._tx_seq = (self._tx_seq + 1) & 0xFF
                return P.encode_config(self._tx_seq, f.seq, self.config)
        except P.ProtocolError:
            return self._nack(f, P.Refusal.BAD_LENGTH)
        except Exception:  # whatever a frame triggers, the device answers and lives on
            return self._nack(f, P.Refusal.BAD_VALUE)
        return self._nack(f, P.Refusal.UNKNOWN_TYPE)
