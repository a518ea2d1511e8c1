"""Motion cueing: car telemetry -> platform target (heave, roll, pitch), kept inside the workspace.

Classical washout (Reid & Nahon 1985), three channels:

1. heave: vertical acceleration through a 3rd-order washout to a displacement that returns to zero;
2. tilt coordination: low-passed longitudinal/lateral acceleration -> pitch/roll = asin(a/g),
   rate-limited so the tilt itself is not felt;
3. rotational: the onset of the car's body roll/pitch (high-passed rates, integrated).

Filters are continuous-time transfer functions discretised with the bilinear (Tustin) transform for
whatever step they are called with (coefficients are recomputed when ``dt`` changes), so the same
profile behaves the same at 100 Hz or 1 kHz.

Then the target is rotated about the chosen point on the plate normal; the pipeline soft-limits it
into the *reachable* workspace (:class:`p3dof.model.workspace.WorkspaceLimiter`).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError
from p3dof.files import DATA_DIR, read_text_capped
from p3dof.model.values import Target, as_finite_number
from p3dof.telemetry.sample import TelemetrySample

if TYPE_CHECKING:  # imported at run time where used: both modules import this one
    from p3dof.cueing.effects import EffectsSettings
    from p3dof.cueing.mpc import MpcSettings

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

G = 9.80665
DEFAULT_PROFILE_PATH = DATA_DIR / "default_profile.toml"

__all__ = [
    "HeaveSettings",
    "MotionCueing",
    "PlatformSettings",
    "Profile",
    "RateLimiter",
    "RotationSettings",
    "TiltSettings",
    "TransferFunction",
    "load_profile",
    "save_profile",
]


# ============================================================================= filters
class TransferFunction:
    """A continuous SISO transfer function b(s)/a(s) run in discrete time (Tustin, any dt).

    Args:
        b, a: Polynomial coefficients in s, highest power first (len(b) <= len(a)).
    """

    def __init__(self, b: ArrayLike, a: ArrayLike) -> None:
        self.b = np.atleast_1d(np.asarray(b, float))
        self.a = np.atleast_1d(np.asarray(a, float))
        self.n = len(self.a) - 1
        self.b = np.r_[np.zeros(self.n + 1 - len(self.b)), self.b]
        self._dt: float | None = None
        self._bd: list[float] = []
        self._ad: list[float] = []
        self.reset()

    def reset(self) -> None:
        self._x = [0.0] * self.n  # past inputs, newest first
        self._y = [0.0] * self.n  # past outputs

    def _discretise(self, dt: float) -> None:
        # substitute s = (2/dt)(1 - z^-1)/(1 + z^-1); multiply through by (1 + z^-1)^n
        n, k = self.n, 2.0 / dt
        num = np.zeros(n + 1)
        den = np.zeros(n + 1)
        for i in range(n + 1):  # coefficient of s^(n-i)
            p = n - i
            poly = np.array([1.0])
            for _ in range(p):
                poly = np.convolve(poly, [k, -k])
            for _ in range(n - p):
                poly = np.convolve(poly, [1.0, 1.0])
            num += self.b[i] * poly
            den += self.a[i] * poly
        self._bd = [float(v) for v in num / den[0]]
        self._ad = [float(v) for v in den / den[0]]
        self._dt = dt

    def __call__(self, u: float, dt: float) -> float:
        if self._dt is None or abs(dt - self._dt) > 1e-9 * max(dt, 1e-12):
            self._discretise(dt)
        b, a, xs, ys = self._bd, self._ad, self._x, self._y
        y = b[0] * u
        for i in range(self.n):
            y += b[i + 1] * xs[i] - a[i + 1] * ys[i]
        if self.n:
            xs.insert(0, u)
            xs.pop()
            ys.insert(0, y)
            ys.pop()
        return y


class RateLimiter:
    """Limits how fast a signal may change [units/s]."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.y = 0.0

    def reset(self, y: float = 0.0) -> None:
        self.y = y

    def __call__(self, u: float, dt: float) -> float:
        step = self.rate * dt
        self.y += min(step, max(-step, u - self.y))
        return self.y


