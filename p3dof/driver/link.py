"""``p3dof.driver.link.Link``: the frame link to a p3dof device over any pyserial URL.

What :class:`p3dof.driver.Device` is built on, below the handshake and the motion:

* opens a device path, a pty, ``socket://HOST:PORT`` or ``loop://`` (``serial.serial_for_url``),
  waits out the UNO's DTR auto-reset on real serial ports (or opens with DTR off); a port that
  cannot be opened gives one line saying why;
* a reader thread parses the device's frames (a malformed one is counted, never fatal) and a writer
  thread streams setpoints from a one-slot queue (the newest wins; an overwritten one is counted as
  ``superseded``) and requests STATUS every ``status_interval``;
* SEQ numbers, the answer of each command matched by its SEQ, retransmission with the same SEQ
  (``retries``, ``retry_interval``); a refusal (NACK) raises :class:`DeviceRefusedError`;
* no valid frame for ``timeout`` seconds means the link is down: it reconnects with exponential
  backoff and runs :meth:`Link._on_connect` again (the device's handshake); :meth:`Link.lost_for`
  says for how long it has been down.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import threading
import time
from typing import TYPE_CHECKING

from p3dof.driver import protocol as P
from p3dof.driver.report import DeviceStats
from p3dof.exceptions import DeviceError, DeviceRefusedError, DeviceTimeout
from p3dof.latency import LatencyLog

if TYPE_CHECKING:
    import serial

log = logging.getLogger("p3dof.driver")

__all__ = ["Link", "is_real_serial", "open_error"]


def open_error(url: str, e: Exception) -> str:
    """One line saying why ``url`` cannot be opened and what to do."""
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


def is_real_serial(url: str) -> bool:
    """A device path (an UNO that reboots when the port opens), not a pty or a socket URL."""
    return "://" not in url and not url.startswith("/dev/pts/")


class Link:
    """Frames to and from a p3dof device: the port, the reader and writer threads, SEQ, answers,
    retries and reconnection. Subclasses put the device's handshake in :meth:`_on_connect`.

    Args:
        url: pyserial URL: ``/dev/ttyACM0``, ``COM3``, ``/dev/pts/5`` (emulator), ``socket://127.0.0.1:5555``.
        baudrate: Serial speed (ignored by sockets and ptys).
        reset_wait: Seconds to wait after opening for the UNO's bootloader (default 2.0 on real
            serial ports, 0 otherwise).
        dtr: Set False to open without asserting DTR (no auto-reset on many Arduinos).
        timeout: No valid frame from the device for this long [s] -> reconnect (noise does not
            count as life).
        status_interval: STATUS_REQUEST period [s].
        max_backoff: Longest wait between reconnection attempts [s].
        retries: A command without an answer within ``retry_interval`` is sent again, up to this
            many times, with the same SEQ (the device answers a repeat without acting twice).
        retry_interval: Wait for a command's answer before repeating it [s].
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        reset_wait: float | None = None,
        dtr: bool | None = None,
        timeout: float = 1.0,
        status_interval: float = 0.05,
        max_backoff: float = 5.0,
        retries: int = 5,
        retry_interval: float = 0.2,
    ) -> None:
        self.url = url
        self.baudrate = baudrate
        self.reset_wait = (2.0 if is_real_serial(url) else 0.0) if reset_wait is None else reset_wait
        self.dtr = dtr
        self.timeout = timeout
        self.status_interval = status_interval
        self.max_backoff = max_backoff
        self.retries = int(retries)
        self.retry_interval = float(retry_interval)
        self.stats = DeviceStats()
        self.status: P.Status | None = None
        self.hello: P.HelloReply | None = None
        self.estopped = False  # while set, queued setpoints are dropped (counted), not sent
        self._port: serial.SerialBase | None = None
        self._seq = 0
        self._wlock = threading.Lock()
        self._slot: tuple[int, int, int] | None = None  # newest pending setpoint (steps)
        self._slot_arrival: float | None = None  # when its telemetry datagram arrived [s, time.time()]
        self.frame_latency = LatencyLog("frame written to the device")
        """From a telemetry datagram's arrival to its setpoint frame written to the port."""
        self._sending = False  # the writer holds a setpoint it has not written yet
        self._slot_cv = threading.Condition()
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
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._threads: list[threading.Thread] = []
        self.parser = P.Parser()

    # ---------------------------------------------------------------- connection
    def open(self) -> None:
        """Open the port, start the reader and writer, run :meth:`_on_connect`.

        Raises:
            DeviceError: The port cannot be opened (the message says why and what to do), or
                :meth:`_on_connect` failed (the link is closed again).
        """
        try:
            self._connect()
        except DeviceError:
            raise
        except Exception as e:  # serial.SerialException, OSError, ValueError for a bad URL
            raise DeviceError(open_error(self.url, e)) from None
        self._threads = [
            threading.Thread(target=self._reader, daemon=True, name="p3dof-dev-rx"),
            threading.Thread(target=self._writer, daemon=True, name="p3dof-dev-tx"),
        ]
        for t in self._threads:
            t.start()
        try:
            self._bring_up()
        except Exception:
            self._shutdown()
            raise

    def _on_connect(self) -> None:
        """What runs on every (re)connection before the link counts as up (the device's
        handshake); nothing here."""

    def _bring_up(self) -> None:
        self._on_connect()
        self._down_since = None
        self._connected.set()

    def _connect(self) -> None:
        import serial  # on first use: importing p3dof.driver stays cheap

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
            self._bring_up()
        except DeviceError as e:
            log.warning("%s: handshake after reconnect failed: %s", self.url, e)

    def lost_for(self) -> float:
        """How long the link has been down [s] (0 while connected)."""
        d = self._down_since
        return 0.0 if d is None else time.monotonic() - d

    def wait_connected(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the link to be up (handshake done); True if it is."""
        return self._connected.wait(timeout)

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

    def close(self) -> None:
        """Stop the threads and close the port (nothing is sent)."""
        if not self._stop.is_set():
            self._shutdown()

    # --------------------------------------------------------------- setpoints
    def _queue(self, steps: tuple[int, int, int], arrival: float | None = None) -> None:
        """Put a setpoint [steps] in the one-slot queue (a pending one is superseded); ``arrival``:
        when its telemetry datagram arrived [s, :func:`time.time`] (None: not from a datagram)."""
        with self._slot_cv:
            if self._slot is not None:
                self.stats.superseded += 1
            self._slot = steps
            self._slot_arrival = arrival
            self._slot_cv.notify()

    def _drop_queued(self) -> None:
        """Forget the queued setpoint (e-stop, park)."""
        with self._slot_cv:
            self._slot = None
            self._slot_arrival = None

    def _writer(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            with self._slot_cv:
                wait = max(0.0, next_status - time.monotonic())
                if self._slot is None:
                    self._slot_cv.wait(wait)
                steps, self._slot = self._slot, None
                arrival, self._slot_arrival = self._slot_arrival, None
                self._sending = steps is not None
            try:
                if steps is not None:
                    if self._connected.is_set() and not self.estopped:
                        self._send(P.MsgType.SETPOINT, P.pack_setpoint(steps))
                        self.frame_latency.add_since(arrival)  # the frame is written: datagram -> frame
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
            DeviceRefusedError: The device refused (NACK): ``.reason`` says why
                (:class:`p3dof.driver.protocol.Refusal`).
            DeviceError: The link failed.
        """
        kind = P.MsgType(msg_type)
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
            raise DeviceTimeout(f"{self.url}: no answer to {kind.name} after {tries} tries")
        if msg_type == P.MsgType.HELLO:
            self._pending.pop(seq, None)
            return P.Frame(P.MsgType.HELLO_REPLY, 0)
        ans = self._answers.pop(seq)
        if ans.type == P.MsgType.NACK:
            _, _, reason = P.decode_nack(ans.payload)
            raise DeviceRefusedError(self.url, kind, reason)
        return ans

    def request_status(self, timeout: float = 1.0) -> P.Status | None:
        """Ask for a STATUS and wait for the answer to this request (not a reply to an earlier,
        periodic one still on its way), up to ``timeout`` [s]; the latest status (or None)."""
        self._send(P.MsgType.STATUS_REQUEST)
        with self._status_cv:
            want = self._status_asked  # every request written so far, this one included
            if not self._status_cv.wait_for(lambda: self._status_got >= want, timeout):
                self._status_got = self._status_asked  # a request or reply was lost: count afresh
        return self.status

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
