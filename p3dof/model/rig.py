"""The rig file: one TOML file per physical rig — geometry, actuators, link, park pose, cueing, solver.

Human units in the file, named in the keys (mm, deg, s); SI units in the API. Every command that
touches geometry, motors or the device takes ``--rig FILE``; without it p3dof looks at ``$P3DOF_RIG``
and then at the per-user file :func:`default_path` (``$XDG_CONFIG_HOME/p3dof/rig.toml``, normally
``~/.config/p3dof/rig.toml``); with none of them, the paper's rig (Table I, 34HS59-5004D at 1/8
microstepping). Command-line flags override values from the file.

:func:`template` is the documented file (``p3dof rig init``); :meth:`Rig.load` validates a file and
reports **every** problem at once (:class:`RigError`), each naming its key and the allowed range.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from p3dof.exceptions import GeometryError, InvalidInputError, P3dofError
from p3dof.files import read_text_capped
from p3dof.model.actuators import MICROSTEPS, Actuator, Actuators, Homing, MotorSpec
from p3dof.model.cadspec import CAD_KEYS, CadSpec
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.legs import LEG_PARAMETERS, LegGeometry
from p3dof.model.limits import MotorLimits
from p3dof.model.values import Target, as_finite_number, m_to_mm, mm_to_m

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Link", "Rig", "RigError", "Smc3", "Vr", "default_path", "load_toml", "resolve_path", "template"]


class RigError(P3dofError, ValueError):
    """A rig file is invalid. ``problems`` lists every one (``"section.key: why"``)."""

    def __init__(self, path: str, problems: list[str]) -> None:
        self.path = path
        self.problems = list(problems)
        lines = "\n  ".join(self.problems)
        super().__init__(f"{path}: {len(self.problems)} problem(s):\n  {lines}")


@dataclass(frozen=True)
class Smc3:
    """An SMC3 board (DC motors with pot feedback; the ``smc3://`` sink).

    Attributes:
        baud: The firmware's serial speed [baud] (SMC3: 500000).
        pots: Per motor, the pot value (0..1023) at the crank's -limit and at +limit; the crank
            angle maps linearly between them (a larger first value reverses the motor).
    """

    baud: int = 500000
    pots: tuple[tuple[int, int], tuple[int, int], tuple[int, int]] = ((100, 923), (100, 923), (100, 923))


@dataclass(frozen=True)
class Payload:
    """What sits on the plate: seat and driver.

    Attributes:
        mass_kg: Their mass [kg] (the URDF's default: 15 kg seat + 80 kg driver).
        com_height_m: Their centre of mass above the seat pan [m].
    """

    mass_kg: float = 95.0
    com_height_m: float = 0.30


@dataclass(frozen=True)
class Vr:
    """Where VR motion compensation takes the seat's motion (``--pose-out oxrmc://``, docs/vr.md).

    Attributes:
        cor: The centre of rotation the pose is written at, in the plate frame [m] (x forward, y
            left, z up from the plate centre); OXRMC's centre of rotation must be the same point.
        head: Where the headset is at calibration, in the plate frame [m], or None (at ``cor``):
            ``p3dof vr-setup`` turns the two into OXRMC's offsets.
    """

    cor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    head: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Link:
    """How to reach the controller.

    Attributes:
        port: pyserial URL (``/dev/ttyACM0``, ``COM3``, ``socket://HOST:PORT``), or "" if unset.
        baud: Serial speed [baud].
        status_interval: STATUS request period [s].
        watchdog: Device watchdog: no setpoint for this long eases home [s]; 0 only when the rig
            file says ``watchdog_ms = "off"`` (warned at every start: nothing then stops the seat when
            the host goes silent). A number must be at least :data:`MIN_WATCHDOG_MS`.
        grace: A link down for longer than this ends a run [s].
    """

    port: str = ""
    baud: int = 115200
    status_interval: float = 0.05
    watchdog: float = 0.5
    grace: float = 2.0


@dataclass(frozen=True)
class Rig:
    """A physical rig (SI units).

    Attributes:
        name: Free text.
        geometry: Platform geometry (incl. the motor limit).
        actuators: The three motors' drive trains.
        link: The controller's connection.
        smc3: The SMC3 board's settings (only for ``--device smc3://``).
        motor: The motors' torque figures (the same model for all three; ``p3dof size``).
        payload: Seat and driver (mass, centre-of-mass height) for the dynamics.
        vr: The centre of rotation for VR motion compensation.
        park: Pose the platform parks at (home: heave, roll, pitch 0).
        cueing: The cueing profile: ``None`` (the bundled default), a path, or an inline table.
        cueing_by_source: Per source URL scheme (``"forza"``), a profile path or table.
        solver: Solver name; solver_options: its options.
        cad: The generated parts' settings (``[cad]``, ``p3dof cad``).
        legs: The rig as built, leg by leg (``[calibration]``, written by ``p3dof calibrate --fit
            geometry``), or None. A record, and the starting point of the next calibration: the
            inverse kinematics still drives the design ``geometry`` (with the fitted crank zero
            offsets in ``actuators``).
        homing: How the device homes (``[homing]``, crank angles; sent to the device in steps).
        path: The file it was read from (None for the defaults).
    """

    name: str = "Table I (paper)"
    geometry: PlatformGeometry = field(default_factory=PlatformGeometry)
    actuators: Actuators = field(default_factory=Actuators)
    link: Link = field(default_factory=Link)
    smc3: Smc3 = field(default_factory=Smc3)
    motor: MotorSpec = field(default_factory=MotorSpec)
    payload: Payload = field(default_factory=Payload)
    vr: Vr = field(default_factory=Vr)
    park: Target = field(default_factory=Target)
    cueing: str | dict[str, Any] | None = None
    cueing_by_source: dict[str, str | dict[str, Any]] = field(default_factory=dict)
    solver: str = "closed-form"
    solver_options: dict[str, Any] = field(default_factory=dict)
    cad: CadSpec = field(default_factory=CadSpec)
    legs: LegGeometry | None = None
    homing: Homing = field(default_factory=Homing)
    path: Path | None = None

    # ------------------------------------------------------------------ derived figures
    @property
    def limits(self) -> MotorLimits:
        """Position from the geometry; rate and acceleration: the slowest motor's."""
        return MotorLimits(
            self.geometry.motor_limit,
            min(m.max_speed for m in self.actuators.motors),
            min(m.max_accel for m in self.actuators.motors),
        )

    def profile_for(self, source_url: str) -> str | dict[str, Any] | None:
        """The cueing profile for a source URL: the per-scheme one, else the rig's."""
        scheme = source_url.split("://", 1)[0] if "://" in source_url else source_url
        return self.cueing_by_source.get(scheme, self.cueing)

    # ------------------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | Path) -> Rig:
        """Read and validate a rig file.

        Raises:
            RigError: The file is unreadable, not TOML, or has invalid values (all listed at once).
        """
        p = Path(path)
        try:
            data = tomllib.loads(read_text_capped(p))
        except OSError as e:
            raise RigError(str(p), [f"cannot read the rig file: {e.strerror or e}"]) from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise RigError(str(p), [f"not a valid TOML file: {e}"]) from None
        return cls.from_dict(data, p)

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: Path | None = None) -> Rig:
        """Build from the parsed TOML (see :func:`template`); :class:`RigError` lists every problem."""
        probs: list[str] = []
        r = _Reader(data, probs)
        r.sections(
            {
                "rig",
                "geometry",
                "actuators",
                "link",
                "smc3",
                "motor",
                "payload",
                "vr",
                "park",
                "cueing",
                "solver",
                "cad",
                "calibration",
                "homing",
            }
        )
        # what a physical rig must state (the defaults are the paper's seat, not yours)
        r.required("geometry", ("R_mm", "r_mm", "l1_mm", "l2_mm", "motor_limit_deg"))
        r.required("actuators", ("full_steps_per_rev", "microsteps"))
        name = r.string("rig", "name", "Table I (paper)")
        d = PlatformGeometry()
        g: dict[str, Any] = {
            "R": mm_to_m(r.number("geometry", "R_mm", m_to_mm(d.R), 1.0, 1e5)),
            "r": mm_to_m(r.number("geometry", "r_mm", m_to_mm(d.r), 1.0, 1e5)),
            "l1": mm_to_m(r.number("geometry", "l1_mm", m_to_mm(d.l1), 1.0, 1e5)),
            "l2": mm_to_m(r.number("geometry", "l2_mm", m_to_mm(d.l2), 1.0, 1e5)),
            "motor_limit": math.radians(r.number("geometry", "motor_limit_deg", 45.0, 1.0, 90.0)),
        }
        r.known("geometry", {"R_mm", "r_mm", "l1_mm", "l2_mm", "motor_limit_deg"})
        geometry = d
        try:
            geometry = PlatformGeometry(**g)
        except GeometryError as e:
            key = {"R": "R_mm", "r": "r_mm", "l1": "l1_mm", "l2": "l2_mm", "motor_limit": "motor_limit_deg"}
            probs.append(f"geometry.{key.get(e.parameter, e.parameter)}: {e.reason}")
        actuators = _actuators(r, probs)
        homing = _homing(r, actuators)
        link = Link(
            port=r.string("link", "port", ""),
            baud=int(r.number("link", "baud", 115200, 300, 4_000_000, integer=True)),
            status_interval=r.number("link", "status_interval_s", 0.05, 0.005, 5.0),
            watchdog=_watchdog(r),
            grace=r.number("link", "grace_s", 2.0, 0.1, 3600.0),
        )
        r.known("link", {"port", "baud", "status_interval_s", "watchdog_ms", "grace_s"})
        smc3 = _smc3(r)
        motor = _motor(r, probs)
        payload = Payload(
            r.number("payload", "mass_kg", 95.0, 0.0, 1000.0), r.number("payload", "com_height_m", 0.30, -1.0, 3.0)
        )
        r.known("payload", {"mass_kg", "com_height_m"})
        vr = _vr(r)
        lim_deg = math.degrees(g["motor_limit"])
        park = Target(
            mm_to_m(r.number("park", "heave_mm", 0.0, -500.0, 500.0)),
            math.radians(r.number("park", "roll_deg", 0.0, -lim_deg, lim_deg)),
            math.radians(r.number("park", "pitch_deg", 0.0, -lim_deg, lim_deg)),
        )
        r.known("park", {"heave_mm", "roll_deg", "pitch_deg"})
        if not any(p.startswith("geometry.") for p in probs):
            from p3dof.exceptions import UnreachableError
            from p3dof.model.kinematics import Platform

            try:
                Platform(geometry).inverse(park)
            except UnreachableError as e:
                probs.append(f"park: the park pose is out of reach ({e})")
        cue = data.get("cueing", {})
        profile: str | dict[str, Any] | None = None
        by_source: dict[str, str | dict[str, Any]] = {}
        if isinstance(cue, dict):
            prof = cue.get("profile", "default")
            if isinstance(prof, str):
                profile = None if prof == "default" else _relative(prof, path)
            elif isinstance(prof, dict):
                profile = prof
            else:
                probs.append('cueing.profile: must be "default", a file path, or a [cueing.profile] table')
            src = cue.get("sources", {})
            if not isinstance(src, dict):
                probs.append("cueing.sources: must be a table of scheme = profile")
            else:
                for scheme, v in src.items():
                    if isinstance(v, str):
                        by_source[scheme] = _relative(v, path)
                    elif isinstance(v, dict):
                        by_source[scheme] = v
                    else:
                        probs.append(f"cueing.sources.{scheme}: must be a file path or a table")
            r.known("cueing", {"profile", "sources"})
        solver = r.string("solver", "name", "closed-form")
        opts = data.get("solver", {}).get("options", {}) if isinstance(data.get("solver"), dict) else {}
        if not isinstance(opts, dict):
            probs.append("solver.options: must be a table")
            opts = {}
        r.known("solver", {"name", "options"})
        cad = _cad(r)
        if r.table("cad") and not any(p.startswith(("geometry.", "cad.")) for p in probs):  # parts set for this rig
            probs += [f"cad.{m.split(': ', 1)[0]}_mm: {m.split(': ', 1)[1]}" for m in cad.problems_with(geometry)]
        legs = _legs(r, probs, geometry) if "calibration" in data else None
        if probs:
            raise RigError(str(path or "rig"), list(dict.fromkeys(probs)))  # each problem once
        return cls(
            name=name,
            geometry=geometry,
            actuators=actuators,
            link=link,
            smc3=smc3,
            motor=motor,
            payload=payload,
            vr=vr,
            park=park,
            cueing=profile,
            cueing_by_source=by_source,
            solver=solver,
            solver_options=dict(opts),
            cad=cad,
            legs=legs,
            homing=homing,
            path=path,
        )

    def describe(self) -> list[str]:
        """The effective settings, one line each, in human units (``p3dof rig show``)."""
        g = self.geometry
        out = [
            f"rig: {self.name}" + (f"  ({self.path})" if self.path else "  (built-in defaults)"),
            f"geometry: R {g.R * 1e3:.2f} mm, r {g.r * 1e3:.2f} mm, l1 {g.l1 * 1e3:.2f} mm, l2 {g.l2 * 1e3:.2f} mm, "
            f"motor limit +/-{math.degrees(g.motor_limit):.2f} deg (home height {g.home_height * 1e3:.2f} mm)",
        ]
        for n, m in enumerate(self.actuators.motors, start=1):
            out.append(
                f"motor {n}: {m.full_steps_per_rev} steps/rev x {m.microsteps} microsteps, gear {m.gear_ratio:g}:1, "
                f"direction {m.direction:+d}, zero offset {math.degrees(m.zero_offset):+.3f} deg, "
                f"max {math.degrees(m.max_speed):.1f} deg/s, {math.degrees(m.max_accel):.0f} deg/s^2 "
                f"({math.degrees(m.crank_step):.4f} deg per microstep)"
            )
        lk = self.link
        out.append(
            f"link: {lk.port or '(no port set)'} at {lk.baud} baud, status every {lk.status_interval * 1e3:.0f} ms, "
            f"device watchdog {lk.watchdog * 1e3:.0f} ms, grace {lk.grace:g} s"
        )
        if any(pt != (100, 923) for pt in self.smc3.pots) or self.smc3.baud != 500000:
            pots = ", ".join(f"motor {n}: {a}..{b}" for n, (a, b) in enumerate(self.smc3.pots, start=1))
            out.append(f"smc3: {self.smc3.baud} baud; pot at -limit..+limit {pots}")
        p = self.park
        out.append(
            f"park: heave {p.heave * 1e3:+.1f} mm, roll {math.degrees(p.roll):+.2f} deg, pitch {math.degrees(p.pitch):+.2f} deg"
        )
        out.append(
            f"cueing: {_name(self.cueing)}" + "".join(f"; {k}://: {_name(v)}" for k, v in self.cueing_by_source.items())
        )
        mo, pl = self.motor, self.payload
        volts = f" at {mo.supply_v:g} V" if mo.supply_v else ""
        out.append(
            f"motor: {mo.name} ({mo.kind}), holding {mo.holding_torque:g} N m, {mo.curve_name} {mo.curve_torque[0]:g}"
            f" N m at {mo.curve_rpm[0]:g} rpm .. {mo.curve_torque[-1]:g} N m at {mo.curve_rpm[-1]:g} rpm{volts}"
            + (" (GENERIC curve, not a datasheet)" if mo.generic else "")
            + f", controller {mo.max_step_rate:g} steps/s; payload {pl.mass_kg:g} kg, centre of mass"
            f" {pl.com_height_m * 1e3:.0f} mm above the seat pan"
        )
        c, h = self.vr.cor, self.vr.head
        out.append(
            "vr: centre of rotation forward {:+.0f}, left {:+.0f}, up {:+.0f} mm from the plate centre".format(
                *(v * 1e3 for v in c)
            )
            + ("; headset forward {:+.0f}, left {:+.0f}, up {:+.0f} mm".format(*(v * 1e3 for v in h)) if h else "")
        )
        out.append(f"solver: {self.solver}" + (f" {self.solver_options}" if self.solver_options else ""))
        d = CadSpec().as_mm()
        changed = {k: v for k, v in self.cad.as_mm().items() if v != d[k]}
        out.append(
            "cad: " + (", ".join(f"{k} {v:g}" for k, v in changed.items()) if changed else "default part settings")
        )
        if self.legs is not None:
            lg = self.legs
            out.append(
                "as built ([calibration], legs 1/2/3): "
                + "; ".join(
                    f"{CALIBRATION_KEYS[n]} "
                    + "/".join(f"{math.degrees(x) if n.endswith('azimuth') else x * 1e3:.2f}" for x in getattr(lg, n))
                    for n in LEG_PARAMETERS
                )
            )
        return out


MIN_WATCHDOG_MS = 20
"""The shortest device watchdog a rig file may set [ms] (0 is not a duration: "off" says that)."""


def _watchdog(r: _Reader) -> float:
    """``[link] watchdog_ms`` [s]: a number of ms, or the explicit string ``"off"`` (0 s)."""
    v = r.table("link").get("watchdog_ms", 500)
    if isinstance(v, str) and v.strip().lower() == "off":
        return 0.0
    if isinstance(v, (int, float)) and not isinstance(v, bool) and v == 0:
        r.probs.append(
            "link.watchdog_ms: 0 would switch the device watchdog off (nothing would stop the seat when the "
            f'host goes silent); give {MIN_WATCHDOG_MS}..65535 ms, or watchdog_ms = "off" to do that on purpose'
        )
        return 0.5
    return r.number("link", "watchdog_ms", 500, MIN_WATCHDOG_MS, 65535, integer=True) / 1000.0


def _name(p: str | dict[str, Any] | None) -> str:
    return "bundled default" if p is None else ("inline table" if isinstance(p, dict) else str(p))


def _relative(p: str, base: Path | None) -> str:
    q = Path(p).expanduser()
    if not q.is_absolute() and base is not None:
        q = base.parent / q
    return str(q)


class _Reader:
    """Typed access to the parsed TOML that collects problems instead of stopping at the first."""

    def __init__(self, data: dict[str, Any], probs: list[str]) -> None:
        self.data = data
        self.probs = probs

    def sections(self, valid: set[str]) -> None:
        for k, v in self.data.items():
            if k not in valid:
                self.probs.append(f"[{k}]: unknown section; sections: {', '.join(sorted(valid))}")
            elif not isinstance(v, dict):
                self.probs.append(f"{k}: must be a [{k}] table")

    def required(self, sec: str, keys: tuple[str, ...]) -> None:
        t = self.table(sec)
        for k in keys:
            if k not in t:
                self.probs.append(f"{sec}.{k}: missing (required in [{sec}]: {', '.join(keys)})")

    def table(self, sec: str) -> dict[str, Any]:
        t = self.data.get(sec, {})
        return t if isinstance(t, dict) else {}

    def known(self, sec: str, keys: set[str], where: str | None = None, table: dict[str, Any] | None = None) -> None:
        for k in table if table is not None else self.table(sec):
            if k not in keys:
                self.probs.append(f"{where or sec}.{k}: unknown key; keys: {', '.join(sorted(keys))}")

    def string(self, sec: str, key: str, default: str) -> str:
        v = self.table(sec).get(key, default)
        if not isinstance(v, str):
            self.probs.append(f"{sec}.{key}: must be a string, got {v!r}")
            return default
        return v

    def number(
        self,
        sec: str,
        key: str,
        default: float,
        lo: float,
        hi: float,
        integer: bool = False,
        table: dict[str, Any] | None = None,
        where: str | None = None,
    ) -> float:
        t = table if table is not None else self.table(sec)
        v = t.get(key, default)
        name = f"{where or sec}.{key}"
        fv = as_finite_number(v)
        if fv is None:
            big = isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**20
            shown = f"an integer of {len(str(abs(v)))} digits" if big else v
            self.probs.append(
                f"{name}: must be a {'whole ' if integer else ''}number in [{lo:g}, {hi:g}], got {shown!r}"
            )
            return default
        if integer and fv != int(fv):
            self.probs.append(f"{name}: must be a whole number, got {v!r}")
            return default
        if not lo <= fv <= hi:
            self.probs.append(f"{name}: {fv:g} is outside [{lo:g}, {hi:g}]")
            return default
        return fv


_ACTUATOR_KEYS = {
    "full_steps_per_rev",
    "microsteps",
    "gear_ratio",
    "direction",
    "zero_offset_deg",
    "max_speed_deg_s",
    "max_accel_deg_s2",
}


_VR_AXES = ("forward", "left", "up")


def _vr(r: _Reader) -> Vr:
    def point(kind: str) -> tuple[float, float, float]:
        f, left, up = (mm_to_m(r.number("vr", f"{kind}_{a}_mm", 0.0, -5000.0, 5000.0)) for a in _VR_AXES)
        return (f, left, up)

    head_given = any(f"head_{a}_mm" in r.table("vr") for a in _VR_AXES)
    r.known("vr", {f"{k}_{a}_mm" for k in ("cor", "head") for a in _VR_AXES})
    return Vr(point("cor"), point("head") if head_given else None)


def _smc3(r: _Reader) -> Smc3:
    """The [smc3] table: baud and [smc3.motorN] pot_at_min / pot_at_max."""
    base = r.table("smc3")
    baud = int(r.number("smc3", "baud", 500000, 300, 4_000_000, integer=True))
    pots = []
    for n in (1, 2, 3):
        t = base.get(f"motor{n}", {})
        if not isinstance(t, dict):
            r.probs.append(f"smc3.motor{n}: must be a [smc3.motor{n}] table")
            t = {}
        where = f"smc3.motor{n}"
        lo = int(r.number("smc3", "pot_at_min", 100, 0, 1023, integer=True, table=t, where=where))
        hi = int(r.number("smc3", "pot_at_max", 923, 0, 1023, integer=True, table=t, where=where))
        if lo == hi:
            r.probs.append(f"{where}: pot_at_min and pot_at_max must differ (both {lo})")
        r.known("smc3", {"pot_at_min", "pot_at_max"}, where=where, table=t)
        pots.append((lo, hi))
    r.known("smc3", {"baud", "motor1", "motor2", "motor3"})
    return Smc3(baud, (pots[0], pots[1], pots[2]))


_MOTOR_KEYS = {
    "name",
    "kind",
    "source",
    "supply_v",
    "driver",
    "holding_torque_Nm",
    "rated_torque_Nm",
    "peak_torque_Nm",
    "rated_rpm",
    "pullout_rpm",
    "pullout_Nm",
    "continuous_rpm",
    "continuous_Nm",
    "rotor_inertia_kgm2",
    "gearbox_efficiency",
    "max_step_rate_hz",
}


def _curve(
    r: _Reader, probs: list[str], rpm_key: str, nm_key: str
) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    tab = r.table("motor")
    if (rpm_key in tab) != (nm_key in tab):
        probs.append(f"motor: give both {rpm_key} and {nm_key} (the curve's speeds and torques), or neither")
        return None
    if rpm_key not in tab:
        return None
    n, t = tab[rpm_key], tab[nm_key]
    ok = isinstance(n, list) and isinstance(t, list) and len(n) == len(t) >= 2
    if not ok or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in [*n, *t]):
        probs.append(f"motor.{rpm_key} / {nm_key}: two lists of numbers of the same length (2 or more)")
        return None
    return tuple(float(x) for x in n), tuple(float(x) for x in t)


def _cad(r: _Reader) -> CadSpec:
    """The [cad] table: part settings in mm (every key optional; defaults :class:`CadSpec`)."""
    d = CadSpec().as_mm()
    tab = r.table("cad")
    r.known("cad", set(CAD_KEYS))
    vals = {k: r.number("cad", k, d[k], 0.1, 2000.0) for k in CAD_KEYS if k in tab}
    try:
        return CadSpec.from_mm({**d, **vals})
    except InvalidInputError:
        spec = CadSpec.__new__(CadSpec)  # collect every combination problem, named by its key
        for k, v in {**d, **vals}.items():
            object.__setattr__(spec, k.removesuffix("_mm"), mm_to_m(v))
        r.probs.extend(f"cad.{m.split(': ', 1)[0]}_mm: {m.split(': ', 1)[1]}" for m in spec.problems())
        return CadSpec()


CALIBRATION_KEYS = {
    "R": "R_mm",
    "r": "r_mm",
    "l1": "l1_mm",
    "l2": "l2_mm",
    "motor_azimuth": "motor_azimuth_deg",
    "joint_azimuth": "joint_azimuth_deg",
}
"""The ``[calibration]`` keys of each :data:`p3dof.model.legs.LEG_PARAMETERS` entry (three values, one per leg)."""


def _legs(r: _Reader, probs: list[str], design: PlatformGeometry) -> LegGeometry | None:
    """The ``[calibration]`` table: the rig as built, three values per key (legs 1, 2, 3)."""
    tab = r.table("calibration")
    r.known("calibration", set(CALIBRATION_KEYS.values()) | {"note"})
    base = LegGeometry.from_design(design).as_dict()
    vals: dict[str, Any] = {}
    bad = False
    for name in LEG_PARAMETERS:
        key = CALIBRATION_KEYS[name]
        v = tab.get(key)
        if v is None:
            vals[name] = base[name]
            continue
        ok = isinstance(v, list) and len(v) == 3
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        lo, hi = (-360.0, 360.0) if key.endswith("_deg") else (1.0, 1e5)
        if not ok or not all(lo <= x <= hi for x in v):
            probs.append(f"calibration.{key}: must be three numbers in [{lo:g}, {hi:g}] (legs 1, 2, 3), got {v!r}")
            bad = True
            continue
        vals[name] = tuple(math.radians(x) if key.endswith("_deg") else mm_to_m(x) for x in v)
    if "note" in tab and not isinstance(tab["note"], str):
        probs.append("calibration.note: must be a string")
    if bad:
        return None
    try:
        return LegGeometry(**{**base, **vals})
    except GeometryError as e:
        probs.append(f"calibration.{CALIBRATION_KEYS.get(e.parameter, e.parameter)}: {e.reason}")
        return None


def _motor(r: _Reader, probs: list[str]) -> MotorSpec:
    """The [motor] table. A curve (``pullout_rpm``/``pullout_Nm``: a stepper's pull-out torque or a
    servo's peak torque) is the datasheet's; with a holding torque and no curve, the generic shape
    is the explicit, warned fallback (:meth:`MotorSpec.generic_for`); an empty table is the
    default motor (the 34HS59-5004D's datasheet curve at 48 V)."""
    d = MotorSpec()
    tab = r.table("motor")
    r.known("motor", _MOTOR_KEYS)
    holding = r.number("motor", "holding_torque_Nm", d.holding_torque, 1e-3, 1e4)
    name = r.string("motor", "name", d.name)
    kind = r.string("motor", "kind", "stepper")
    common: dict[str, Any] = {
        "name": name,
        "holding_torque": holding,
        "rotor_inertia": r.number("motor", "rotor_inertia_kgm2", d.rotor_inertia, 0.0, 10.0),
        "gearbox_efficiency": r.number("motor", "gearbox_efficiency", d.gearbox_efficiency, 0.05, 1.0),
        "max_step_rate": r.number("motor", "max_step_rate_hz", d.max_step_rate, 1.0, 1e7),
        "kind": kind,
        "rated_torque": r.number("motor", "rated_torque_Nm", 0.0, 0.0, 1e4),
        "peak_torque": r.number("motor", "peak_torque_Nm", 0.0, 0.0, 1e5),
        "rated_rpm": r.number("motor", "rated_rpm", 0.0, 0.0, 1e5),
    }
    curve = _curve(r, probs, "pullout_rpm", "pullout_Nm")
    cont = _curve(r, probs, "continuous_rpm", "continuous_Nm")
    if cont is not None:
        common["continuous_rpm"], common["continuous_torque"] = cont
    if curve is not None:
        common.update(
            curve_rpm=curve[0],
            curve_torque=curve[1],
            supply_v=r.number("motor", "supply_v", 0.0, 0.0, 1e4),
            driver=r.string("motor", "driver", ""),
            source=r.string("motor", "source", "the rig file's [motor] curve"),
        )
    elif "holding_torque_Nm" in tab and (holding != d.holding_torque or name != d.name):
        common.update(supply_v=0.0, driver="", source=r.string("motor", "source", ""), generic=True)
        from p3dof.model.actuators import _CURVE_RPM, _generic_pullout

        common.update(curve_rpm=_CURVE_RPM, curve_torque=_generic_pullout(holding, _CURVE_RPM))
        if not common["source"]:
            common["source"] = "generic shape scaled to the holding torque (no datasheet curve)"
    try:
        return MotorSpec(**common)
    except InvalidInputError as e:
        probs.append(f"motor.{e.field}: {str(e).split(': ', 1)[-1]}")
        return d


def _actuators(r: _Reader, probs: list[str]) -> Actuators:
    base = r.table("actuators")
    motors = []
    for n in (1, 2, 3):
        over = base.get(f"motor{n}", {})
        if not isinstance(over, dict):
            probs.append(f"actuators.motor{n}: must be a table")
            over = {}
        r.known("actuators", _ACTUATOR_KEYS, f"actuators.motor{n}", over)
        merged = {k: v for k, v in base.items() if not k.startswith("motor")}
        merged.update(over)
        where = f"actuators.motor{n}" if over else "actuators"

        def num(
            key: str,
            default: float,
            lo: float,
            hi: float,
            integer: bool = False,
            n: int = n,
            over: dict[str, Any] = over,
            merged: dict[str, Any] = merged,
        ) -> float:
            w = f"actuators.motor{n}" if key in over else "actuators"
            return r.number("actuators", key, default, lo, hi, integer, table=merged, where=w)

        ms = num("microsteps", 8, 1, 128, integer=True)
        if ms not in MICROSTEPS:
            probs.append(f"{where}.microsteps: {ms:g} is not a power of two in 1..128")
            ms = 8
        direction = num("direction", 1, -1, 1, integer=True)
        if direction not in (1, -1):
            probs.append(f"{where}.direction: must be 1 or -1, got {direction:g}")
            direction = 1
        motors.append(
            Actuator(
                full_steps_per_rev=int(num("full_steps_per_rev", 200, 1, 10000, integer=True)),
                microsteps=int(ms),
                gear_ratio=num("gear_ratio", 1.0, 0.01, 1000.0),
                direction=int(direction),
                zero_offset=math.radians(num("zero_offset_deg", 0.0, -180.0, 180.0)),
                max_speed=math.radians(num("max_speed_deg_s", 180.0, 0.1, 5000.0)),
                max_accel=math.radians(num("max_accel_deg_s2", 1800.0, 0.1, 1e6)),
            )
        )
    r.known("actuators", _ACTUATOR_KEYS | {"motor1", "motor2", "motor3"})
    try:
        return Actuators((motors[0], motors[1], motors[2]))
    except InvalidInputError as e:
        probs.append(f"actuators.{e.field}: {str(e).split(': ', 1)[-1]} (the controller drives all three alike)")
        return Actuators()


_HOMING_KEYS = {"seek_speed_deg_s", "reseek_speed_deg_s", "backoff_deg", "max_travel_deg", "switch_at_deg"}


def _homing(r: _Reader, actuators: Actuators) -> Homing:
    """``[homing]``: speeds no faster than the slowest motor's ``max_speed_deg_s``; the switch
    position one number for all three motors or a list of three, in crank degrees."""
    d = Homing()
    top = math.degrees(min(m.max_speed for m in actuators.motors))
    seek = r.number("homing", "seek_speed_deg_s", min(math.degrees(d.seek_speed), top), 0.01, top)
    reseek = r.number("homing", "reseek_speed_deg_s", min(math.degrees(d.reseek_speed), seek), 0.01, top)
    backoff = r.number("homing", "backoff_deg", math.degrees(d.backoff), 0.01, 90.0)
    travel = r.number("homing", "max_travel_deg", math.degrees(d.max_travel), 1.0, 360.0)
    # default: 47.25 deg below the zero on the side homing seeks (negative steps; direction -1 flips it)
    side = [math.degrees(d.switch_at[0]) * m.direction for m in actuators.motors]
    raw = r.table("homing").get("switch_at_deg", side)
    vals = raw if isinstance(raw, list) else [raw] * 3
    sw = []
    for n, v in enumerate(vals if len(vals) == 3 else [], 1):
        fv = as_finite_number(v)
        if fv is None or not -180.0 <= fv <= 180.0:
            r.probs.append(f"homing.switch_at_deg: motor {n}: must be a number in [-180, 180], got {v!r}")
            fv = math.degrees(d.switch_at[0])
        sw.append(math.radians(fv))
    if len(sw) != 3:
        r.probs.append(f"homing.switch_at_deg: one number or a list of 3, got {raw!r}")
        sw = list(d.switch_at)
    r.known("homing", _HOMING_KEYS)
    return Homing(
        math.radians(seek), math.radians(reseek), math.radians(backoff), math.radians(travel), (sw[0], sw[1], sw[2])
    )


def default_path() -> Path:
    """The per-user rig file: ``$XDG_CONFIG_HOME/p3dof/rig.toml`` (``~/.config/p3dof/rig.toml``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "p3dof" / "rig.toml"


def resolve_path(explicit: str | Path | None = None) -> Path | None:
    """Which rig file applies: ``explicit`` (``--rig``), else ``$P3DOF_RIG``, else the per-user file
    if it exists, else None (the built-in defaults).

    Raises:
        RigError: ``--rig`` or ``$P3DOF_RIG`` names a file that does not exist.
    """
    for given, what in ((explicit, "--rig"), (os.environ.get("P3DOF_RIG"), "$P3DOF_RIG")):
        if given:
            p = Path(given).expanduser()
            if not p.exists():
                raise RigError(str(p), [f"no such rig file (from {what}); `p3dof rig init --out {p}` writes one"])
            if p.is_dir():
                raise RigError(str(p), [f"is a folder, not a rig file (from {what})"])
            return p
    d = default_path()
    return d if d.is_file() else None


def load_toml(text: str) -> dict[str, Any]:
    """Parse TOML text (:mod:`tomllib`, or ``tomli`` before Python 3.11)."""
    out: dict[str, Any] = tomllib.loads(text)
    return out


def template(motor: str | None = None, supply_v: float | None = None) -> str:
    """The documented rig file with the defaults (``p3dof rig init``); ``motor`` (a name of the
    motor library, :mod:`p3dof.model.motorlib`) at ``supply_v`` [V] fills its ``[motor]`` table (default:
    the 34HS59-5004D at 48 V, from the maker's chart).

    Raises:
        InvalidInputError: ``motor`` is not in the library, or its sheet has no curve at ``supply_v``.
    """
    from p3dof.model.motorlib import rig_table

    table = rig_table(motor or "34HS59-5004D", supply_v)
    table = table.replace(
        "[motor]\n",
        "[motor]\n# The motors' torque (the same for all three), for `p3dof size` and the torque report.\n",
        1,
    )
    return _TEMPLATE.replace("@MOTOR@\n", table + "\n")


_TEMPLATE = """\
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


def save_offsets(path: str | Path, offsets_deg: dict[int, float]) -> None:
    """Write motor zero offsets [deg] into a rig file (``[actuators.motorN] zero_offset_deg``),
    keeping its comments and layout (tomlkit), and check the result still loads.

    Args:
        path: The rig file.
        offsets_deg: Motor number (1..3) -> offset [deg].

    Raises:
        RigError: The file cannot be read or written, or would not be valid afterwards.
    """
    import tomlkit

    p = Path(path)
    try:
        doc = tomlkit.parse(read_text_capped(p))
    except OSError as e:
        raise RigError(str(p), [f"cannot read the rig file: {e.strerror or e}"]) from None
    except Exception as e:  # tomlkit's parse errors
        raise RigError(str(p), [f"not a valid TOML file: {e}"]) from None
    if "actuators" not in doc:
        doc["actuators"] = tomlkit.table()
    act = doc["actuators"]
    for n, deg in sorted(offsets_deg.items()):
        if n not in (1, 2, 3) or not math.isfinite(deg) or not -180.0 <= deg <= 180.0:
            raise RigError(str(p), [f"actuators.motor{n}.zero_offset_deg: {deg!r} is not an offset in [-180, 180] deg"])
        key = f"motor{n}"
        if key not in act:
            act[key] = tomlkit.table()
        act[key]["zero_offset_deg"] = round(float(deg), 6)
    text = tomlkit.dumps(doc)
    Rig.from_dict(tomllib.loads(text), p)  # still valid
    try:
        p.write_text(text)
    except OSError as e:
        raise RigError(str(p), [f"cannot write the rig file: {e.strerror or e}"]) from None
