"""``p3dof.driver.Device``: the host side of the serial protocol over any pyserial URL.

* opens a device path, a pty, ``socket://HOST:PORT`` or ``loop://`` (``serial.serial_for_url``),
  waits out the UNO's DTR auto-reset on real serial ports (or opens with DTR off);
* handshakes (HELLO / HELLO_REPLY) and refuses a protocol mismatch;
* streams setpoints without blocking the caller: a one-slot queue, the newest setpoint wins (an
  overwritten one is counted as ``superseded``, never silently);
* reads STATUS in a background thread; no frame for ``timeout`` seconds means the link is down: it
  reconnects with exponential backoff and configures the device again (never re-enables after an
  e-stop);
* its own safety layer, independent of the IK: every setpoint is clamped to the motor limit and to
  ``max_rate`` times the time since the previous one; e-stop is sent ahead of everything else;
  closing parks the platform first. Use it as a context manager.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from p3dof.driver import protocol as P
from p3dof.exceptions import DeviceError, DeviceLostError, DeviceTimeout, ProtocolMismatchError
from p3dof.model.actuators import Actuator, Actuators, Homing
from p3dof.model.limits import MotorLimits
from p3dof.runtime.sinks import Sink

log = logging.getLogger("p3dof.driver")

__all__ = [
    "Device",
    "DeviceError",
    "DeviceLostError",
    "DeviceReport",
    "DeviceSink",
    "DeviceStats",
    "DeviceTimeout",
    "ProtocolMismatchError",
]


@dataclass
class DeviceStats:
    """Host-side counters of one :class:`Device`."""

    frames_sent: int = 0
    setpoints_sent: int = 0
    superseded: int = 0
    clamped_limit: int = 0
    clamped_rate: int = 0
    nacks: int = 0
    reconnects: int = 0
    write_errors: int = 0
    dropped_offline: int = 0
    retries: int = 0
    malformed: int = 0
    reader_errors: int = 0


@dataclass
class DeviceReport:
    """What the host knows of the device: its own counters, the device's STATUS, the handshake.

    Attributes:
        host: Host-side counters.
        firmware: Firmware version ``"major.minor.patch"`` (None before the handshake).
        protocol: Protocol version the device speaks.
        positions_deg: Latest reported shaft angles [deg].
        flags: Names of the device flags set.
        device_accepted, device_rejected, device_lost, device_crc_errors, device_framing_errors:
            The device's own counters (None before the first STATUS).
        switches: The inputs that read triggered ("motor1".."motor3", "estop"; devices with switches).
        max_step_rate: The device's maximum microsteps/s per motor (protocol v2 HELLO), else None.
    """

    host: DeviceStats
    firmware: str | None = None
    protocol: int | None = None
    positions_deg: list[float] | None = None
    flags: list[str] | None = None
    device_accepted: int | None = None
    device_rejected: int | None = None
    device_lost: int | None = None
    device_crc_errors: int | None = None
    device_framing_errors: int | None = None
    switches: list[str] | None = None
    max_step_rate: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """Flat plain data (host counters first) for JSON."""
        d: dict[str, Any] = {**self.host.__dict__}
        for k, v in self.__dict__.items():
            if k != "host" and v is not None:
                d["device_flags" if k == "flags" else k] = v
        return d


def _open_error(url: str, e: Exception) -> str:
    """One line saying why ``url`` cannot be opened and what to do."""
    import errno

    msg = str(e)
    no = getattr(e, "errno", None)
    if no == errno.EACCES or "Permission denied" in msg:
        return (
            f"cannot open {url}: permission denied; add yourself to the serial group "
            "(Linux: sudo usermod -aG dialout $USER, then log in again)"
        )
    if no == errno.ENOENT or "No such file" in msg or "could not open port" in msg:
        return f"cannot open {url}: no such port (is the board plugged in? list the ports with `python -m serial.tools.list_ports`)"
    if "Connection refused" in msg or no == errno.ECONNREFUSED:
        return f"cannot open {url}: connection refused (is the emulator or device server running?)"
    if "Device or resource busy" in msg or no == errno.EBUSY:
        return f"cannot open {url}: port busy (another program has it open)"
    return f"cannot open {url}: {msg or type(e).__name__}"


def _is_real_serial(url: str) -> bool:
    return "://" not in url and not url.startswith("/dev/pts/")


class Device:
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
            (``device level``). None (default): nothing is sent; the device homes to its step 0.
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
    ) -> None:
        self.url = url
        self.baudrate = baudrate
        self.limits = limits if limits is not None else MotorLimits()
        base = config or P.Config()
        if actuators is None:  # the configuration's steps, no gear, no offset
            actuators = Actuators.uniform(Actuator(full_steps_per_rev=base.steps_per_rev, microsteps=base.microsteps))
        self.actuators = actuators
        a0 = actuators[0]
        speed, accel = base.max_speed, base.max_accel
        if config is None:  # from the actuators: the slowest motor sets the device's planner
            speed = min(m.steps_per_s(m.max_speed) for m in actuators.motors)
            accel = min(m.steps_per_s(m.max_accel) for m in actuators.motors)
        self.cfg = P.Config(
            a0.full_steps_per_rev,
            a0.microsteps,
            actuators.soft_limit_steps(self.limits.position),
            speed,
            accel,
            base.watchdog_ms,
        )
        self.reset_wait = (2.0 if _is_real_serial(url) else 0.0) if reset_wait is None else reset_wait
        self.dtr = dtr
        self.timeout = timeout
        self.status_interval = status_interval
        self.want_enabled = enable
        self.max_backoff = max_backoff
        self.retries = int(retries)
        self.retry_interval = float(retry_interval)
        self.stats = DeviceStats()
        self.status: P.Status | None = None
        self.hello: P.HelloReply | None = None
        self.estopped = False
        self._port: Any = None
        self._seq = 0
        self._wlock = threading.Lock()
        self._slot: tuple[int, int, int] | None = None  # newest pending setpoint (steps)
        self._sending = False  # the writer holds a setpoint it has not written yet
        self._slot_cv = threading.Condition()
        self._last_sp: np.ndarray | None = None  # last setpoint [rad] that passed the safety layer
        self._last_sp_t = 0.0
        self._pending: dict[int, threading.Event] = {}
        self._answers: dict[int, P.Frame] = {}
        self._hello_event = threading.Event()
        # STATUS_REQUEST frames written and STATUS frames received: the link keeps order and each
        # request gets one reply, so a reply that answers ours is the n-th one (request_status).
        self._status_cv = threading.Condition()
        self._status_asked = 0
        self._status_got = 0
        self._last_rx = 0.0  # monotonic time of the last *valid* frame
        self._down_since: float | None = None  # link down since (monotonic), None while connected
        self._last_cmd_seq: int | None = None
        self._malformed_logged = 0
        self.device_config: P.Config | None = None
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._threads: list[threading.Thread] = []
        self.parser = P.Parser()
        self.homing = homing
        self._home_sent: P.HomeConfig | None = None  # what the device holds (SET_HOME acknowledged)

    @staticmethod
    def step_angle_for(cfg: P.Config) -> float:
        return 2 * math.pi / (cfg.steps_per_rev * cfg.microsteps)

    @property
    def step_angle(self) -> float:
        """The coarsest crank step of the three motors [rad] (one microstep through its gear)."""
        return max(m.crank_step for m in self.actuators.motors)

    @classmethod
    def from_rig(cls, rig: Any, url: str | None = None, **kw: Any) -> Device:
        """A device configured from a :class:`p3dof.model.rig.Rig`: its link, limits and actuators."""
        lk = rig.link
        port = url or lk.port
        if not port:
            raise DeviceError("no device URL: give one or set [link] port in the rig file")
        cfg = P.Config(watchdog_ms=round(lk.watchdog * 1000))
        kw.setdefault("baudrate", lk.baud)
        kw.setdefault("status_interval", lk.status_interval)
        kw.setdefault("homing", rig.homing)
        dev = cls(port, limits=rig.limits, actuators=rig.actuators, **kw)
        dev.cfg = P.Config(*dev.cfg.as_tuple()[:5], cfg.watchdog_ms)
        return dev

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
        try:
            self._connect()
        except DeviceError:
            raise
        except Exception as e:  # serial.SerialException, OSError, ValueError for a bad URL
            raise DeviceError(_open_error(self.url, e)) from None
        self._threads = [
            threading.Thread(target=self._reader, daemon=True, name="p3dof-dev-rx"),
            threading.Thread(target=self._writer, daemon=True, name="p3dof-dev-tx"),
        ]
        for t in self._threads:
            t.start()
        try:
            self._handshake()
        except Exception:
            self._shutdown()
            raise

    def _connect(self) -> None:
        import serial

        port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.02, do_not_open=True)
        if self.dtr is not None:
            port.dtr = self.dtr
        port.open()
        if self.reset_wait > 0:
            time.sleep(self.reset_wait)  # the UNO reboots when DTR is asserted
        port.reset_input_buffer()
        self.parser.reset()
        self._port = port
        self._last_rx = time.monotonic()

    def _handshake(self) -> None:
        try:
            self.command(P.MsgType.HELLO, P.HELLO.pack(P.PROTOCOL_VERSION))
        except DeviceTimeout:
            raise DeviceTimeout(f"{self.url}: no HELLO_REPLY (is it a p3dof device, at this baud rate?)") from None
        h = self.hello
        assert h is not None
        if h.protocol not in P.SUPPORTED_VERSIONS:
            raise ProtocolMismatchError(P.PROTOCOL_VERSION, h.protocol, h.firmware)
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
        self._down_since = None
        self._connected.set()

    def _verify_config(self) -> None:
        """Read back what the device runs with; refuse to stream to a device configured otherwise.

        Raises:
            DeviceError: The device reports another configuration than the one sent.
        """
        try:
            ans = self.command(P.MsgType.CONFIG_REQUEST)
        except DeviceError as e:
            if "UNKNOWN_TYPE" in str(e):  # firmware before CONFIG_REQUEST: nothing to compare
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
        hm, acts = self.homing, self.actuators.motors

        def dist(m: Actuator, angle: float) -> int:
            return max(1, round(m.gear_ratio * angle / m.step_angle))

        try:
            cfg = P.HomeConfig(
                self.actuators.to_steps(np.zeros(3)),
                self.actuators.to_steps(hm.switch_at),
                tuple(m.steps_per_s(hm.seek_speed) for m in acts),  # type: ignore[arg-type]
                tuple(m.steps_per_s(hm.reseek_speed) for m in acts),  # type: ignore[arg-type]
                tuple(dist(m, hm.backoff) for m in acts),  # type: ignore[arg-type]
                tuple(dist(m, hm.max_travel) for m in acts),  # type: ignore[arg-type]
            )
        except (ValueError, OverflowError) as e:
            raise DeviceError(f"[homing]: cannot convert to steps: {e}") from None
        if not self.has_switches:  # the switch positions mean nothing to it: keep them valid
            sw = tuple(min(s, h - 1) for s, h in zip(cfg.switch_at, cfg.home))
            cfg = P.HomeConfig(cfg.home, sw, cfg.seek_speed, cfg.reseek_speed, cfg.backoff, cfg.max_travel)  # type: ignore[arg-type]
        bad = cfg.problems(self.max_step_rate)
        if bad:
            raise DeviceError(
                "[homing] in steps (with the rig's microsteps, gear, direction and zero offsets): " + "; ".join(bad)
            )
        return cfg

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

    def _shutdown(self) -> None:
        self._stop.set()
        with self._slot_cv:
            self._slot_cv.notify_all()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2)
        if self._port is not None:
            with contextlib.suppress(Exception):  # best effort
                self._port.close()
            self._port = None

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

    # --------------------------------------------------------------------- I/O
    def _send(
        self, msg_type: int, payload: bytes = b"", waiter: threading.Event | None = None, seq: int | None = None
    ) -> int:
        """Write one frame; ``seq`` repeats an earlier frame's SEQ (a retransmission). Commands never
        get the SEQ of the previous command (that would read as a retransmission): such a number
        is spent on a STATUS_REQUEST first."""
        with self._wlock:
            port = self._port
            if port is None:
                raise DeviceError(f"{self.url}: not connected")
            frames: list[tuple[int, bytes]] = []
            if seq is None:
                self._seq = (self._seq + 1) & 0xFF
                if msg_type in P.COMMANDS and self._seq == self._last_cmd_seq:
                    frames.append((P.MsgType.STATUS_REQUEST, P.encode_frame(P.MsgType.STATUS_REQUEST, self._seq)))
                    self._seq = (self._seq + 1) & 0xFF
                seq = self._seq
                if msg_type in P.COMMANDS:
                    self._last_cmd_seq = seq
            if waiter is not None:  # registered before the frame leaves, so the answer cannot race it
                self._pending[seq] = waiter
            frames.append((msg_type, P.encode_frame(msg_type, seq, payload)))
            try:
                for kind, fr in frames:
                    port.write(fr)
                    self.stats.frames_sent += 1
                    if kind == P.MsgType.STATUS_REQUEST:
                        self._status_asked += 1
            except Exception as e:  # serial.SerialException, OSError
                self.stats.write_errors += 1
                raise DeviceError(f"{self.url}: write failed: {e}") from None
        return seq

    def command(self, msg_type: int, payload: bytes = b"", timeout: float | None = None) -> P.Frame:
        """Send a command and wait for its answer, repeating it (same SEQ) up to ``retries`` times.

        Args:
            timeout: Total time to wait [s] (default ``(retries + 1) * retry_interval``).

        Raises:
            DeviceTimeout: No answer after every try.
            DeviceError: The device refused (NACK, with the reason), or the link failed.
        """
        name = P.MsgType(msg_type).name
        tries = self.retries + 1
        per_try = self.retry_interval if timeout is None else max(timeout / tries, 1e-3)
        ev = self._hello_event if msg_type == P.MsgType.HELLO else threading.Event()
        ev.clear()
        seq = None
        for attempt in range(tries):
            seq = self._send(msg_type, payload, waiter=ev, seq=seq)
            if ev.wait(per_try):
                break
            if attempt + 1 < tries:
                self.stats.retries += 1
        else:
            self._pending.pop(seq, None)  # type: ignore[arg-type]
            raise DeviceTimeout(f"{self.url}: no answer to {name} after {tries} tries")
        if msg_type == P.MsgType.HELLO:
            self._pending.pop(seq, None)
            return P.Frame(P.MsgType.HELLO_REPLY, 0)
        ans = self._answers.pop(seq)
        if ans.type == P.MsgType.NACK:
            _, _, reason = P.decode_nack(ans.payload)
            raise DeviceError(f"{self.url}: device refused {name}: {reason.name}")
        return ans

    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                self._read_once()
            except Exception as e:  # the reader must not die: a failure is a lost link
                self.stats.reader_errors += 1
                log.warning("%s: reader error (%s); reconnecting", self.url, e)
                if not self._stop.is_set():
                    self._reconnect()

    def _read_once(self) -> None:
        port = self._port
        if port is None:
            time.sleep(0.01)
            return
        try:
            data = port.read(256)
        except Exception:  # link failure
            data = None
        if data:
            for f in self.parser.feed(data):
                if self._dispatch(f):
                    self._last_rx = time.monotonic()  # alive = a valid frame, not a byte
        # while (re)handshaking, give the handshake its retries before calling the link dead again
        limit = (
            self.timeout if self._connected.is_set() else self.timeout + 3 * (self.retries + 1) * self.retry_interval
        )
        silent = data is None or time.monotonic() - self._last_rx > limit
        if silent and not self._stop.is_set():
            self._reconnect()

    def _malformed(self, f: P.Frame, why: str) -> bool:
        self.stats.malformed += 1
        self._malformed_logged += 1
        if self._malformed_logged <= 3 or self._malformed_logged % 1000 == 0:
            log.warning(
                "%s: ignored malformed frame type 0x%02x (%s) [%d so far]", self.url, f.type, why, self.stats.malformed
            )
        return False

    def _dispatch(self, f: P.Frame) -> bool:
        """Handle one frame from the device; False (counted in ``stats.malformed``) if it is
        malformed or of an unknown type."""
        T = P.MsgType
        try:
            if f.type == T.STATUS:
                self.status = P.Status.decode(f.payload)
                with self._status_cv:
                    self._status_got = min(self._status_got + 1, self._status_asked)
                    self._status_cv.notify_all()
            elif f.type == T.HELLO_REPLY:
                self.hello = P.HelloReply.decode(f.payload)
                self._hello_event.set()
            elif f.type == T.ACK:
                seq, _ = P.decode_ack(f.payload)
                self._answer(seq, f)
            elif f.type == T.NACK:
                seq, _, _ = P.decode_nack(f.payload)
                self.stats.nacks += 1
                self._answer(seq, f)
            elif f.type == T.CONFIG:
                seq, _ = P.decode_config(f.payload)
                self._answer(seq, f)
            else:
                return self._malformed(f, "unknown type")
        except P.ProtocolError as e:
            return self._malformed(f, str(e))
        return True

    def _answer(self, seq: int, f: P.Frame) -> None:
        ev = self._pending.pop(seq, None)
        if ev is not None:
            self._answers[seq] = f
            ev.set()

    def _reconnect(self) -> None:
        self._connected.clear()
        if self._down_since is None:
            self._down_since = time.monotonic()
        backoff = 0.1
        while not self._stop.is_set():
            log.warning("%s: link lost, reconnecting", self.url)
            try:
                if self._port is not None:
                    self._port.close()
            except Exception:  # pragma: no cover
                pass
            self._port = None
            try:
                self._connect()
                threading.Thread(target=self._rehandshake, daemon=True).start()
                self.stats.reconnects += 1
                return
            except Exception as e:
                log.info("%s: reconnect failed (%s); retrying in %.1f s", self.url, e, backoff)
                self._stop.wait(backoff)
                backoff = min(self.max_backoff, backoff * 2)

    def _rehandshake(self) -> None:
        try:
            self._handshake()
        except DeviceError as e:
            log.warning("%s: handshake after reconnect failed: %s", self.url, e)

    def lost_for(self) -> float:
        """How long the link has been down [s] (0 while connected)."""
        d = self._down_since
        return 0.0 if d is None else time.monotonic() - d

    def _writer(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            with self._slot_cv:
                wait = max(0.0, next_status - time.monotonic())
                if self._slot is None:
                    self._slot_cv.wait(wait)
                steps, self._slot = self._slot, None
                self._sending = steps is not None
            try:
                if steps is not None:
                    if self._connected.is_set() and not self.estopped:
                        self._send(P.MsgType.SETPOINT, P.pack_setpoint(steps))
                        self.stats.setpoints_sent += 1
                    else:
                        self.stats.dropped_offline += 1  # link down or e-stop: counted, not sent
                    self._sending = False
                if time.monotonic() >= next_status and self._port is not None:
                    self._send(P.MsgType.STATUS_REQUEST)
                    next_status = time.monotonic() + self.status_interval
            except DeviceError:
                self._sending = False
                time.sleep(0.01)

    def flush(self, timeout: float = 1.0) -> bool:
        """Wait until the queued setpoint (if any) has been written; a status requested after this
        reflects every setpoint sent so far (the link keeps order)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._slot_cv:
                if self._slot is None and not self._sending:
                    return True
            time.sleep(0.001)
        return False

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

    def send_setpoint(self, angles: object) -> np.ndarray:
        """Queue motor angles [rad] (non-blocking; the newest wins). Returns what was queued."""
        if self.estopped:
            raise DeviceError("e-stop active: reset_estop() first")
        c = self.safe(angles)
        lim = self.cfg.soft_limit_steps
        # the nearest steps inside the limit (a limit that is not a whole number of steps rounds in)
        s1, s2, s3 = (max(-lim, min(lim, s)) for s in self.actuators.to_steps_within(c, self.limits.position))
        steps = (s1, s2, s3)
        with self._slot_cv:
            if self._slot is not None:
                self.stats.superseded += 1
            self._slot = steps
            self._slot_cv.notify()
        return self.actuators.from_steps(steps)

    def estop(self) -> None:
        """Stop at once: dropped pending setpoint, ESTOP ahead of anything queued."""
        self.estopped = True
        with self._slot_cv:
            self._slot = None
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
        with self._slot_cv:
            self._slot = None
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

    def request_status(self, timeout: float = 1.0) -> P.Status | None:
        """Ask for a STATUS and wait for the answer to this request (not a reply to an earlier,
        periodic one still on its way), up to ``timeout`` [s]; the latest status (or None)."""
        self._send(P.MsgType.STATUS_REQUEST)
        with self._status_cv:
            want = self._status_asked  # every request written so far, this one included
            if not self._status_cv.wait_for(lambda: self._status_got >= want, timeout):
                self._status_got = self._status_asked  # a request or reply was lost: count afresh
        return self.status

    @property
    def positions(self) -> np.ndarray | None:
        """Latest reported shaft angles [rad]."""
        s = self.status
        return None if s is None else self.actuators.from_steps(s.positions)

    def wait_connected(self, timeout: float) -> bool:
        return self._connected.wait(timeout)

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


