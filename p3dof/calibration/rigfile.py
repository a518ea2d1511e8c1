"""Write a calibration into a rig file, keeping its comments and layout (tomlkit, as
:func:`p3dof.model.rig.save_offsets` does)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from p3dof.calibration.result import CalibrationResult
from p3dof.files import read_text_capped
from p3dof.model.rig import Rig, RigError
from p3dof.model.rigschema import CALIBRATION_KEYS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["write_rig"]


def write_rig(source: str | Path, out: str | Path, result: CalibrationResult, note: str = "") -> Rig:
    """Write ``source`` with the calibration applied to ``out`` (which may be ``source``).

    The zero offsets go into ``[actuators.motorN] zero_offset_deg`` (old + the fitted crank error),
    each with a comment saying what it was; a geometry fit also writes the as-built legs into
    ``[calibration]`` (three values per key, legs 1, 2, 3). Everything else — comments included —
    is kept. The result is validated with :meth:`Rig.from_dict` before it is written.

    Returns:
        The rig as the new file describes it.

    Raises:
        RigError: The source cannot be read, the result would be invalid (an offset beyond
            +-180 deg), or ``out`` cannot be written.
    """
    import tomlkit

    src, dst = Path(source), Path(out)
    try:
        doc = tomlkit.parse(read_text_capped(src))
    except OSError as e:
        raise RigError(str(src), [f"cannot read the rig file: {e.strerror or e}"]) from None
    except Exception as e:  # tomlkit's parse errors
        raise RigError(str(src), [f"not a valid TOML file: {e}"]) from None
    if "actuators" not in doc:
        doc["actuators"] = tomlkit.table()
    act = doc["actuators"]
    old = Rig.from_dict(tomllib.loads(read_text_capped(src)), src)
    for n in range(3):
        deg = math.degrees(float(result.zero_offsets[n]))
        if not (math.isfinite(deg) and -180.0 <= deg <= 180.0):
            raise RigError(str(dst), [f"actuators.motor{n + 1}.zero_offset_deg: {deg!r} is not in [-180, 180] deg"])
        key = f"motor{n + 1}"
        if key not in act:
            act[key] = tomlkit.table()
        item = tomlkit.item(round(deg, 4))
        was = math.degrees(old.actuators[n].zero_offset)
        prev = act[key].get("zero_offset_deg")
        mine = f"p3dof calibrate: was {was:+.4f}, crank error {math.degrees(result.crank_errors[n]):+.4f} deg"
        theirs = ""
        if prev is not None and hasattr(prev, "trivia"):  # keep the builder's own comment on the line
            theirs = prev.trivia.comment.lstrip("#").split("p3dof calibrate:")[0].strip().rstrip(";").strip()
        item.comment(f"{theirs}; {mine}" if theirs else mine)
        act[key]["zero_offset_deg"] = item
    if result.fit == "geometry":
        if "calibration" not in doc:
            doc["calibration"] = tomlkit.table()
        cal = doc["calibration"]
        cal["note"] = note or f"p3dof calibrate --fit geometry: {result.rows} poses, {result.rank} directions fitted"
        for name, key in CALIBRATION_KEYS.items():
            vals = getattr(result.legs, name)
            arr = tomlkit.array()
            arr.extend(round(math.degrees(v), 4) if key.endswith("_deg") else round(v * 1e3, 4) for v in vals)
            cal[key] = arr
    text = tomlkit.dumps(doc)
    rig = Rig.from_dict(tomllib.loads(text), dst)
    try:
        dst.write_text(text)
    except OSError as e:
        raise RigError(str(dst), [f"cannot write the rig file: {e.strerror or e}"]) from None
    return rig
