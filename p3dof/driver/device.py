"""``p3dof.driver.Device``: the host side of the serial protocol, built on :class:`p3dof.driver.link.Link`.

* handshakes (HELLO / HELLO_REPLY) and refuses a protocol mismatch or a configuration faster than
  the device steps; sends CONFIGURE, reads it back (CONFIG_REQUEST), sends the home (SET_HOME, v3)
  and enables, on every (re)connect (never re-enables after an e-stop);
* its own safety layer, independent of the IK: every setpoint is clamped to the motor limit and to
  ``max_rate`` times the time since the previous one, then queued on the link (non-blocking, the
  newest wins); e-stop is sent ahead of everything else;
* motion commands: home (with or without switches), park, move_to, manual mode; status and a report;
  closing parks the platform first. Use it as a context manager.

The link (port, threads, SEQ, retries, reconnection) is :mod:`p3dof.driver.link`; the pipeline sink
is :mod:`p3dof.driver.sink`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from p3dof.driver import protocol as P
from p3dof.driver.homing import home_config
from p3dof.driver.link import Link
from p3dof.driver.report import DeviceReport, DeviceStats
from p3dof.exceptions import (
    DeviceError,
    DeviceRefusedError,
    DeviceTimeout,
    InvalidInputError,
    ProtocolMismatchError,
)
from p3dof.model.actuators import Actuator, Actuators, Homing
from p3dof.model.limits import MotorLimits

if TYPE_CHECKING:
    from p3dof.model.rig import Rig

log = logging.getLogger("p3dof.driver")

__all__ = ["Device"]


class Device(Link):
    """Host driver for a p3dof motor controller.

    Args:
        url: pyserial URL: ``/dev/ttyACM0``, ``COM3``, ``/dev/pts/5`` (emulator), ``socket://127.0.0.1:5555``.
        baudrate: Serial speed (ignored by sockets and ptys).
        config: Device configuration sent after the handshake.
        limits: The safety clamp (:class:`p3dof.model.limits.MotorLimits`: position [rad], also sent as
            the device soft limit, and rate [rad/s]); default the paper's motors (+-45 deg, 180 deg/s).
        reset_wait: Seconds to wait after opening for the UNO's bootloader (default 2.0 on real
            serial ports, 0 otherwise).
        dtr: Set False to open without asserting DTR (no auto-reset on many Arduinos).
        timeout: No valid frame from the device for this long [s] -> reconnect (noise does not
            count as life).
        status_interval: STATUS_REQUEST period [s].
        enable: Enable the motors after connecting.
        max_backoff: Longest wait between reconnection attempts [s].
        retries: A command without an answer within ``retry_interval`` is sent again, up to this
            many times, with the same SEQ (the device answers a repeat without acting twice).
        retry_interval: Wait for a command's answer before repeating it [s].
        homing: Where crank 0 is and how to home (:class:`p3dof.model.actuators.Homing`, crank angles):
            on a protocol v3 link the host sends each motor's home (``actuators.to_steps(0)``: the
            rig's zero offsets) and the homing figures in steps (SET_HOME), so the device's park,
            homing, watchdog ease and HOMED are at crank 0; sent again when the zero offsets change
            (:meth:`set_zero_offsets`). None (default): nothing is sent; the device homes to its step 0.
        watchdog: The device watchdog [s] (no setpoint for this long while enabled: it eases home;
            0 switches it off, warned at every open); default the configuration's.

    The configuration sent (:attr:`cfg`) takes the steps per revolution and microsteps of the
    first motor, the soft limit covering ``limits.position`` on every motor, the speed and
    acceleration of ``config`` (without it: of the slowest motor) and the watchdog. The link's
    arguments are :class:`p3dof.driver.link.Link`'s.

    Raises:
        InvalidInputError: ``watchdog`` outside 0 .. 65.535 s.
    """

    REACH_STEPS = 1
    """:meth:`move_to` counts a goal reached with every shaft within this many microsteps of it."""

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        config: P.Config | None = None,
        limits: MotorLimits | None = None,
        actuators: Actuators | None = None,
        reset_wait: float | None = None,
        dtr: bool | None = None,
        timeout: float = 1.0,
        status_interval: float = 0.05,
        enable: bool = True,
        max_backoff: float = 5.0,
        retries: int = 5,
        retry_interval: float = 0.2,
        homing: Homing | None = None,
        watchdog: float | None = None,
        configure: bool = True,
    ) -> None:
        super().__init__(
            url,
            baudrate=baudrate,
            reset_wait=reset_wait,
            dtr=dtr,
            timeout=timeout,
            status_interval=status_interval,
            max_backoff=max_backoff,
            retries=retries,
            retry_interval=retry_interval,
        )
        self._limits = limits if limits is not None else MotorLimits()
        base = config or P.Config()
        if actuators is None:  # the configuration's steps, no gear, no offset
            actuators = Actuators.uniform(Actuator(full_steps_per_rev=base.steps_per_rev, microsteps=base.microsteps))
        self._actuators = actuators
        a0 = actuators[0]
        speed, accel = base.max_speed, base.max_accel
        if config is None:  # from the actuators: the slowest motor sets the device's planner
            speed = min(m.steps_per_s(m.max_speed) for m in actuators.motors)
            accel = min(m.steps_per_s(m.max_accel) for m in actuators.motors)
        watchdog_ms = base.watchdog_ms
        if watchdog is not None:
            if isinstance(watchdog, bool) or not (isinstance(watchdog, (int, float)) and 0.0 <= watchdog <= 65.535):
                raise InvalidInputError("watchdog", watchdog, "must be 0 (off) .. 65.535 s")
            watchdog_ms = round(watchdog * 1000)
        self._cfg = P.Config(
            a0.full_steps_per_rev,
            a0.microsteps,
            actuators.soft_limit_steps(self._limits.position),
            speed,
            accel,
            watchdog_ms,
        )
        self.want_enabled = enable
        self.configure_on_connect = bool(configure)
        """False: the handshake stops after HELLO (a status query that must work even with a
        configuration the device would refuse: ``p3dof device status`` shows the mismatch); nothing
        can be streamed then."""
        self._last_sp: np.ndarray | None = None  # last setpoint [rad] that passed the safety layer
        self._last_sp_t = 0.0
        self.device_config: P.Config | None = None
        self.homing = homing
        self._home_sent: P.HomeConfig | None = None  # what the device holds (SET_HOME acknowledged)

    @property
    def cfg(self) -> P.Config:
        """The configuration sent (CONFIGURE) on every (re)connect: the actuators' steps, the
        soft limit covering :attr:`limits`, the planner's speed and acceleration, the watchdog."""
        return self._cfg

    @property
    def limits(self) -> MotorLimits:
        """The safety clamp (position [rad], rate [rad/s]) given at construction."""
        return self._limits

    @property
    def actuators(self) -> Actuators:
        """Steps <-> crank angles of the three motors (gear, direction, zero offset)."""
        return self._actuators

    def set_zero_offsets(self, offsets: Sequence[float] | np.ndarray) -> None:
        """New zero offsets [rad] (3,), e.g. what levelling found: angles are counted from them and,
        with :attr:`homing`, the new home is sent (SET_HOME) before the next park or home. The
        configuration (:attr:`cfg`, its soft limit) stays what the device runs with.

        Raises:
            InvalidInputError: Not 3 finite angles.
        """
        o = np.asarray(offsets, float).reshape(-1)
        if o.shape != (3,) or not np.isfinite(o).all():
            raise InvalidInputError("zero offsets", offsets, "must be 3 finite angles [rad]")
        self._actuators = self._actuators.with_offsets(o)

    @property
    def step_angle(self) -> float:
        """The coarsest crank step of the three motors [rad] (one microstep through its gear)."""
        return max(m.crank_step for m in self.actuators.motors)

    @classmethod
    def from_rig(cls, rig: Rig, url: str | None = None, **kw: Any) -> Device:
        """A device configured from a :class:`p3dof.model.rig.Rig`: its link, limits, actuators,
        homing and device watchdog (each overridden by a keyword given in ``kw``)."""
        lk = rig.link
        port = url or lk.port
        if not port:
            raise DeviceError("no device URL: give one or set [link] port in the rig file")
        kw.setdefault("baudrate", lk.baud)
        kw.setdefault("status_interval", lk.status_interval)
        kw.setdefault("homing", rig.homing)
        kw.setdefault("limits", rig.limits)
        kw.setdefault("actuators", rig.actuators)
        kw.setdefault("watchdog", lk.watchdog)
        return cls(port, **kw)

    # ---------------------------------------------------------------- connection
    def __enter__(self) -> Device:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Connect, handshake, configure (and enable).

        Raises:
            DeviceError: The port cannot be opened (the message says why and what to do), no
                answer, or the device refused the configuration.
            ProtocolMismatchError: The device speaks another protocol version.
        """
        if self.cfg.watchdog_ms == 0:
            log.warning(
                '%s: the device watchdog is OFF ([link] watchdog_ms = "off"): if this host stops sending, '
                "nothing eases the seat home",
                self.url,
            )
        super().open()

    def _on_connect(self) -> None:
        """The handshake, on every (re)connect: HELLO, CONFIGURE (read back), SET_HOME, ENABLE."""
        try:
            self.command(P.MsgType.HELLO, P.HELLO.pack(P.PROTOCOL_VERSION))
        except DeviceTimeout:
            raise DeviceTimeout(f"{self.url}: no HELLO_REPLY (is it a p3dof device, at this baud rate?)") from None
        h = self.hello
        assert h is not None
        if h.protocol not in P.SUPPORTED_VERSIONS:
            raise ProtocolMismatchError(P.PROTOCOL_VERSION, h.protocol, h.firmware)
        if not self.configure_on_connect:
            self.request_status()
            return
        rate = self.max_step_rate
        if rate is not None and self.cfg.max_speed > rate:
            raise DeviceError(
                f"{self.url}: the configuration asks {self.cfg.max_speed} microsteps/s per motor, the device "
                f"(firmware {'.'.join(map(str, h.firmware))}) steps at most {rate}; lower the speed or the "
                "microstepping"
            )
        self.command(P.MsgType.CONFIGURE, self.cfg.payload())
        self._verify_config()
        self._home_sent = None
        self._sync_home()
        if self.want_enabled and not self.estopped:
            self.command(P.MsgType.ENABLE)
        # the rate clamp starts from where the shafts really are, not from an assumed 0
        st = self.request_status()
        if st is not None:
            self._last_sp = self.actuators.from_steps(st.positions)
            self._last_sp_t = time.monotonic()

    def _verify_config(self) -> None:
        """Read back what the device runs with; refuse to stream to a device configured otherwise.

        Raises:
            DeviceError: The device reports another configuration than the one sent.
        """
        try:
            ans = self.command(P.MsgType.CONFIG_REQUEST)
        except DeviceRefusedError as e:
            if e.reason is P.Refusal.UNKNOWN_TYPE:  # firmware before CONFIG_REQUEST: nothing to compare
                log.warning("%s: the device cannot report its configuration (old firmware)", self.url)
                return
            raise
        _, got = P.decode_config(ans.payload)
        if got != self.cfg:
            diff = ", ".join(
                f"{k} {a} (device) vs {b} (rig)"
                for k, a, b in zip(
                    ("steps_per_rev", "microsteps", "soft_limit_steps", "max_speed", "max_accel", "watchdog_ms"),
                    got.as_tuple(),
                    self.cfg.as_tuple(),
                )
                if a != b
            )
            raise DeviceError(f"{self.url}: the device runs another configuration: {diff}; not streaming")
        self.device_config = got

    def home_config(self) -> P.HomeConfig | None:
        """:attr:`homing` in the device's steps (None without it); :class:`DeviceError` for figures
        the device cannot take (a switch on the wrong side, a speed above its step rate, a travel
        beyond 65535 steps)."""
        if self.homing is None:
            return None
        return home_config(self.homing, self.actuators, switches=self.has_switches, max_step_rate=self.max_step_rate)

    def _sync_home(self) -> None:
        """Send the home and homing figures (SET_HOME) when the device does not hold them yet, e.g.
        after the zero offsets changed; a device before protocol v3 cannot take them (warned once,
        when the rig's zero is not the device's step 0)."""
        cfg = self.home_config()
        if cfg is None or cfg == self._home_sent or self.hello is None:
            return
        if self.hello.protocol < 3:
            if cfg.home != (0, 0, 0) and self._home_sent is None:
                log.warning(
                    "%s: the device speaks protocol v%d: it parks and homes at its step 0 (crank %s deg), not at "
                    "the rig's zero; update the firmware (protocol v3)",
                    self.url,
                    self.hello.protocol,
                    "/".join(f"{math.degrees(a):.3f}" for a in self.actuators.from_steps((0, 0, 0))),
                )
            self._home_sent = cfg
            return
        self.command(P.MsgType.SET_HOME, cfg.payload())
        self._home_sent = cfg

    @property
    def home_steps(self) -> tuple[int, int, int]:
        """Where the device parks and homes [steps]: crank 0 once SET_HOME is acknowledged, else 0."""
        c = self._home_sent
        return c.home if c is not None and self.hello is not None and self.hello.protocol >= 3 else (0, 0, 0)

    def close(self, park: bool = True, park_timeout: float = 10.0) -> None:
        """Park (unless e-stopped or ``park=False``), disable and close the port."""
        if self._stop.is_set():
            return
        try:
            if park and not self.estopped and self._connected.is_set():
                self.park(timeout=park_timeout)
                self.command(P.MsgType.DISABLE)
        except DeviceError as e:
            log.warning("%s: could not park before closing: %s", self.url, e)
        finally:
            self._shutdown()

    # -------------------------------------------------------------------- motion
    @property
    def motor_limit(self) -> float:
        """Position clamp [rad]."""
        return self.limits.position

    @property
    def max_rate(self) -> float:
        """Rate clamp [rad/s]."""
        return self.limits.rate

    def safe(self, angles: object) -> np.ndarray:
        """The safety layer (:meth:`MotorLimits.clamp`): +-limit and the rate limit over the time
        since the previous setpoint (counted in 0.1 ms .. 100 ms) [rad]."""
        try:
            a = np.asarray(angles, float).reshape(-1)
        except (TypeError, ValueError):
            raise DeviceError(f"setpoint must be 3 finite angles [rad], got {angles!r}") from None
        if a.shape != (3,) or not np.isfinite(a).all():
            raise DeviceError(f"setpoint must be 3 finite angles [rad], got {angles!r}")
        now = time.monotonic()
        if self._last_sp is None:
            c = self.limits.clamp(a)
        else:
            c = self.limits.clamp(a, self._last_sp, min(max(now - self._last_sp_t, 1e-4), 0.1))
        inside = np.clip(a, -self.limits.position, self.limits.position)
        if np.any(inside != a):
            self.stats.clamped_limit += 1
        if np.any(c.angles != inside):
            self.stats.clamped_rate += 1
        self._last_sp, self._last_sp_t = c.angles, now
        return c.angles

    def config_problem(self) -> str | None:
        """Why the device would refuse this host's configuration (its step rate, from HELLO), or None."""
        rate = self.max_step_rate
        if rate is not None and self.cfg.max_speed > rate:
            return (
                f"the rig asks {self.cfg.max_speed} microsteps/s per motor, the device steps at most {rate}: "
                "run, jog, home and park will refuse it (lower [actuators] max_speed_deg_s or the microstepping)"
            )
        return None

    def send_setpoint(self, angles: object, arrival: float | None = None) -> np.ndarray:
        """Queue motor angles [rad] (non-blocking; the newest wins). Returns what was queued.

        ``arrival``: when the telemetry datagram behind these angles arrived [s, :func:`time.time`];
        the writer adds the latency to :attr:`frame_latency` when it has written their frame."""
        if self.estopped:
            raise DeviceError("e-stop active: reset_estop() first")
        if not self.configure_on_connect:
            raise DeviceError(f"{self.url}: opened for status only (configure=False): nothing is streamed")
        c = self.safe(angles)
        lim = self.cfg.soft_limit_steps
        # the nearest steps inside the limit (a limit that is not a whole number of steps rounds in)
        s1, s2, s3 = (max(-lim, min(lim, s)) for s in self.actuators.to_steps_within(c, self.limits.position))
        steps = (s1, s2, s3)
        self._queue(steps, arrival)
        return self.actuators.from_steps(steps)

    def estop(self) -> None:
        """Stop at once: dropped pending setpoint, ESTOP ahead of anything queued."""
        self.estopped = True
        self._drop_queued()
        self.command(P.MsgType.ESTOP)

    def reset_estop(self, enable: bool = True) -> None:
        self.command(P.MsgType.RESET_ESTOP)
        self.estopped = False
        self._last_sp = None
        if enable:
            self.command(P.MsgType.ENABLE)

    def enable(self) -> None:
        self.command(P.MsgType.ENABLE)

    def manual(self, on: bool = True) -> None:
        """Enter (or leave) manual mode: the device's streaming watchdog is suspended, so a jogged
        motor holds its position; limits and e-stop stay. Leave it with ``manual(False)`` and park."""
        self.command(P.MsgType.MANUAL, bytes([1 if on else 0]))

    def disable(self) -> None:
        self.command(P.MsgType.DISABLE)

    @property
    def max_step_rate(self) -> int | None:
        """The most microsteps/s the device gives each motor, all three stepping at once (its HELLO
        reply, protocol v2); None before the handshake or from a v1 device (which does not say)."""
        return None if self.hello is None else self.hello.max_step_rate

    @property
    def has_switches(self) -> bool:
        """The device homes to switches (HELLO capability)."""
        return self.hello is not None and bool(self.hello.capabilities & P.Capability.HOME_SWITCHES)

    def home(self, wait: bool = True, timeout: float = 10.0) -> bool:
        """HOME: with homing switches the device seeks each switch (fast, back off, slow), learns where
        it is and goes to zero; without, it goes to its step 0. True when at zero within ``timeout``.

        Raises:
            DeviceError: Homing failed: a motor's switch never triggered (the device went limp).
        """
        self._sync_home()
        self.command(P.MsgType.HOME)
        self._last_sp = self.actuators.from_steps(self.home_steps)
        if not wait:
            return True
        end = time.monotonic() + timeout
        if self.has_switches:
            while time.monotonic() < end:
                s = self.request_status()
                if s is not None and not s.has(P.Flags.HOMING):
                    if s.homing_failed:
                        raise DeviceError(
                            f"{self.url}: homing failed: motor {s.homing_failed}'s switch never triggered "
                            "(check its wiring and lever); the drivers are disabled"
                        )
                    break
                time.sleep(0.05)
        self._last_sp = None  # the device moved by itself: the rate clamp restarts from its report
        return self.wait_until_home(max(0.0, end - time.monotonic()))

    def park(self, timeout: float = 10.0) -> bool:
        """Ease to 0 within the rate limits (PARK command), wait until there."""
        self._drop_queued()
        self._sync_home()
        self.command(P.MsgType.PARK)
        self._last_sp = self.actuators.from_steps(self.home_steps)
        return self.wait_until_home(timeout)

    def wait_until_home(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.request_status()
            if s is not None and s.positions == self.home_steps:
                return True
            time.sleep(0.02)
        return False

    @property
    def positions(self) -> np.ndarray | None:
        """Latest reported shaft angles [rad]."""
        s = self.status
        return None if s is None else self.actuators.from_steps(s.positions)

    def move_to(self, angles: object, timeout: float = 10.0, poll: float = 0.01, settle: float = 0.3) -> bool:
        """Stream setpoints towards ``angles`` [rad] within the rate limit until the shafts are on
        the goal; True if reached within ``timeout`` [s].

        The goal is the nearest whole step inside the position limit
        (:meth:`Actuators.to_steps_within`: a limit that is not a whole number of steps rounds
        inwards; angles beyond it are clamped first). Reached means every shaft within one
        microstep of it (:attr:`REACH_STEPS`), once the rate-limited setpoints have arrived there;
        it then waits up to ``settle`` [s] more for the shafts to land on the goal exactly, so the
        positions read afterwards are final."""
        lim = self.limits.position
        goal = self.actuators.quantise_within(self.limits.clamp(np.asarray(angles, float)).angles, lim)
        want = self.actuators.to_steps_within(goal, lim)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            sent = self.send_setpoint(goal)
            time.sleep(poll)
            st = self.status
            if (
                self.actuators.to_steps_within(sent, lim) == want
                and st is not None
                and all(abs(int(p) - w) <= self.REACH_STEPS for p, w in zip(st.positions, want))
            ):
                until = time.monotonic() + settle
                while tuple(st.positions) != want and time.monotonic() < until:
                    self.send_setpoint(goal)
                    time.sleep(poll)
                    st = self.status or st
                return True
        return False

    def report(self) -> DeviceReport:
        """Host counters, the latest STATUS and the handshake as a :class:`DeviceReport`."""
        s = self.status
        rep = DeviceReport(host=DeviceStats(**self.stats.__dict__))
        if s is not None:
            rep.device_accepted = s.accepted
            rep.device_rejected = s.rejected
            rep.device_lost = s.lost
            rep.device_crc_errors = s.crc_errors
            rep.device_framing_errors = s.framing_errors
            rep.flags = [f.name or "" for f in P.Flags if s.flags & f]
            if s.homing_failed:
                rep.flags.append(f"HOMING_FAILED(motor {s.homing_failed})")
            rep.switches = [f"motor{n}" for n in (1, 2, 3) if s.switch(n)] + (["estop"] if s.estop_input else [])
            pos = self.positions
            rep.positions_deg = [] if pos is None else [math.degrees(x) for x in pos]
        if self.hello is not None:
            rep.firmware = ".".join(map(str, self.hello.firmware))
            rep.protocol = self.hello.protocol
            rep.max_step_rate = self.hello.max_step_rate
        return rep
