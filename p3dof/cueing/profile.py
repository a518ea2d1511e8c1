"""Cueing profiles: the settings of every section, and reading and writing them as TOML.

A profile is a TOML file (or a rig file's inline ``[cueing.profile]`` table): the top-level
``algorithm`` (:class:`Algorithm`) and one table per section: ``[heave]``, ``[tilt]``,
``[rotation]`` (the classical washout, :mod:`p3dof.cueing.washout`; the MPC's fallback too),
``[platform]`` (soft limit, rotation centre, motor gain k), ``[mpc]`` (:mod:`p3dof.cueing.mpc`) and
``[effects]`` (:mod:`p3dof.cueing.effects`). Missing keys take the defaults; every numeric key has
an allowed range (:data:`MPC_RANGES`, :data:`EFFECT_RANGES` and the classical sections' ranges).
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass, field, fields
from enum import Enum
from pathlib import Path
from typing import Any

from p3dof.exceptions import InvalidInputError
from p3dof.files import DATA_DIR, read_text_capped
from p3dof.model.rig import Rig
from p3dof.model.values import as_finite_number

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_PROFILE_PATH = DATA_DIR / "default_profile.toml"
"""The bundled classical profile (its comments explain every key)."""
MPC_PROFILE_PATH = DATA_DIR / "mpc_profile.toml"
"""The bundled MPC profile (``load_profile("mpc")``)."""

__all__ = [
    "DEFAULT_PROFILE_PATH",
    "EFFECT_RANGES",
    "MPC_PROFILE_PATH",
    "MPC_RANGES",
    "Algorithm",
    "EffectsSettings",
    "HeaveSettings",
    "MpcSettings",
    "PlatformSettings",
    "Profile",
    "RotationSettings",
    "TiltSettings",
    "load_profile",
    "save_profile",
]


class Algorithm(str, Enum):
    """The cueing algorithm a profile asks for (its top-level ``algorithm`` key; the member's value is
    the TOML text)."""

    CLASSICAL = "classical"
    """The classical washout (:mod:`p3dof.cueing.washout`), the default."""
    MPC = "mpc"
    """Model-predictive cueing (:mod:`p3dof.cueing.mpc`)."""

    def __str__(self) -> str:
        return self.value


@dataclass
class HeaveSettings:
    """The ``[heave]`` section: the vertical acceleration through the 3rd-order washout (gain, filter
    frequencies [rad/s] and damping, input clip [m/s^2])."""

    gain: float = 0.3
    invert: bool = False
    hp_omega_radps: float = 2.5
    hp_zeta: float = 1.0
    hp_omega_b_radps: float = 1.0
    input_limit_mps2: float = 15.0


@dataclass
class TiltSettings:
    """The ``[tilt]`` section: tilt coordination (gains, low-pass [rad/s], tilt cap [deg] and rate
    limit [deg/s])."""

    gain_pitch: float = 1.0
    gain_roll: float = 1.0
    invert_pitch: bool = False
    invert_roll: bool = False
    lp_omega_radps: float = 5.0
    lp_zeta: float = 1.0
    max_tilt_deg: float = 12.0
    rate_limit_deg_s: float = 5.0


@dataclass
class RotationSettings:
    """The ``[rotation]`` section: the onset of the car's body roll and pitch (gains, high-pass
    [rad/s])."""

    gain_roll: float = 1.0
    gain_pitch: float = 1.0
    hp_omega_radps: float = 1.0


@dataclass
class PlatformSettings:
    """The ``[platform]`` section: rotation centre height [m], the soft limit's knee and margin (shares
    of the reach), the motor gain k."""

    rotation_center_height_m: float = 0.0
    soft_knee: float = 0.7
    soft_margin: float = 0.02
    motor_gain_k: float = 0.0


@dataclass
class MpcSettings:
    """The ``[mpc]`` section (:mod:`p3dof.cueing.mpc`): horizon, weights, margin and bounds."""

    horizon_steps: float = 12
    step_s: float = 0.08
    weight_force: float = 0.05
    weight_rate: float = 50.0
    weight_return: float = 10.0
    weight_effort: float = 1.0
    margin: float = 0.1
    rate_limit_deg_s: float = 25.0
    heave_accel_mps2: float = 1.0


MPC_RANGES = {
    "horizon_steps": (2.0, 100.0),
    "step_s": (0.005, 0.5),
    "weight_force": (0.0, 1e3),
    "weight_rate": (0.0, 1e3),
    "weight_return": (0.0, 1e3),
    "weight_effort": (1e-6, 1e3),
    "margin": (0.0, 0.9),
    "rate_limit_deg_s": (0.1, 500.0),
    "heave_accel_mps2": (0.01, 100.0),
}
"""Allowed value of each ``[mpc]`` key."""


@dataclass
class EffectsSettings:
    """The ``[effects]`` section (:mod:`p3dof.cueing.effects`): each effect's switch and figures."""

    max_hz: float = 15.0
    road: bool = False
    road_gain: float = 1.0
    road_hp_hz: float = 3.0
    kerb_hz: float = 10.0
    kerb_mm: float = 1.0
    engine: bool = False
    engine_mm: float = 0.3
    engine_order: float = 0.5
    engine_max_rpm: float = 8000.0
    shift: bool = False
    shift_deg: float = 0.8
    shift_s: float = 0.12
    impacts: bool = False
    impact_mm: float = 2.0
    impact_mps3: float = 150.0
    impact_decay_s: float = 0.08

    @property
    def any(self) -> bool:
        """Whether any effect is on (else the cueing's output is exactly the washout's or the MPC's)."""
        return self.road or self.engine or self.shift or self.impacts


