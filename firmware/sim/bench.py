"""Step-engine benchmark on simavr, in simulated time (``make -C firmware bench``).

Runs the firmware (.elf) under the harness with ``--trace`` (every STEP/DIR edge, every UART RX
interrupt and per-20 ms interrupt statistics, all in CPU cycles of simulated time), drives it over
the harness's pty like a host, and prints: step rates with all three motors at once, STEP pulse
width and low time, DIR set-up and hold, the jitter of step intervals, the step ISR's load and
longest run, the longest wait of the UART RX interrupt, whether the link lost a byte while the
line was saturated, and the latency of a SETPOINT (its last byte into the chip -> the first STEP or
DIR edge it causes). The figures are printed, never asserted: the tests (tests/firmware/test_firmware.py)
assert correctness only.

Standard library only: ``python3 firmware/sim/bench.py FIRMWARE.elf HARNESS``.
"""

from __future__ import annotations

import binascii
import itertools
import os
import random
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tty

F_CPU = 16_000_000
PTY = "/tmp/simavr-uart0"
BYTE_CYCLES = F_CPU * 10 / 115200  # one 8N1 byte at 115200 baud
HELLO, SETPOINT, ENABLE, CONFIGURE, STATUS_REQUEST = 0x01, 0x02, 0x03, 0x08, 0x09
HELLO_REPLY, STATUS, ACK, NACK = 0x81, 0x82, 0x83, 0x84


def frame(msg: int, seq: int, payload: bytes = b"") -> bytes:
    body = bytes([len(payload), msg, seq]) + payload
    return b"\xa5\x5a" + body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


class Link:
    """The host end of the pty: frames out (counted in bytes), frames in (a reader thread)."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        self.seq = 0
        self.bytes_out = 0
        self.frames: list[tuple[int, bytes]] = []
        self.cv = threading.Condition()
        self._stop = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        buf = bytearray()
        while not self._stop:
            try:
                buf += os.read(self.fd, 4096)
            except OSError:
                return
            while True:
                i = buf.find(b"\xa5\x5a")
                if i < 0 or len(buf) < i + 5:
                    break
                n = buf[i + 2]
                if len(buf) < i + 7 + n:
                    break
                body = bytes(buf[i + 2 : i + 5 + n])
                (crc,) = struct.unpack_from("<H", buf, i + 5 + n)
                ok = crc == binascii.crc_hqx(body, 0xFFFF)
                del buf[: i + 7 + n if ok else i + 1]
                if ok:
                    with self.cv:
                        self.frames.append((body[1], body[3:]))
                        self.cv.notify_all()

    def send(self, msg: int, payload: bytes = b"") -> int:
        """Write one frame (blocking: a full pty paces the writer to the line); the index of its last byte."""
        self.seq = (self.seq + 1) & 0xFF
        f = frame(msg, self.seq, payload)
        os.write(self.fd, f)
        self.bytes_out += len(f)
        return self.bytes_out - 1

    def wait(self, msg: int, timeout: float = 5.0) -> bytes:
        end = time.monotonic() + timeout
        with self.cv:
            while True:
                for k, (t, p) in enumerate(self.frames):
                    if t == msg or (msg in (ACK, NACK) and t in (ACK, NACK)):
                        del self.frames[: k + 1]
                        if t == NACK:
                            raise RuntimeError(f"NACK {p.hex()}")
                        return p
                if not self.cv.wait(max(0.0, end - time.monotonic())):
                    raise TimeoutError(f"no answer 0x{msg:02x}")

    def status(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(positions, counters crc/framing/rejected/accepted/lost)."""
        with self.cv:
            self.frames = [(t, p) for t, p in self.frames if t != STATUS]
        self.send(STATUS_REQUEST)
        p = self.wait(STATUS)
        v = struct.unpack_from("<3h3hBHHHIIB", p)
        return v[0:3], v[7:12]

    def configure(self, rate: int, accel: int) -> None:
        self.send(CONFIGURE, struct.pack("<HBhIIH", 200, 16, 32000, rate, accel, 0))  # no watchdog
        self.wait(ACK)


def rx_taken(trace_path: str) -> int:
    """Bytes the firmware has taken so far (the harness's latest "U" line)."""
    with open(trace_path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - 65536))
        lines = [ln for ln in fh.read().split(b"\n") if ln.startswith(b"U ")]
    return int(lines[-1].split()[1]) if lines else 0


