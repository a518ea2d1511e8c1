"""Kinematic calibration: the crank zero offsets (and the per-leg build errors) from measured poses.

The model is the project's own forward kinematics (:class:`p3dof.model.legs.LegPlatform`: the design of
:class:`p3dof.model.geometry.PlatformGeometry`, one value per leg): the true crank angle of motor n is the
angle the rig file believes plus its error e_n, and the plate goes where the legs put it. The fit
minimises the measurement residuals (roll and pitch, optionally heave), each divided by its stated
precision, with :func:`scipy.optimize.least_squares` — the classical approach to the kinematic
calibration of parallel mechanisms from measured poses (least squares on the closure equations,
with an identifiability analysis; e.g. W. Khalil and E. Dombre, *Modeling, Identification and
Control of Robots*, ch. 11, and J.-P. Merlet, *Parallel Robots*, ch. 9).

**Identifiability.** Not every parameter changes what the instruments see. The Jacobian of the
weighted residuals with respect to the free parameters (in units of 1 deg and 1 mm) is split by its
singular value decomposition; a direction whose standard error from these poses would exceed
``max_std`` (or which is exactly invisible) is held at the rig file's values and reported, never
invented. Examples: with roll and pitch only, the offset common to all three cranks moves the plate
(almost) only in heave — it is always held then, since only a second-order change of the tilt with
the crank angle would show it, and a build error of a fraction of a millimetre swamps that;
rotating all three motors together about z is a yaw no level sees; scaling every length alike
changes no angle.

**Standard errors** are those of the Gauss-Newton linearisation at the solution, scaled by the
residual variance (``sigma^2 = RSS / (m - k)``, m readings, k identified directions), so they do not
depend on the stated precisions' absolute values, only on their ratio.
"""

from __future__ import annotations

import math

import numpy as np

from p3dof.calibration.measurements import CalibrationError, Measurements
from p3dof.calibration.model import _LEGS, _UNIT, DATUM, PARAMETERS, Model, _pack, free_parameters
from p3dof.calibration.result import CalibrationResult, Direction, Parameter
from p3dof.model.legs import LegGeometry
from p3dof.model.rig import Rig

__all__ = ["calibrate"]


_MISMATCH = (
    "these measurements do not describe this rig (check the signs, the units, that the rows are the rig file's "
    "crank angles, and that heave_mm is measured from the design home height, else --heave-datum free)"
)

_LABEL = {"roll": "roll_deg", "pitch": "pitch_deg", "heave": "heave_mm"}


def _human(res: np.ndarray, columns: tuple[str, ...]) -> np.ndarray:
    """Residuals (N, q) [rad, rad, m] in deg, deg, mm."""
    scale = np.array([math.degrees(1.0), math.degrees(1.0), 1e3][: len(columns)])
    return np.asarray(res * scale)


def _rms(res: np.ndarray, columns: tuple[str, ...]) -> dict[str, float]:
    h = _human(res, columns)
    return {_LABEL[c]: float(np.sqrt(np.mean(h[:, i] ** 2))) for i, c in enumerate(columns)}


