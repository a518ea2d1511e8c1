import json
import math
import subprocess
import sys

import numpy as np
import pytest

import p3dof
from p3dof.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_ik_json_keys_and_values(capsys):
    rc, out, _ = run(capsys, "ik", "--heave", "20", "--roll", "5", "--pitch", "-4", "--json")
    assert rc == 0
    d = json.loads(out)
    assert set(d) >= {"motor_angles_deg", "knee_angles_deg", "pose"}
    assert set(d["pose"]) == {"x_mm", "y_mm", "z_mm", "heave_mm", "roll_deg", "pitch_deg", "yaw_deg"}
    sol = p3dof.Platform().inverse(p3dof.Target(0.020, math.radians(5), math.radians(-4)))
    np.testing.assert_allclose(d["motor_angles_deg"], np.degrees(sol.motor_angles), atol=1e-9)
    assert d["pose"]["heave_mm"] == pytest.approx(20.0)
    assert d["pose"]["z_mm"] == pytest.approx(sol.pose.z * 1e3)
    assert d["pose"]["yaw_deg"] == pytest.approx(math.degrees(sol.pose.yaw))


def test_fk_json_round_trip(capsys):
    rc, out, _ = run(capsys, "fk", "--motors", "10", "-5", "15", "--json")
    assert rc == 0
    d = json.loads(out)
    np.testing.assert_allclose(d["motor_angles_deg"], [10, -5, 15], atol=1e-12)
    rc, out, _ = run(
        capsys,
        "ik",
        "--heave",
        str(d["pose"]["heave_mm"]),
        "--roll",
        str(d["pose"]["roll_deg"]),
        "--pitch",
        str(d["pose"]["pitch_deg"]),
        "--json",
    )
    np.testing.assert_allclose(json.loads(out)["motor_angles_deg"], [10, -5, 15], atol=1e-6)


def test_human_table_is_labelled(capsys):
    rc, out, _ = run(capsys, "ik", "--heave", "10")
    assert rc == 0
    assert "[deg]" in out and "mm" in out and "heave +10.0000 mm" in out


def test_unreachable_exit_2_one_line(capsys):
    rc, out, err = run(capsys, "ik", "--heave", "-80")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "leg 1" in err and "motor limit" in err


def test_saturate_flag(capsys):
    rc, out, _ = run(capsys, "ik", "--heave", "-80", "--saturate", "--json")
    d = json.loads(out)
    assert rc == 0 and d["saturated"] is True
    assert max(abs(a) for a in d["motor_angles_deg"]) == pytest.approx(45, abs=1e-6)


def test_bad_geometry_is_an_error(capsys):
    rc, _, err = run(capsys, "ik", "--l2", "-3")  # out of the flag's range: a usage error
    assert rc == 64 and "--l2" in err
    rc, _, err = run(capsys, "ik", "--l2", "30")  # valid number, but the rod cannot assemble at home
    assert rc == 1 and "l2" in err and "too short" in err


def test_fk_beyond_limit(capsys):
    rc, _, err = run(capsys, "fk", "--motors", "0", "0", "60")
    assert rc == 2 and "leg 3" in err


def test_help_explains_units_and_conventions():
    r = subprocess.run([sys.executable, "-m", "p3dof", "--help"], capture_output=True, text=True, check=True)
    for word in ("mm", "deg", "lowers the right side", "lowers the nose", "parasitic", "x forward"):
        assert word in r.stdout


def test_console_script_installed():
    import shutil

    exe = shutil.which("p3dof", path=str(__import__("pathlib").Path(sys.executable).parent))
    assert exe, "the p3dof console script is not installed next to this interpreter"
    r = subprocess.run([exe, "ik", "--json"], capture_output=True, text=True, check=True)
    assert json.loads(r.stdout)["motor_angles_deg"] == [0.0, 0.0, 0.0]


def test_ik_json_always_names_the_solver(capsys):
    for extra, name in (((), "closed-form"), (("--solver", "newton"), "newton")):
        rc, out, _ = run(capsys, "ik", "--heave", "10", "--json", *extra)
        assert rc == 0 and json.loads(out)["solver"] == name


def test_fk_json_is_rounded(capsys):
    from p3dof.cli.kinematics import FK_DECIMALS

    rc, out, _ = run(capsys, "fk", "--motors", "10", "-5", "15", "--json")
    assert rc == 0
    d = json.loads(out)
    values = [*d["knee_angles_deg"], *d["pose"].values(), *(x for p in d["ball_points_mm"] for x in p)]
    assert all(round(v, FK_DECIMALS) == v for v in values)
    assert all(len(repr(v).split(".")[-1]) <= FK_DECIMALS for v in values if "e" not in repr(v))
    assert "-0.0" not in out