def flood_to(link: Link, trace_path: str, target: int, timeout: float = 60.0) -> tuple[int, int, int]:
    """Stream SETPOINT(target x3) back to back, the line saturated (a backlog of ~250 bytes ahead of
    the firmware, below simavr's 512-byte pty FIFO), with a STATUS_REQUEST every 20 ms, until the
    motors are there; (first byte index, last byte index, setpoints sent)."""
    first, sent = link.bytes_out, 0
    sp = struct.pack("<3h", target, target, target)
    end = time.monotonic() + timeout
    next_status = 0.0
    while time.monotonic() < end:
        taken = rx_taken(trace_path)
        while link.bytes_out - taken < 250:
            link.send(SETPOINT, sp)
            sent += 1
        if time.monotonic() >= next_status:
            link.send(STATUS_REQUEST)
            next_status = time.monotonic() + 0.02
        time.sleep(0.001)
        with link.cv:
            st = [p for t, p in link.frames if t == STATUS]
            link.frames = [(t, p) for t, p in link.frames if t != STATUS]
        if st and struct.unpack_from("<3h", st[-1]) == (target,) * 3:
            break
    else:
        raise TimeoutError(f"the motors did not reach {target}")
    return first, link.bytes_out - 1, sent


def run(elf: str, sim: str) -> None:
    tmp = tempfile.mkdtemp(prefix="p3dof-bench-")
    trace_path = os.path.join(tmp, "trace.txt")
    if os.path.exists(PTY):
        os.unlink(PTY)
    out = open(os.path.join(tmp, "harness.out"), "w")  # noqa: SIM115 - closed with the run
    proc = subprocess.Popen([sim, elf, os.path.join(tmp, "steps.log"), "--trace", trace_path], stdout=out, stderr=out)
    try:
        end = time.monotonic() + 10
        while not os.path.exists(PTY) and time.monotonic() < end:
            time.sleep(0.05)
        link = Link(PTY)
        time.sleep(0.1)
        link.send(HELLO, b"\x02")
        hello = link.wait(HELLO_REPLY)
        max_rate = struct.unpack_from("<I", hello, 7)[0] if len(hello) >= 11 else 0
        phases = []
        rates = [r for r in (20_000, max_rate) if r]
        for rate in dict.fromkeys(rates):
            link.configure(rate, 4_000_000)
            link.send(ENABLE)
            link.wait(ACK)
            sent_total = 0
            for target in (10_000, -10_000, 0):
                a, b, n = flood_to(link, trace_path, target)
                phases.append((rate, target, a, b))
                print(f"  ... {rate}/s to {target}: {n} setpoints", file=sys.stderr, flush=True)
                sent_total += n
            time.sleep(0.1)  # the flood's last STATUS replies come in first
            _, counters = link.status()
            time.sleep(0.05)
            phases.append(("books", rate, sent_total, counters, link.bytes_out, rx_taken(trace_path)))
        # latency: one SETPOINT from rest, then reversals while cruising
        link.configure(max_rate or 20_000, 100_000_000)
        link.send(ENABLE)
        link.wait(ACK)
        rng = random.Random(1)
        rest, rev = [], []
        for k in range(12):
            time.sleep(rng.uniform(0.01, 0.03))
            rest.append(link.send(SETPOINT, struct.pack("<3h", 400, 400, 400) if k % 2 == 0 else bytes(6)))
            time.sleep(0.08)
        for k in range(8):
            link.send(
                SETPOINT,
                struct.pack("<3h", 30000, 30000, 30000) if k % 2 == 0 else struct.pack("<3h", -30000, -30000, -30000),
            )
            time.sleep(0.1 + rng.uniform(0, 0.02))
            rev.append(
                link.send(
                    SETPOINT,
                    struct.pack("<3h", -30000, -30000, -30000)
                    if k % 2 == 0
                    else struct.pack("<3h", 30000, 30000, 30000),
                )
            )
            time.sleep(0.05)
        link.send(SETPOINT, bytes(6))
        time.sleep(1.5)
        link._stop = True
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        out.close()
    with open(os.path.join(tmp, "harness.out")) as fh:
        overruns = sum("overrun" in ln for ln in fh)
    print(f"  (simavr's own UART FIFO overruns: {overruns}; trace in {tmp})")
    report(trace_path, phases, rest, rev, max_rate)