def _known(free: list[int], legs: LegGeometry) -> list[tuple[np.ndarray, str]]:
    """The combinations known to be invisible to some columns, as orthonormal bases (free, d) in
    scaled units over the free parameters, with what they are in words."""
    names = [PARAMETERS[i][0] for i in free]

    def span(*ws: dict[str, float]) -> np.ndarray:
        rows = np.array([[w.get(n, 0.0) for n in names] for w in ws])
        rows = rows[np.linalg.norm(rows, axis=1) > 0]
        return np.linalg.qr(rows.T)[0] if len(rows) else np.zeros((len(names), 0))

    a = legs.as_array()
    mm = a[:4] * 1e3
    psi = a[5]
    deg_per_mm = [math.degrees(1.0) / (a[1, n] * 1e3) for n in range(3)]
    # moving the plate frame's origin by (dx, dy) within the plate: dr_n, dpsi_n of each ball joint
    shift = [
        {
            **{f"r{n + 1}": math.cos(psi[n]) for n in range(3)},
            **{f"joint_az{n + 1}": -math.sin(psi[n]) * deg_per_mm[n] for n in range(3)},
        },
        {
            **{f"r{n + 1}": math.sin(psi[n]) for n in range(3)},
            **{f"joint_az{n + 1}": math.cos(psi[n]) * deg_per_mm[n] for n in range(3)},
        },
    ]
    size = {f"{lab}{n + 1}": mm[row, n] for row, lab in enumerate(("R", "r", "l1_", "l2_")) for n in range(3)}
    out = [
        (
            span({"zero1": 1, "zero2": 1, "zero3": 1}),
            "the crank offset common to all three motors: it moves the plate (almost) only in heave, so a "
            "level cannot see it (only through a second-order change of tilt, which build errors swamp): "
            "held; add heave_mm readings to fit it",
        ),
        (
            span({"motor_az1": 1, "motor_az2": 1, "motor_az3": 1}),
            "a rotation of the whole base about z: a yaw, which neither a level nor a height gauge sees",
        ),
        (
            span(size),
            "the overall size (every length scaled alike): angles alone do not see scale (add heave_mm readings)",
        ),
        (
            span(*shift),
            "where the plate's centre is within the plate: roll and pitch do not depend on it (heave_mm does)",
        ),
    ]
    if "heave_datum" in names:
        # a common crank offset d raises the plate by about l1 d near home: 1 deg ~ l1 * pi / 180 mm
        out.insert(
            0,
            (
                span(
                    {
                        "zero1": 1,
                        "zero2": 1,
                        "zero3": 1,
                        "heave_datum": -3.0 * float(np.mean(mm[2])) * math.radians(1.0),
                    }
                ),
                "the common crank offset against the zero of the heights: read from an arbitrary mark, only "
                "how the height changes with the crank angle separates them (poses farther apart, or heights "
                "from the design home height, --heave-datum design)",
            ),
        )
    return out


def _hidden(J: np.ndarray, H: np.ndarray, free: list[int], legs: LegGeometry) -> list[Direction]:
    """Describe the space ``H`` (free, h) of directions not fitted: first the known invisible
    combinations it contains, then what is left. Each direction's ``std`` is its standard error had it
    been fitted alone (1 / |J v|, inf when J does not see it at all)."""
    names = [PARAMETERS[i][0] for i in free]
    smax = float(np.linalg.norm(J, 2)) if J.size else 0.0

    def direction(v: np.ndarray, text: str) -> Direction:
        v = v / np.linalg.norm(v)
        if v[np.argmax(np.abs(v))] < 0:
            v = -v
        seen = float(np.linalg.norm(J @ v))
        std = math.inf if seen <= smax * 1e-9 else 1.0 / seen
        w = {names[i]: round(float(v[i]), 3) for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.2}
        return Direction(w, std, text)

    out: list[Direction] = []
    found = []
    if H.shape[1]:
        for B, text in _known(free, legs):
            if B.shape[1] and all(np.linalg.norm(H.T @ B[:, j]) > 0.95 for j in range(B.shape[1])):
                out += [direction(B[:, j], text) for j in range(B.shape[1])]
                found.append(B)
        rest = H
        if found:
            Q = np.linalg.qr(np.hstack(found))[0]
            rest = H - Q @ (Q.T @ H)
        U, sv, _ = np.linalg.svd(rest, full_matrices=False)
        out += [
            direction(U[:, i], "a combination these poses and columns do not determine well enough")
            for i in range(len(sv))
            if sv[i] > 0.5
        ]
    return out


