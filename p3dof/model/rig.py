"""The rig file: one TOML file per physical rig — geometry, actuators, link, park pose, cueing, solver.

Human units in the file, named in the keys (mm, deg, s); SI units in the API. Every command that
touches geometry, motors or the device takes ``--rig FILE``; without it p3dof looks at ``$P3DOF_RIG``
and then at the per-user file :func:`default_path` (``$XDG_CONFIG_HOME/p3dof/rig.toml``, normally
``~/.config/p3dof/rig.toml``); with none of them, the paper's rig (Table I, 34HS59-5004D at 1/8
microstepping). Command-line flags override values from the file.

:func:`template` is the documented file (``p3dof rig init``, its text in
:mod:`p3dof.model.rigtemplate`); :meth:`Rig.load` validates a file and reports **every** problem at
once (:class:`RigError`), each naming its key and the allowed range (the tables' readers and the
small section types are :mod:`p3dof.model.rigschema`).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from p3dof.exceptions import GeometryError, P3dofError, UnreachableError
from p3dof.files import read_text_capped
from p3dof.model.actuators import Actuators, Homing
from p3dof.model.cadspec import CadSpec
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.legs import LEG_PARAMETERS, LegGeometry
from p3dof.model.limits import MotorLimits
from p3dof.model.motorlib import MotorSpec, rig_table
from p3dof.model.rigschema import (
    CALIBRATION_KEYS,
    Link,
    Payload,
    Smc3,
    TableReader,
    Vr,
    read_actuators,
    read_cad,
    read_homing,
    read_legs,
    read_motor,
    read_smc3,
    read_vr,
    read_watchdog,
    relative_path,
)
from p3dof.model.rigtemplate import TEMPLATE
from p3dof.model.values import Target, m_to_mm, mm_to_m

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Rig", "RigError", "default_path", "load_toml", "resolve_path", "save_offsets", "template"]


class RigError(P3dofError, ValueError):
    """A rig file is invalid. ``problems`` lists every one (``"section.key: why"``)."""

    def __init__(self, path: str, problems: list[str]) -> None:
        self.path = path
        self.problems = list(problems)
        lines = "\n  ".join(self.problems)
        super().__init__(f"{path}: {len(self.problems)} problem(s):\n  {lines}")


@dataclass(frozen=True)
class Rig:
    """A physical rig (SI units).

    Attributes:
        name: Free text.
        geometry: Platform geometry (incl. the motor limit).
        actuators: How the three motors are mounted (steps, microsteps, gear, direction, zero, speed).
        link: The controller's connection.
        smc3: The SMC3 board's settings (only for ``--device smc3://``).
        motor: The motors' datasheet (the same motor for all three; ``p3dof size``).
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
        r = TableReader(data, probs)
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
        actuators = read_actuators(r, probs)
        homing = read_homing(r, actuators)
        link = Link(
            port=r.string("link", "port", ""),
            baud=int(r.number("link", "baud", 115200, 300, 4_000_000, integer=True)),
            status_interval=r.number("link", "status_interval_s", 0.05, 0.005, 5.0),
            watchdog=read_watchdog(r),
            grace=r.number("link", "grace_s", 2.0, 0.1, 3600.0),
        )
        r.known("link", {"port", "baud", "status_interval_s", "watchdog_ms", "grace_s"})
        smc3 = read_smc3(r)
        motor = read_motor(r, probs)
        payload = Payload(
            r.number("payload", "mass_kg", 95.0, 0.0, 1000.0), r.number("payload", "com_height_m", 0.30, -1.0, 3.0)
        )
        r.known("payload", {"mass_kg", "com_height_m"})
        vr = read_vr(r)
        lim_deg = math.degrees(g["motor_limit"])
        park = Target(
            mm_to_m(r.number("park", "heave_mm", 0.0, -500.0, 500.0)),
            math.radians(r.number("park", "roll_deg", 0.0, -lim_deg, lim_deg)),
            math.radians(r.number("park", "pitch_deg", 0.0, -lim_deg, lim_deg)),
        )
        r.known("park", {"heave_mm", "roll_deg", "pitch_deg"})
        if not any(p.startswith("geometry.") for p in probs):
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
                profile = None if prof == "default" else relative_path(prof, path)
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
                        by_source[scheme] = relative_path(v, path)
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
        cad = read_cad(r)
        if r.table("cad") and not any(p.startswith(("geometry.", "cad.")) for p in probs):  # parts set for this rig
            probs += [f"cad.{m.split(': ', 1)[0]}_mm: {m.split(': ', 1)[1]}" for m in cad.problems_with(geometry)]
        legs = read_legs(r, probs, geometry) if "calibration" in data else None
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


def _name(p: str | dict[str, Any] | None) -> str:
    return "bundled default" if p is None else ("inline table" if isinstance(p, dict) else str(p))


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
    table = rig_table(motor or "34HS59-5004D", supply_v)
    table = table.replace(
        "[motor]\n",
        "[motor]\n# The motors' torque (the same for all three), for `p3dof size` and the torque report.\n",
        1,
    )
    return TEMPLATE.replace("@MOTOR@\n", table + "\n")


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
