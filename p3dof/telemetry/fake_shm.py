"""``p3dof fake-game iracing|acc-shm|rf2-shm|r3e-shm|scs-shm --dir DIR``: the bundled session written into
file-backed memory maps in each game's own shared-memory layout, at the game's rate, so the
``*-shm://?dir=DIR`` and ``iracing://?dir=DIR`` sources can be tried (and are tested) on any OS.

Each writer is the inverse of its decoder, from the same published layout; the files stand for the
Windows mappings one to one (:func:`p3dof.telemetry.shm.mapping_file`).
"""

from __future__ import annotations

import math
import mmap
import struct
import time
from pathlib import Path
from typing import Any

from p3dof.exceptions import InvalidInputError, OutputError
from p3dof.telemetry.fake_ac import FakeUdpGame
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording
from p3dof.telemetry.sample import G, GameState, TelemetrySample, xleft_yup_zback_from_iso
from p3dof.telemetry.shm import mapping_file

__all__ = ["SHM_GAMES", "FakeSharedMemoryGame"]


class _Writer:
    scheme = ""
    names: dict[str, int] = {}
    rate = 100.0

    def __init__(self, maps: dict[str, mmap.mmap]) -> None:
        self.maps = maps
        self.n = 0

    def write(self, s: TelemetrySample) -> None:
        raise NotImplementedError


class _AC(_Writer):
    scheme = "acc-shm"
    names = {"Local\\acpmf_physics": 2048, "Local\\acpmf_graphics": 2048}
    STATUS = {GameState.DRIVING: 2, GameState.IN_PIT: 2, GameState.PAUSED: 3, GameState.MENU: 0}

    def write(self, s: TelemetrySample) -> None:
        from p3dof.telemetry.assetto_corsa import AC_PHYSICS_FIELDS as F

        ax, ay, az = s.accel
        wx, wy, wz = s.angular_velocity
        roll, pitch, heading = s.orientation
        phys, graph = self.maps["Local\\acpmf_physics"], self.maps["Local\\acpmf_graphics"]
        struct.pack_into("<f", phys, F["speedKmh"], s.speed * 3.6)
        struct.pack_into("<3f", phys, F["accG"], -ay / G, az / G, ax / G)  # AC: x right, y up, z forward
        struct.pack_into("<3f", phys, F["localAngularVel"], wy, -wz, -wx)  # rates: the mirror flips them
        struct.pack_into("<3f", phys, F["heading"], heading, -pitch, roll)
        struct.pack_into("<ii", graph, 0, self.n, self.STATUS[s.state])
        struct.pack_into("<i", phys, F["packetId"], self.n + 1)  # last: a new packet is complete


class _RF2(_Writer):
    """The plugin's telemetry (50 Hz) and scoring (every 10th tick, 5 Hz) pages, with two AI cars
    whose engines run in the first slots and the player third (mID 7): the source must find the
    player through the scoring page's ``mIsPlayer``, not by slot or by engine."""

    scheme = "rf2-shm"
    names = {"$rFactor2SMMP_Telemetry$": 16 + 128 * 1888, "$rFactor2SMMP_Scoring$": 560 + 128 * 584}
    rate = 50.0
    PLAYER = 7
    SLOTS = (3, 5, PLAYER)  # mIDs slot by slot

    def write(self, s: TelemetrySample) -> None:
        from p3dof.telemetry.rfactor2 import HEADER, RF2_SCORING, RF2_TELEMETRY, encode_rf2_page, encode_rf2_scoring

        if s.state != GameState.DRIVING:
            return  # rF2 stops updating while paused
        version = self.n + 1
        if self.n % 10 == 0:
            scoring = encode_rf2_scoring(
                [{"id": i, "player": i == self.PLAYER, "control": 0 if i == self.PLAYER else 1} for i in self.SLOTS],
                version=version // 10 + 1,
            )
            self._publish(self.maps[RF2_SCORING], scoring, 560 + len(self.SLOTS) * 584)
        acc, w = xleft_yup_zback_from_iso(s.accel, s.angular_velocity)
        ai = {"et": s.t, "accel": (1.0, 0.0, 5.0), "rot": (0.0, 0.4, 0.0), "vel": (0.0, 0.0, -40.0), "rpm": 7000.0}
        player = {"id": self.PLAYER, "et": s.t, "accel": acc, "rot": w, "vel": (0.0, 0.0, -s.speed), "rpm": 6500.0}
        cars = [{**ai, "id": i} for i in self.SLOTS[:-1]] + [player]
        page = encode_rf2_page(cars, version=version)
        self._publish(self.maps[RF2_TELEMETRY], page, HEADER.size + len(cars) * 1888)

    @staticmethod
    def _publish(m: mmap.mmap, page: bytearray, size: int) -> None:
        """Write ``page[:size]`` as the plugin does: Begin incremented first, the data, End last."""
        m[0:4] = page[0:4]
        m[8:size] = page[8:size]
        m[4:8] = page[4:8]


class _R3E(_Writer):
    """``$R3E`` in ``r3e.h`` version ``major.minor`` (3.5, what the game publishes, by default)."""

    scheme = "r3e-shm"
    names = {"$R3E": 4096}
    major, minor = 3, 5

    def write(self, s: TelemetrySample) -> None:
        from p3dof.telemetry.raceroom import encode_r3e_page

        acc, w = xleft_yup_zback_from_iso(s.accel, s.angular_velocity)
        page = encode_r3e_page(
            s.t,
            acc,
            w,
            (0.0, 0.0, -s.speed),
            paused=int(s.state == GameState.PAUSED),
            menus=int(s.state == GameState.MENU),
            major=self.major,
            minor=self.minor,
        )
        self.maps["$R3E"][:512] = page[:512]