# ============================================================================= profile
@dataclass
class HeaveSettings:
    gain: float = 0.3
    invert: bool = False
    hp_omega_radps: float = 2.5
    hp_zeta: float = 1.0
    hp_omega_b_radps: float = 1.0
    input_limit_mps2: float = 15.0


@dataclass
class TiltSettings:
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
    gain_roll: float = 1.0
    gain_pitch: float = 1.0
    hp_omega_radps: float = 1.0


@dataclass
class PlatformSettings:
    rotation_center_height_m: float = 0.0
    soft_knee: float = 0.7
    soft_margin: float = 0.02
    motor_gain_k: float = 0.0


def _effects_settings() -> EffectsSettings:
    from p3dof.cueing.effects import EffectsSettings

    return EffectsSettings()


def _mpc_settings() -> MpcSettings:
    from p3dof.cueing.mpc import MpcSettings

    return MpcSettings()


@dataclass
class Profile:
    """A cueing profile (TOML: top-level ``algorithm``, sections [heave], [tilt], [rotation],
    [platform], and [mpc] for ``algorithm = "mpc"``)."""

    heave: HeaveSettings = field(default_factory=HeaveSettings)
    tilt: TiltSettings = field(default_factory=TiltSettings)
    rotation: RotationSettings = field(default_factory=RotationSettings)
    platform: PlatformSettings = field(default_factory=PlatformSettings)
    mpc: MpcSettings = field(default_factory=_mpc_settings)
    effects: EffectsSettings = field(default_factory=_effects_settings)
    algorithm: str = "classical"
    """``"classical"`` (washout, the default) or ``"mpc"`` (:mod:`p3dof.cueing.mpc`)."""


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

_SECTIONS = {
    "heave": HeaveSettings,
    "tilt": TiltSettings,
    "rotation": RotationSettings,
    "platform": PlatformSettings,
    "mpc": None,
    "effects": None,
}
ALGORITHMS = ("classical", "mpc")
MPC_PROFILE_PATH = DATA_DIR / "mpc_profile.toml"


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


def _effect_ranges() -> dict[str, tuple[float, float]]:
    from p3dof.cueing.effects import EFFECT_RANGES

    return EFFECT_RANGES


def _mpc_ranges() -> dict[str, tuple[float, float]]:
    from p3dof.cueing.mpc import MPC_RANGES

    return MPC_RANGES


def _profile_from(data: dict[str, Any]) -> Profile:
    prof = Profile()
    for sec, content in data.items():
        if sec == "algorithm":
            if content not in ALGORITHMS:
                raise InvalidInputError("algorithm", content, f"must be one of {', '.join(ALGORITHMS)}")
            prof.algorithm = content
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
                ranges = _mpc_ranges() if sec == "mpc" else _effect_ranges() if sec == "effects" else _RANGES
                lo, hi = ranges.get(key, (-math.inf, math.inf))
                if not lo <= val <= hi:
                    raise InvalidInputError(f"{sec}.{key}", val, f"must be in [{lo:g}, {hi:g}]")
            setattr(obj, key, val)
    p = prof.platform
    if not 0.0 < p.soft_knee < 1.0 - p.soft_margin < 1.0:
        raise InvalidInputError("platform.soft_knee", p.soft_knee, "need 0 < soft_knee < 1 - soft_margin < 1")
    return prof