def report(trace_path: str, phases: list, rest: list[int], rev: list[int], max_rate: int) -> None:
    rise: list[list[int]] = [[], [], []]
    fall: list[list[int]] = [[], [], []]
    dirs: list[list[int]] = [[], [], []]
    rx: list[int] = []
    windows: list[tuple[float, int, int, int, int]] = []
    rx_lat = 0
    with open(trace_path) as fh:
        for ln in fh:
            f = ln.split()
            if f[0] == "E":
                c, m = int(f[1]), int(f[2]) - 1
                if f[3] == "d":
                    dirs[m].append(c)
                else:
                    (rise if f[4] == "1" else fall)[m].append(c)
            elif f[0] == "R":
                rx.append(int(f[1]))
            elif f[0] == "W":
                windows.append((float(f[1]), int(f[2]), int(f[3]), int(f[4]), int(f[5])))
            elif f[0] == "L":
                rx_lat = max(rx_lat, int(f[2]))
    us = 1e6 / F_CPU
    print("p3dof firmware step engine on simavr (ATmega328P @ 16 MHz), simulated time")
    print(f"  HELLO max step rate: {max_rate} microsteps/s per motor")
    isr_windows: list[tuple[float, float]] = []
    for ph in phases:
        if ph[0] == "books":
            _, rate, sent, (crc, framing, rejected, accepted, lost), written, taken = ph
            print(
                f"  serial with {rate} microsteps/s on all motors, line saturated: so far {written} bytes written, "
                f"{taken} taken by the RX interrupt; the device counts {accepted} setpoints accepted ({sent} in this run), "
                f"{lost} frames lost, {crc} CRC errors, {framing} framing errors, {rejected} rejected"
            )
            continue
        rate, target, a, b = ph
        t0, t1 = rx[a], rx[min(b, len(rx) - 1)]  # the flood ended once STATUS said the move was done
        line = [f"  {rate:>6} microsteps/s ordered, move to {target:+6d}:"]
        for m in range(3):
            r = [c for c in rise[m] if t0 <= c <= t1]
            if len(r) < 50:
                line.append(f" motor {m + 1}: {len(r)} steps")
                continue
            mid = r[len(r) // 5 : -len(r) // 5]  # cruise: without the ramps
            iv = [y - x for x, y in itertools.pairwise(mid)]
            mean = statistics.fmean(iv)
            line.append(
                f" m{m + 1} {F_CPU / mean:7.0f}/s, interval {mean * us:5.1f} us"
                f" (min {min(iv) * us:4.1f}, max {max(iv) * us:4.1f}, sd {statistics.pstdev(iv) * us:4.1f})"
            )
            if m == 0:
                isr_windows.append((mid[0] / F_CPU, mid[-1] / F_CPU))
        print(";".join(line))
    widths = [f - r for m in range(3) for r, f in zip(rise[m], fall[m]) if f > r]
    lows = [r - f for m in range(3) for f, r in zip(fall[m], rise[m][1:]) if r > f]
    setup, hold = [], []
    for m in range(3):
        import bisect

        for d in dirs[m]:
            k = bisect.bisect_right(rise[m], d)
            if k < len(rise[m]):
                setup.append(rise[m][k] - d)
            if k > 0:
                hold.append(d - rise[m][k - 1])
    print(
        f"  STEP pulse: high {min(widths) * us:.2f}..{max(widths) * us:.2f} us, low >= {min(lows) * us:.2f} us; "
        f"DIR set-up >= {min(setup) * us:.2f} us, hold >= {min(hold) * us:.2f} us ({sum(map(len, dirs))} DIR edges)"
    )
    load = [w for w in windows if w[1] == 11 and any(a + 0.02 <= w[0] <= b for a, b in isr_windows)]
    if load:
        busy = [w[3] / (0.02 * F_CPU) for w in load]
        per = [w[3] / w[2] for w in load]
        print(
            f"  step ISR while stepping: load {100 * statistics.fmean(busy):.1f} % (max {100 * max(busy):.1f} %), "
            f"{statistics.fmean(per):.0f} cycles per tick on average, longest {max(w[4] for w in windows if w[1] == 11)} cycles"
        )
    allmax = {v: max((w[4] for w in windows if w[1] == v), default=0) for v in (11, 16, 18, 19)}
    print(
        f"  longest interrupt runs [cycles]: step {allmax[11]}, millis (Timer0) {allmax[16]}, "
        f"UART RX {allmax[18]}, UART TX {allmax[19]}"
    )
    print(
        f"  UART RX interrupt waited at most {rx_lat} cycles = {rx_lat * us:.1f} us "
        f"(a byte is lost after ~2 byte times = {2 * BYTE_CYCLES * us:.0f} us)"
    )

    def first_after(t: int, edges: list[list[int]]) -> int:
        import bisect

        return min(e[bisect.bisect_right(e, t)] for e in edges if bisect.bisect_right(e, t) < len(e))

    lat_rest = [(first_after(rx[i], rise) - rx[i]) * us for i in rest if i < len(rx)]
    lat_rev = [(first_after(rx[i], [dirs[0]]) - rx[i]) * us for i in rev if i < len(rx)]
    if lat_rest:
        print(
            f"  SETPOINT latency from rest (last byte -> first STEP): max {max(lat_rest):.0f} us, mean {statistics.fmean(lat_rest):.0f} us"
        )
    if lat_rev:
        print(
            f"  SETPOINT latency while moving (last byte -> DIR reversal): max {max(lat_rev):.0f} us, "
            f"mean {statistics.fmean(lat_rev):.0f} us"
        )


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: bench.py FIRMWARE.elf HARNESS")
    run(sys.argv[1], sys.argv[2])
