"""The measurements file of ``p3dof calibrate``: one row per pose, read with every problem named.

A CSV file with a header row; ``#`` starts a comment line. Columns (any order):

========== ======== ===========================================================================
column     unit     what
========== ======== ===========================================================================
m1_deg     deg      crank 1 angle as the rig file believes it (``p3dof device status``)
m2_deg     deg      crank 2 (likewise)
m3_deg     deg      crank 3 (likewise)
roll_deg   deg      measured plate roll: positive lowers the right side (y < 0)
pitch_deg  deg      measured plate pitch: positive lowers the nose (x > 0)
heave_mm   mm       optional: plate-centre height above the design's home height h0 (or, with
                    ``heave_datum="free"``, above any fixed mark: a tape from the floor)
========== ======== ===========================================================================

Signs are those of ``docs/conventions.md`` (ISO 8855: x forward towards motor 1, y left, z up).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from p3dof.exceptions import P3dofError

__all__ = ["COLUMNS", "OPTIONAL_COLUMNS", "CalibrationError", "Measurements", "read_measurements", "write_measurements"]

COLUMNS = ("m1_deg", "m2_deg", "m3_deg", "roll_deg", "pitch_deg")
"""The required columns."""
OPTIONAL_COLUMNS = ("heave_mm",)
"""The optional columns."""

MAX_TILT_DEG = 60.0
"""Largest plate attitude a row may report [deg] (a 2-link rig tilts far less; more is a typo)."""
MAX_HEAVE_MM = 3000.0
"""Largest |heave| a row may report [mm]."""
MAX_ROWS = 10000
"""Most poses a file may hold (a calibration needs dozens; more is a mistake, and slow)."""


class CalibrationError(P3dofError, ValueError):
    """A calibration cannot run: a bad measurements file, too few poses, or a fit that failed. The
    message is one line and names the row and column where it can."""


@dataclass(frozen=True)
class Measurements:
    """Measured poses (SI units).

    Attributes:
        crank: Believed crank angles theta_n1 [rad], (N, 3).
        roll, pitch: Measured plate attitude [rad], (N,).
        heave: Measured plate height above the design home height [m], (N,), or None.
        source: Where they came from (a file name, "simulated").
    """

    crank: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    heave: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        n = self.crank.shape[0]
        shapes = [self.roll.shape, self.pitch.shape] + ([] if self.heave is None else [self.heave.shape])
        if self.crank.shape != (n, 3) or any(s != (n,) for s in shapes):
            raise CalibrationError(f"measurements of inconsistent shapes: crank {self.crank.shape}, others {shapes}")

    def __len__(self) -> int:
        return int(self.crank.shape[0])

    @property
    def columns(self) -> tuple[str, ...]:
        """The measured quantities: ("roll", "pitch") or ("roll", "pitch", "heave")."""
        return ("roll", "pitch") if self.heave is None else ("roll", "pitch", "heave")


def read_measurements(path: str | Path, motor_limit: float) -> Measurements:
    """Read a measurements file (see the module docstring).

    Args:
        path: The CSV file.
        motor_limit: The rig's crank limit [rad]: a row beyond it cannot have been measured.

    Raises:
        CalibrationError: (one line) unreadable or empty file, a missing or unknown column, a cell
            that is not a finite number, an angle beyond the motor limit or an attitude beyond
            +-60 deg, no rows.
    """
    from p3dof.files import read_text_capped

    p = Path(path)
    try:
        text = read_text_capped(p, 16 << 20)  # a few hundred rows in practice; /dev/zero is refused
    except OSError as e:
        raise CalibrationError(f"{p}: cannot read the measurements: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: not a text (CSV) file") from None
    lines = [
        (i, ln) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise CalibrationError(f"{p}: empty: needs a header ({', '.join(COLUMNS)}[, heave_mm]) and one row per pose")
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    valid = COLUMNS + OPTIONAL_COLUMNS
    unknown = [h for h in header if h not in valid]
    if unknown:
        raise CalibrationError(f"{p}: unknown column {unknown[0]!r} in the header; columns: {', '.join(valid)}")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise CalibrationError(
            f"{p}: missing column {missing[0]!r}; required: {', '.join(COLUMNS)} (heave_mm optional)"
        )
    dup = [h for h in header if header.count(h) > 1]
    if dup:
        raise CalibrationError(f"{p}: column {dup[0]!r} appears twice")
    if len(rows) < 2:
        raise CalibrationError(f"{p}: no measurements: only a header")
    if len(rows) - 1 > MAX_ROWS:
        raise CalibrationError(f"{p}: {len(rows) - 1} rows: at most {MAX_ROWS} poses (a calibration needs dozens)")
    lim = math.degrees(motor_limit)
    data = np.empty((len(rows) - 1, len(header)))
    for r, (row, (line, _)) in enumerate(zip(rows[1:], lines[1:])):
        if len(row) != len(header):
            raise CalibrationError(f"{p}: line {line}: {len(row)} values for {len(header)} columns")
        for c, (name, cell) in enumerate(zip(header, row)):
            try:
                v = float(cell)
            except ValueError:
                raise CalibrationError(f"{p}: line {line}, {name}: {cell.strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise CalibrationError(f"{p}: line {line}, {name}: {cell.strip()!r} is not a finite number")
            if name.startswith("m") and abs(v) > lim + 1e-9:
                raise CalibrationError(
                    f"{p}: line {line}, {name}: {v:g} deg is beyond the motor limit +/-{lim:g} deg: "
                    "the rig cannot have been there"
                )
            if name in ("roll_deg", "pitch_deg") and abs(v) > MAX_TILT_DEG:
                raise CalibrationError(f"{p}: line {line}, {name}: {v:g} deg is beyond +/-{MAX_TILT_DEG:g} deg")
            if name == "heave_mm" and abs(v) > MAX_HEAVE_MM:
                raise CalibrationError(f"{p}: line {line}, heave_mm: {v:g} mm is beyond +/-{MAX_HEAVE_MM:g} mm")
            data[r, c] = v
    col = {n: data[:, header.index(n)] for n in header}
    return Measurements(
        crank=np.radians(np.stack([col["m1_deg"], col["m2_deg"], col["m3_deg"]], axis=1)),
        roll=np.radians(col["roll_deg"]),
        pitch=np.radians(col["pitch_deg"]),
        heave=col["heave_mm"] * 1e-3 if "heave_mm" in col else None,
        source=str(p),
    )


def write_measurements(path: str | Path, m: Measurements) -> None:
    """Write measurements as a CSV file :func:`read_measurements` reads (deg, mm)."""
    cols = list(COLUMNS) + (["heave_mm"] if m.heave is not None else [])
    out = [",".join(cols)]
    for i in range(len(m)):
        vals = [*np.degrees(m.crank[i]), math.degrees(m.roll[i]), math.degrees(m.pitch[i])]
        if m.heave is not None:
            vals.append(m.heave[i] * 1e3)
        out.append(",".join(f"{v:.6f}" for v in vals))
    Path(path).write_text("\n".join(out) + "\n")