def calibrate(
    rig: Rig,
    measurements: Measurements,
    fit: str = "offsets",
    *,
    sigma_deg: float = 0.05,
    sigma_mm: float = 0.5,
    max_std: float = 0.5,
    heave_datum: str = "design",
) -> CalibrationResult:
    """Fit the crank zero offsets (and with ``fit="geometry"`` the per-leg geometry) to measured poses.

    Args:
        rig: The rig file's rig: its design geometry (or its ``[calibration]`` as-built geometry,
            if any) and its zero offsets are the starting point.
        measurements: Believed crank angles and the measured attitude (and heave).
        fit: "offsets" (the three crank zero offsets) or "geometry" (those and R, r, l1, l2, the
            motor and ball-joint azimuths of every leg).
        sigma_deg: Precision of a roll/pitch reading [deg] (a digital level: ~0.05).
        sigma_mm: Precision of a heave reading [mm] (a tape: ~0.5, a dial gauge: ~0.02).
        max_std: A direction whose standard error from these poses would exceed this [deg or mm]
            is not fitted (held at the rig file's value and reported).
        heave_datum: "design": ``heave`` is the plate centre's height above the design home height;
            "free": heights from any fixed mark (the floor), whose zero is fitted too (the common
            crank offset is then seen only through how the height changes with the crank angle).

    Raises:
        CalibrationError: (one line) a pose the rig file's rig cannot assemble at, too few poses
            for what can be identified, nothing identifiable, or a fit that does not converge.
    """
    for name, v in (("sigma_deg", sigma_deg), ("sigma_mm", sigma_mm), ("max_std", max_std)):
        if not (math.isfinite(v) and v > 0):
            raise CalibrationError(f"{name} must be a positive number, got {v!r}")
    if heave_datum not in ("design", "free"):
        raise CalibrationError(f"heave_datum must be 'design' or 'free', got {heave_datum!r}")
    if heave_datum == "free" and measurements.heave is None:
        raise CalibrationError(
            "heave_datum 'free' fits the zero of the heave readings, but these measurements have none "
            "(no heave_mm column): leave it at 'design', or measure the heights too"
        )
    free = free_parameters(fit, heave_datum == "free")
    legs0 = rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry)
    cols = measurements.columns
    model = Model(legs0, measurements.crank, measurements.heave is not None, math.radians(sigma_deg), sigma_mm * 1e-3)
    meas = np.stack(
        [measurements.roll, measurements.pitch] + ([measurements.heave] if measurements.heave is not None else []),
        axis=1,
    )
    n = len(measurements)
    if n < 3:
        raise CalibrationError(f"{n} pose(s): a calibration needs at least 3 (a dozen for 0.1 deg)")
    distinct = len(np.unique(np.round(np.degrees(measurements.crank), 6), axis=0))
    if distinct < 3:  # the same pose measured again adds no direction, only a repeat of its readings
        raise CalibrationError(
            f"{n} rows but only {distinct} distinct crank pose(s): a calibration needs at least 3 different poses "
            "(`p3dof calibrate --plan N` suggests them)"
        )
    x0 = _pack(np.zeros(3), legs0)
    pred0, ok0 = model.predict(x0)
    if DATUM in free and ok0.all():  # the readings' zero: start from its least-squares value alone
        x0[DATUM] = float(np.mean(meas[:, 2] - pred0[:, 2]))
        pred0, ok0 = model.predict(x0)
    if not ok0.all():
        i = int(np.flatnonzero(~ok0)[0])
        raise CalibrationError(
            f"row {i + 1}: the rig as the rig file describes it cannot assemble at cranks "
            f"{np.degrees(measurements.crank[i]).round(3).tolist()} deg"
        )
    J0 = model.jacobian(x0, free)
    Jh = J0
    if measurements.heave is None:
        # Without heave the common crank offset shows only through the second-order change of the
        # tilt with the crank angle, which build errors swamp: hold it, always (and say so).
        c = np.array([1.0 if PARAMETERS[i][0] in ("zero1", "zero2", "zero3") else 0.0 for i in free]) / math.sqrt(3)
        Jh = J0 - np.outer(J0 @ c, c)
    _, s, Vt = np.linalg.svd(Jh, full_matrices=False)
    if Vt.shape[0] < len(free):  # fewer readings than parameters: the rest is invisible
        Vt = np.linalg.svd(np.vstack([Jh, np.zeros((len(free) - Jh.shape[0], len(free)))]))[2]
        s = np.concatenate([s, np.zeros(len(free) - len(s))])
    with np.errstate(divide="ignore"):
        std_dir = np.where(s > 0, 1.0 / s, np.inf)
    keep = (s > s[0] * 1e-9) & (std_dir <= max_std) if s[0] > 0 else np.zeros(len(s), bool)
    k = int(keep.sum())
    m = n * model.q
    if k == 0:
        raise CalibrationError(
            f"nothing can be identified from these {n} poses to +/-{max_std:g} (deg or mm): use poses "
            "farther apart (`p3dof calibrate --plan N`)"
        )
    if m - k < 2:
        need = math.ceil((k + 2) / model.q)
        raise CalibrationError(
            f"too few poses: {n} rows give {m} readings for {k} identifiable parameters; measure at least {need} poses"
        )
    V = Vt[keep].T  # (free, k): the fitted directions in scaled units

    def x_of(z: np.ndarray) -> np.ndarray:
        x = x0.copy()
        x[free] += (V @ z) * _UNIT[free]
        return np.asarray(x)

    def fun(z: np.ndarray) -> np.ndarray:
        return model.weighted(x_of(z), meas)

    def jac(z: np.ndarray) -> np.ndarray:
        return np.asarray(model.jacobian(x_of(z), free) @ V)

    from scipy.optimize import least_squares

    try:
        sol = least_squares(
            fun,
            np.zeros(k),
            jac=jac,
            method="lm",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=60,
        )
    except CalibrationError:
        raise CalibrationError(f"the fit ran into poses the rig cannot assemble at: {_MISMATCH}") from None
    xh = x_of(sol.x)
    pred, ok = model.predict(xh)
    if not sol.success or not ok.all() or not np.isfinite(sol.fun).all():
        raise CalibrationError(f"the fit did not converge ({sol.message}); check the measurements' signs and units")
    change = (xh - x0) / _UNIT  # deg, mm
    scale = np.concatenate([np.full(3, 10.0), np.abs(x0[3:15]) * 1e3 * 0.1, np.full(6, 10.0), [5000.0]])  # 10 deg, 10 %
    far = np.flatnonzero(np.abs(change) > scale)
    if far.size:
        i = int(far[0])
        raise CalibrationError(f"the fit moved {PARAMETERS[i][0]} by {change[i]:+.3g} {PARAMETERS[i][1]}: {_MISMATCH}")
    Jz = model.jacobian(xh, free) @ V
    rss = float(sol.fun @ sol.fun)
    # the residuals are weighted by the stated measurement uncertainty: a fit better than that
    # (rss / (m - k) < 1, e.g. repeated or simulated noise-free readings) does not make the result
    # more certain than the instrument, so the stated sigma is the floor of the standard errors
    s2 = max(rss / (m - k), 1.0)
    sigma_fit = math.sqrt(rss / (m - k))
    try:
        cov_z = s2 * np.linalg.inv(Jz.T @ Jz)
    except np.linalg.LinAlgError:
        raise CalibrationError("the fitted parameters are not independent at the solution") from None
    std_free = np.sqrt(np.maximum(np.diag(V @ cov_z @ V.T), 0.0))
    human = np.where(np.array([u for _, u in PARAMETERS]) == "deg", np.degrees(1.0), 1e3)
    params = []
    for i, (name, unit) in enumerate(PARAMETERS):
        fitted = i in free
        std = float(std_free[free.index(i)]) if fitted else 0.0
        params.append(Parameter(name, unit, float(x0[i] * human[i]), float(xh[i] * human[i]), std, fitted))
    hidden = _hidden(J0, Vt[~keep].T, free, legs0)
    res_after = pred - meas
    legs = legs0.with_array(xh[_LEGS])
    offsets0 = np.array([a.zero_offset for a in rig.actuators.motors])
    return CalibrationResult(
        fit=fit,
        rows=n,
        columns=cols,
        parameters=params,
        unidentified=hidden,
        rank=k,
        free=len(free),
        rms_before=_rms(pred0 - meas, cols),
        rms_after=_rms(res_after, cols),
        max_after={_LABEL[c]: float(np.max(np.abs(_human(res_after, cols)[:, i]))) for i, c in enumerate(cols)},
        sigma=sigma_fit,
        crank_errors=xh[:3].copy(),
        zero_offsets=offsets0 + xh[:3],
        legs=legs,
        residuals_after=_human(res_after, cols),
        basis=V.copy(),
        free_names=tuple(PARAMETERS[i][0] for i in free),
    )