class _IRacing(_Writer):
    scheme = "iracing"
    names = {"Local\\IRSDKMemMapFileName": 64 * 1024}
    rate = 60.0

    def write(self, s: TelemetrySample) -> None:
        from p3dof.telemetry.iracing import row_of, write_irsdk

        row = row_of(s)
        page = write_irsdk([row], disk=False, tick=self.n + 10)
        m = self.maps["Local\\IRSDKMemMapFileName"]
        # the row first, the header (new tick counts) last, as the SDK does
        m[112 : len(page)] = page[112:]
        m[:112] = page[:112]


class _SCS(_Writer):
    """ETS2 / ATS through scs-sdk-plugin: the SDK's frame at 60 Hz; its clock stops while paused."""

    scheme = "scs-shm"
    names = {"Local\\SCSTelemetry": 32 * 1024}
    rate = 60.0

    def __init__(self, maps: dict[str, mmap.mmap]) -> None:
        super().__init__(maps)
        self.clock = 0.0
        self.last: float | None = None

    def write(self, s: TelemetrySample) -> None:
        from p3dof.telemetry.scs import PAGE, encode_scs_page

        paused = s.state != GameState.DRIVING
        if self.last is not None and not paused and 0 < s.t - self.last < 1.0:
            self.clock += s.t - self.last  # the SDK's paused simulation time: it stops in a pause
        self.last = s.t
        ax, ay, az = s.accel
        wx, wy, wz = s.angular_velocity
        tau = 2 * math.pi
        roll, pitch, heading = s.orientation
        page = encode_scs_page(
            self.clock,
            (-ay, az, -ax),  # ISO -> SDK local (X right, Y up, Z back)
            (-wy / tau, wz / tau, -wx / tau),
            speed=s.speed,
            rotation_turns=(heading / tau, -pitch / tau, roll / tau),
            paused=paused,
        )
        m = self.maps["Local\\SCSTelemetry"]
        m[8:PAGE] = page[8:PAGE]  # the fields, then the flags
        m[:8] = page[:8]


SHM_GAMES: dict[str, type[_Writer]] = {
    "ac-shm": _AC,
    "acc-shm": _AC,
    "rf2-shm": _RF2,
    "r3e-shm": _R3E,
    "iracing": _IRacing,
    "scs-shm": _SCS,
}
"""The shared-memory fakes by name (the source URL scheme they feed)."""


class FakeSharedMemoryGame(FakeUdpGame):
    """Writes the bundled session (or ``samples``) into ``directory`` in ``game``'s layout on a
    thread, at the game's rate, looping (time keeps increasing)."""

    def __init__(
        self, game: str, directory: str | Path, samples: list[TelemetrySample] | None = None, rate: float | None = None
    ) -> None:
        if game not in SHM_GAMES:
            raise InvalidInputError("game", game, f"no shared-memory fake for it; fakes: {', '.join(SHM_GAMES)}")
        cls = SHM_GAMES[game]
        self.game = game
        self.directory = Path(directory)
        self.rate = rate or cls.rate
        if not (math.isfinite(self.rate) and 1 <= self.rate <= 2000):
            raise InvalidInputError("rate", self.rate, "must be in [1, 2000] Hz")
        self.samples = samples if samples is not None else read_recording(SAMPLE_PATH)[0]
        self._files: list[Any] = []
        maps = {}
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            for name, size in cls.names.items():
                f = open(mapping_file(self.directory, name), "w+b")  # noqa: SIM115 - closed in stop()
                f.truncate(size)
                self._files.append(f)
                maps[name] = mmap.mmap(f.fileno(), size)
        except OSError as e:
            self._close(maps)
            raise OutputError(f"cannot write the fake {game} memory in {self.directory}: {e.strerror or e}") from None
        self._maps = maps
        self.writer = cls(maps)
        self.sent = 0
        super().__init__(f"fake-{game}")

    @property
    def url(self) -> str:
        """The ``--source`` URL that reads this fake."""
        return f"{self.game}://?dir={self.directory}"

    def _work(self) -> None:
        next_t = time.monotonic()
        t0 = self.samples[0].t
        span = self.samples[-1].t - t0 + 1.0 / self.rate
        start = time.monotonic()
        while not self._stop.is_set():
            k = int((time.monotonic() - start) / span)  # laps done: the session time keeps rising
            s = self._at(time.monotonic() - start - k * span + t0)
            s = TelemetrySample(s.t + k * span, s.accel, s.angular_velocity, s.orientation, s.speed, s.state)
            self.writer.write(s)
            self.writer.n += 1
            self.sent += 1
            next_t = self._pace(next_t, self.rate)

    def _at(self, t: float) -> TelemetrySample:
        """The last sample at or before session time ``t``."""
        lo, hi = 0, len(self.samples) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if self.samples[mid].t <= t:
                lo = mid
            else:
                hi = mid - 1
        return self.samples[lo]

    def _close(self, maps: dict[str, mmap.mmap]) -> None:
        for m in maps.values():
            m.close()
        for f in self._files:
            f.close()
        self._files = []

    def _release(self) -> None:
        self._close(self._maps)
        self._maps = {}