EFFECT_RANGES = {
    "max_hz": (0.5, 200.0),
    "road_gain": (0.0, 20.0),
    "road_hp_hz": (0.05, 50.0),
    "kerb_hz": (0.5, 100.0),
    "kerb_mm": (0.0, 10.0),
    "engine_mm": (0.0, 5.0),
    "engine_order": (0.01, 12.0),
    "engine_max_rpm": (500.0, 30000.0),
    "shift_deg": (0.0, 5.0),
    "shift_s": (0.01, 1.0),
    "impact_mm": (0.0, 20.0),
    "impact_mps3": (1.0, 1e5),
    "impact_decay_s": (0.005, 2.0),
}
"""Allowed value of each numeric ``[effects]`` key (units in the key names)."""


@dataclass
class Profile:
    """A cueing profile (TOML: top-level ``algorithm``, sections [heave], [tilt], [rotation],
    [platform], [mpc] for ``algorithm = "mpc"`` and [effects])."""

    heave: HeaveSettings = field(default_factory=HeaveSettings)
    tilt: TiltSettings = field(default_factory=TiltSettings)
    rotation: RotationSettings = field(default_factory=RotationSettings)
    platform: PlatformSettings = field(default_factory=PlatformSettings)
    mpc: MpcSettings = field(default_factory=MpcSettings)
    effects: EffectsSettings = field(default_factory=EffectsSettings)
    algorithm: Algorithm = Algorithm.CLASSICAL
    """:attr:`Algorithm.CLASSICAL` (washout, the default) or :attr:`Algorithm.MPC`."""


_RANGES: dict[str, tuple[float, float]] = {
    # filter frequencies and damping must be positive for stable filters; gains non-negative (signs are
    # the invert_* flags); tilt and rates physically sensible
    "gain": (0.0, 100.0),
    "gain_pitch": (0.0, 100.0),
    "gain_roll": (0.0, 100.0),
    "hp_omega_radps": (1e-3, 1e3),
    "hp_zeta": (1e-3, 100.0),
    "hp_omega_b_radps": (1e-3, 1e3),
    "lp_omega_radps": (1e-3, 1e3),
    "lp_zeta": (1e-3, 100.0),
    "input_limit_mps2": (1e-3, 1e3),
    "max_tilt_deg": (0.0, 45.0),
    "rate_limit_deg_s": (1e-3, 1e3),
    "rotation_center_height_m": (-2.0, 2.0),
    "soft_knee": (0.0, 1.0),
    "soft_margin": (0.0, 1.0),
    "motor_gain_k": (0.0, 10.0),
}
"""Allowed value of each numeric profile key (units in the key names)."""

_SECTIONS: dict[str, type] = {
    "heave": HeaveSettings,
    "tilt": TiltSettings,
    "rotation": RotationSettings,
    "platform": PlatformSettings,
    "mpc": MpcSettings,
    "effects": EffectsSettings,
}


