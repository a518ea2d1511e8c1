"""The rig file's sections: what each TOML table holds, how it is read and checked.

The small section types (:class:`Link`, :class:`Smc3`, :class:`Payload`, :class:`Vr`), the keys
every table takes with their ranges, and one reader per table that turns it into SI values.
:class:`TableReader` collects every problem (``"section.key: why"``) instead of stopping at the
first, so :meth:`p3dof.model.rig.Rig.load` can list them all at once. The documented file is
:mod:`p3dof.model.rigtemplate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p3dof.exceptions import GeometryError, InvalidInputError
from p3dof.model.actuators import MICROSTEPS, Actuator, Actuators, Homing
from p3dof.model.cadspec import CAD_KEYS, CadSpec
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.legs import LEG_PARAMETERS, LegGeometry
from p3dof.model.motorlib import MotorSpec
from p3dof.model.values import as_finite_number, mm_to_m

__all__ = [
    "ACTUATOR_KEYS",
    "CALIBRATION_KEYS",
    "HOMING_KEYS",
    "MIN_WATCHDOG_MS",
    "MOTOR_KEYS",
    "Link",
    "Payload",
    "Smc3",
    "TableReader",
    "Vr",
    "read_actuators",
    "read_cad",
    "read_homing",
    "read_legs",
    "read_motor",
    "read_smc3",
    "read_vr",
    "read_watchdog",
    "relative_path",
]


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


MIN_WATCHDOG_MS = 20
"""The shortest device watchdog a rig file may set [ms] (0 is not a duration: "off" says that)."""


def read_watchdog(r: TableReader) -> float:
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


def relative_path(p: str, base: Path | None) -> str:
    q = Path(p).expanduser()
    if not q.is_absolute() and base is not None:
        q = base.parent / q
    return str(q)


class TableReader:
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


ACTUATOR_KEYS = {
    "full_steps_per_rev",
    "microsteps",
    "gear_ratio",
    "direction",
    "zero_offset_deg",
    "max_speed_deg_s",
    "max_accel_deg_s2",
}


_VR_AXES = ("forward", "left", "up")


def read_vr(r: TableReader) -> Vr:
    def point(kind: str) -> tuple[float, float, float]:
        f, left, up = (mm_to_m(r.number("vr", f"{kind}_{a}_mm", 0.0, -5000.0, 5000.0)) for a in _VR_AXES)
        return (f, left, up)

    head_given = any(f"head_{a}_mm" in r.table("vr") for a in _VR_AXES)
    r.known("vr", {f"{k}_{a}_mm" for k in ("cor", "head") for a in _VR_AXES})
    return Vr(point("cor"), point("head") if head_given else None)


def read_smc3(r: TableReader) -> Smc3:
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


MOTOR_KEYS = {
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
    r: TableReader, probs: list[str], rpm_key: str, nm_key: str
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


def read_cad(r: TableReader) -> CadSpec:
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


def read_legs(r: TableReader, probs: list[str], design: PlatformGeometry) -> LegGeometry | None:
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


def read_motor(r: TableReader, probs: list[str]) -> MotorSpec:
    """The [motor] table. A curve (``pullout_rpm``/``pullout_Nm``: a stepper's pull-out torque or a
    servo's peak torque) is the datasheet's; with a holding torque and no curve, the generic shape
    is the explicit, warned fallback (:meth:`MotorSpec.generic_for`); an empty table is the
    default motor (the 34HS59-5004D's datasheet curve at 48 V)."""
    d = MotorSpec()
    tab = r.table("motor")
    r.known("motor", MOTOR_KEYS)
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
    if name != d.name:
        common["mass"] = 0.0  # not stated: the default's mass is the 34HS59's
    generic = curve is None and "holding_torque_Nm" in tab and (holding != d.holding_torque or name != d.name)
    try:
        if generic:
            common.pop("holding_torque")
            source = r.string("motor", "source", "")
            if source:
                common["source"] = source
            return MotorSpec.generic_for(holding, **common)
        return MotorSpec(**common)
    except InvalidInputError as e:
        probs.append(f"motor.{e.field}: {str(e).split(': ', 1)[-1]}")
        return d


def read_actuators(r: TableReader, probs: list[str]) -> Actuators:
    base = r.table("actuators")
    motors = []
    for n in (1, 2, 3):
        over = base.get(f"motor{n}", {})
        if not isinstance(over, dict):
            probs.append(f"actuators.motor{n}: must be a table")
            over = {}
        r.known("actuators", ACTUATOR_KEYS, f"actuators.motor{n}", over)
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
    r.known("actuators", ACTUATOR_KEYS | {"motor1", "motor2", "motor3"})
    try:
        return Actuators((motors[0], motors[1], motors[2]))
    except InvalidInputError as e:
        probs.append(f"actuators.{e.field}: {str(e).split(': ', 1)[-1]} (the controller drives all three alike)")
        return Actuators()


HOMING_KEYS = {"seek_speed_deg_s", "reseek_speed_deg_s", "backoff_deg", "max_travel_deg", "switch_at_deg"}


def read_homing(r: TableReader, actuators: Actuators) -> Homing:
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
    r.known("homing", HOMING_KEYS)
    return Homing(
        math.radians(seek), math.radians(reseek), math.radians(backoff), math.radians(travel), (sw[0], sw[1], sw[2])
    )