# ============================================================================ cueing
class MotionCueing:
    """Classical washout from :class:`TelemetrySample` to :class:`Target`.

    Args:
        profile: Settings (default: ``load_profile()``).
    """

    def __init__(self, profile: Profile | None = None) -> None:
        self.profile = profile if profile is not None else load_profile()
        h, t, r = self.profile.heave, self.profile.tilt, self.profile.rotation
        w, z, wb = h.hp_omega_radps, h.hp_zeta, h.hp_omega_b_radps
        # heave displacement = s / ((s^2 + 2 z w s + w^2)(s + wb)) * a
        self.heave_tf = TransferFunction([1.0, 0.0], np.convolve([1.0, 2 * z * w, w * w], [1.0, wb]))
        lw, lz = t.lp_omega_radps, t.lp_zeta
        self.lp_x = TransferFunction([lw * lw], [1.0, 2 * lz * lw, lw * lw])
        self.lp_y = TransferFunction([lw * lw], [1.0, 2 * lz * lw, lw * lw])
        self.tilt_rate_pitch = RateLimiter(math.radians(t.rate_limit_deg_s))
        self.tilt_rate_roll = RateLimiter(math.radians(t.rate_limit_deg_s))
        # rotational: angle = 1/(s + w) * rate  (high-passed rate, integrated)
        self.rot_roll = TransferFunction([1.0], [1.0, r.hp_omega_radps])
        self.rot_pitch = TransferFunction([1.0], [1.0, r.hp_omega_radps])
        self.last: dict[str, float] = {}
        self.live = (1.0, 1.0, 1.0, 1.0)
        """Live multipliers (master, heave, tilt, rotation) on the profile's gains (the view's sliders)."""
        from p3dof.cueing.effects import Effects

        fx = self.profile.effects
        self.effects = Effects(fx) if fx.any else None
        self.last_effects = (0.0, 0.0, 0.0)
        """The ``[effects]`` layer, or None when every effect is off (the output is then the washout's)."""

    def reset(self) -> None:
        for f in (self.heave_tf, self.lp_x, self.lp_y, self.rot_roll, self.rot_pitch):
            f.reset()
        self.tilt_rate_pitch.reset()
        self.tilt_rate_roll.reset()
        if self.effects is not None:
            self.effects.reset()

    def update(self, s: TelemetrySample, dt: float) -> Target:
        """Advance the filters by ``dt`` [s] with sample ``s``; return the (unlimited) target."""
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        h, t, r, p = self.profile.heave, self.profile.tilt, self.profile.rotation, self.profile.platform
        ax, ay, az = s.accel
        lim = h.input_limit_mps2
        gm, gh, gt, gr = self.live
        heave = gm * gh * h.gain * self.heave_tf(max(-lim, min(lim, az)), dt) * (-1 if h.invert else 1)
        max_tilt = math.radians(t.max_tilt_deg)

        def tilt(a: float) -> float:
            return math.asin(max(-1.0, min(1.0, a / G)))

        # braking (ax < 0) lowers the nose (+pitch); left turn (ay > 0) lowers the right side (+roll)
        pitch_t = -gm * gt * t.gain_pitch * tilt(self.lp_x(ax, dt)) * (-1 if t.invert_pitch else 1)
        roll_t = gm * gt * t.gain_roll * tilt(self.lp_y(ay, dt)) * (-1 if t.invert_roll else 1)
        pitch_t = self.tilt_rate_pitch(max(-max_tilt, min(max_tilt, pitch_t)), dt)
        roll_t = self.tilt_rate_roll(max(-max_tilt, min(max_tilt, roll_t)), dt)
        roll_r = gm * gr * r.gain_roll * self.rot_roll(s.angular_velocity[0], dt)
        pitch_r = gm * gr * r.gain_pitch * self.rot_pitch(s.angular_velocity[1], dt)
        roll, pitch = roll_t + roll_r, pitch_t + pitch_r
        hc = p.rotation_center_height_m
        heave += hc * (1.0 - math.cos(roll) * math.cos(pitch))
        if self.effects is not None:
            eh, er, ep = self.effects.update(s, dt)
            self.last_effects = (gm * eh, gm * er, gm * ep)
            heave, roll, pitch = heave + gm * eh, roll + gm * er, pitch + gm * ep
        self.last = {
            "heave": heave,
            "roll_tilt": roll_t,
            "pitch_tilt": pitch_t,
            "roll_rot": roll_r,
            "pitch_rot": pitch_r,
        }
        return Target(heave, roll, pitch)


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
    import copy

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
        start = MPC_PROFILE_PATH if out.algorithm == "mpc" else DEFAULT_PROFILE_PATH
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
    if out.algorithm != "classical" or "algorithm" in root:
        root["algorithm"] = out.algorithm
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
        from p3dof.model.rig import Rig

        Rig.from_dict(tomllib.loads(new), p)  # and the rig file around it too (RigError otherwise)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(new)
        tmp.replace(p)
    except OSError as e:
        raise InvalidInputError("profile", str(p), f"cannot write it: {e.strerror or e}") from None
    return p