def load_profile(path: str | Path | dict[str, Any] | None = None) -> Profile:
    """Read a TOML profile (a path, or an already parsed table such as a rig file's inline
    ``[cueing.profile]``); missing keys take the defaults.

    Raises:
        InvalidInputError: Unknown section or key (the message lists the valid ones), or a value of
            the wrong type / non-finite.
    """
    if isinstance(path, dict):
        return _profile_from(path)
    if path == "mpc":  # the bundled MPC profile
        path = MPC_PROFILE_PATH
    src = Path(path or DEFAULT_PROFILE_PATH)
    try:
        data = tomllib.loads(read_text_capped(src))
    except OSError as e:
        raise InvalidInputError("profile", str(src), f"cannot read the cueing profile: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InvalidInputError("profile", str(src), f"not a valid TOML file: {e}") from None
    return _profile_from(data)


def _profile_from(data: dict[str, Any]) -> Profile:
    prof = Profile()
    for sec, content in data.items():
        if sec == "algorithm":
            choices = [a.value for a in Algorithm]
            if not isinstance(content, str) or content not in choices:
                raise InvalidInputError("algorithm", content, f"must be one of {', '.join(choices)}")
            prof.algorithm = Algorithm(content)
            continue
        if not isinstance(content, dict):
            raise InvalidInputError(f"{sec}", content, f"must be a [{sec}] table; sections: {', '.join(_SECTIONS)}")
        if sec not in _SECTIONS:
            raise InvalidInputError(f"[{sec}]", sec, f"unknown profile section; valid: {', '.join(_SECTIONS)}")
        obj = getattr(prof, sec)
        valid = {f.name: f for f in fields(obj)}
        for key, val in content.items():
            if key not in valid:
                raise InvalidInputError(f"{sec}.{key}", val, f"unknown key; valid: {', '.join(valid)}")
            default = getattr(obj, key)
            if isinstance(default, bool):
                if not isinstance(val, bool):
                    raise InvalidInputError(f"{sec}.{key}", val, "must be true or false")
            else:
                fv = as_finite_number(val)
                if fv is None:
                    big = isinstance(val, int) and not isinstance(val, bool) and abs(val) >= 10**20
                    shown = f"an integer of {len(str(abs(val)))} digits" if big else val
                    raise InvalidInputError(f"{sec}.{key}", shown, "must be a finite number")
                val = fv
                ranges = MPC_RANGES if sec == "mpc" else EFFECT_RANGES if sec == "effects" else _RANGES
                lo, hi = ranges.get(key, (-math.inf, math.inf))
                if not lo <= val <= hi:
                    raise InvalidInputError(f"{sec}.{key}", val, f"must be in [{lo:g}, {hi:g}]")
            setattr(obj, key, val)
    p = prof.platform
    if not 0.0 < p.soft_knee < 1.0 - p.soft_margin < 1.0:
        raise InvalidInputError("platform.soft_knee", p.soft_knee, "need 0 < soft_knee < 1 - soft_margin < 1")
    return prof


def save_profile(
    path: str | Path,
    profile: Profile,
    master: float = 1.0,
    heave: float = 1.0,
    tilt: float = 1.0,
    rotation: float = 1.0,
    table: tuple[str, ...] = (),
) -> Path:
    """Write ``profile`` to a TOML file with live gains folded into its own (``master`` times the
    channel's: heave ``gain``; tilt ``gain_pitch``/``gain_roll``; rotation ``gain_roll``/``gain_pitch``).

    An existing file is updated in place, keeping its comments and layout (tomlkit); a new one starts
    from the bundled profile's text (its comments explain every key). With ``table`` (e.g.
    ``("cueing", "profile")``) the profile is the inline table at that path of the file — a rig
    file's ``[cueing.profile]`` — and the whole file must still load as a rig file. The result is read
    back before it replaces the file. (A new MPC profile starts from the bundled MPC profile's text.)

    Raises:
        InvalidInputError: The file cannot be read or written, is not TOML, or a folded gain leaves
            its allowed range.
    """
    import tomlkit

    out = copy.deepcopy(profile)
    out.heave.gain *= master * heave
    out.tilt.gain_pitch *= master * tilt
    out.tilt.gain_roll *= master * tilt
    out.rotation.gain_roll *= master * rotation
    out.rotation.gain_pitch *= master * rotation
    p = Path(path)
    if table and not p.exists():
        raise InvalidInputError("profile", str(p), "the rig file to update does not exist")
    try:
        start = MPC_PROFILE_PATH if out.algorithm == Algorithm.MPC else DEFAULT_PROFILE_PATH
        text = read_text_capped(p) if p.exists() else read_text_capped(start)
        doc = tomlkit.parse(text)
    except OSError as e:
        raise InvalidInputError("profile", str(p), f"cannot read it: {e.strerror or e}") from None
    except Exception as e:  # tomlkit's parse errors
        raise InvalidInputError("profile", str(p), f"not a valid TOML file: {e}") from None
    root: Any = doc
    for key in table:  # the profile's own table inside a rig file
        if key not in root or not isinstance(root[key], dict):
            root[key] = tomlkit.table()
        root = root[key]
    if out.algorithm != Algorithm.CLASSICAL or "algorithm" in root:
        root["algorithm"] = str(out.algorithm)
    for sec in _SECTIONS:
        tab = root.get(sec)
        if tab is None:
            tab = tomlkit.table()
            root[sec] = tab
        for f in fields(getattr(out, sec)):
            v = getattr(getattr(out, sec), f.name)
            if isinstance(v, float):
                v = round(v, 9)
            if f.name not in tab or tab[f.name] != v:  # untouched keys keep their text
                tab[f.name] = v
    new = tomlkit.dumps(doc)
    parsed: Any = tomllib.loads(new)
    for key in table:
        parsed = parsed[key]
    _profile_from(parsed)  # what we write must load
    if table:
        Rig.from_dict(tomllib.loads(new), p)  # and the rig file around it too (RigError otherwise)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(new)
        tmp.replace(p)
    except OSError as e:
        raise InvalidInputError("profile", str(p), f"cannot write it: {e.strerror or e}") from None
    return p