class DeviceSink(Sink):
    """Pipeline sink that streams to a :class:`Device` (with the run's limits) and reports its
    measured positions.

    Args:
        url: The device's pyserial URL.
        grace: A link down for longer than this [s] raises :class:`DeviceLostError` from
            :meth:`write` (the pipeline ends the run: the platform's state is unknown).
        rig: A :class:`p3dof.model.rig.Rig`: actuators, link settings and the device watchdog come from it.
        **kw: Further :class:`Device` arguments.
    """

    name = "device"

    def __init__(self, url: str, grace: float = 2.0, rig: Any = None, **kw: Any) -> None:
        super().__init__()
        self.url = url
        self.grace = float(grace)
        self.rig = rig
        self.kw = kw
        self.device: Device | None = None

    def open(self, limits: MotorLimits) -> None:
        super().open(limits)
        if self.rig is not None:  # actuators, link and device watchdog from the rig file
            self.device = Device.from_rig(self.rig, self.url, **self.kw)
            self.device.limits = limits
        else:
            self.device = Device(self.url, limits=limits, **self.kw)
        self.device.open()
        self.name = f"device {self.url}"

    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray | None:
        dev = self.device
        assert dev is not None, "DeviceSink.write before open"
        lost = dev.lost_for()
        if lost > self.grace:
            raise DeviceLostError(self.url, time.monotonic() - lost, lost)
        if not self.estopped:
            try:
                dev.send_setpoint(commanded)
            except DeviceError:
                if not self.estopped:  # not the e-stop landing between the check and the send
                    raise
        return dev.positions

    def close(self) -> None:
        if self.device is not None:
            self.device.close(park=self.device.lost_for() == 0.0)

    def estop(self) -> None:
        """ESTOP to the device now (ahead of anything queued); setpoints are dropped until reset."""
        super().estop()
        if self.device is not None:
            self.device.estop()

    def reset_estop(self) -> None:
        if self.device is not None:
            self.device.reset_estop()
        super().reset_estop()

    def stats(self) -> dict[str, Any]:
        return self.device.report().as_dict() if self.device else {}
