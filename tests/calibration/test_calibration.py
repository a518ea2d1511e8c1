"""Calibrating a built rig (issue 26, parts 4 and 6): the per-leg forward kinematics, the fit of
simulated measurements from rigs with known zero and geometry errors (several seeds, within the
reported standard errors), the common-mode case, D-optimal poses, bad measurement files, and the
corrected rig file (it loads and keeps its comments)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from p3dof import TABLE_I, Platform, Rig
from p3dof.calibration import (
    CalibrationError,
    Measurements,
    Model,
    calibrate,
    candidate_poses,
    free_parameters,
    random_build,
    read_measurements,
    select_poses,
    simulate,
    write_measurements,
    write_rig,
)
from p3dof.cli import main
from p3dof.model.legs import LegGeometry, LegPlatform
from p3dof.model.rig import RigError, template

RIG = """\
# my seat, as designed
[rig]
name = "calibration test seat"

[geometry]
R_mm = 281.33            # O to each motor axis
r_mm = 230.0
l1_mm = 90.0             # crank
l2_mm = 241.63           # rod
motor_limit_deg = 45.0

[actuators]
full_steps_per_rev = 200
microsteps = 8
zero_offset_deg = 0.0    # set by eye

[actuators.motor3]
zero_offset_deg = 0.5    # levelled once already
"""


@pytest.fixture
def rig_file(tmp_path: Path) -> Path:
    f = tmp_path / "rig.toml"
    f.write_text(RIG)
    return f


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig.from_dict(tomllib.loads(RIG))


@pytest.fixture(scope="module")
def poses12(rig: Rig) -> np.ndarray:
    return select_poses(rig, 12, heave=True, sigma_mm=0.2)


# ---------------------------------------------------------------------- per-leg kinematics
def test_per_leg_fk_of_the_design_is_the_platforms():
    rng = np.random.default_rng(0)
    th = rng.uniform(-0.75, 0.75, (60, 3))
    fk = LegPlatform(TABLE_I).forward_batch(th)
    assert fk.ok.all()
    P = Platform()
    for i in range(len(th)):
        f = P.forward(th[i])
        got = (fk.roll[i], fk.pitch[i], fk.heave[i], *fk.position[i], *fk.knee_angles[i])
        want = (f.pose.roll, f.pose.pitch, f.pose.heave, f.pose.x, f.pose.y, f.pose.z, *f.knee_angles)
        assert got == pytest.approx(want, abs=1e-10)


def test_per_leg_fk_closes_every_leg_of_a_built_rig(rig):
    _, built = random_build(rig, np.random.default_rng(3), length_mm=3.0, azimuth_deg=1.0)
    lp = LegPlatform(built)
    th = np.random.default_rng(4).uniform(-0.6, 0.6, (40, 3))
    fk = lp.forward_batch(th)
    assert fk.ok.all()
    a = built.as_array()
    R, r, l1, l2, phi, psi = a
    c = np.stack([r * np.cos(psi), r * np.sin(psi), np.zeros(3)], axis=1)
    for i in range(len(th)):
        C = fk.rotation[i] @ c.T + fk.position[i][:, None]  # ball joints from the plate pose
        for n in range(3):
            u = np.array([math.cos(phi[n]), math.sin(phi[n]), 0.0])
            B = (R[n] - l1[n] * math.cos(th[i, n])) * u + np.array([0, 0, l1[n] * math.sin(th[i, n])])
            assert np.linalg.norm(C[:, n] - B) == pytest.approx(l2[n], abs=1e-10)  # the rod's length
            assert np.cross([0, 0, 1], u) @ C[:, n] == pytest.approx(0.0, abs=1e-10)  # in the leg plane
    # a pose a rod cannot reach is flagged, not raised
    far = lp.forward_batch(np.array([[1.5, -1.5, 1.5]]))
    assert not far.ok[0] and math.isnan(far.roll[0])


# ---------------------------------------------------------------------------- the fits
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_crank_errors_recovered_to_a_tenth_of_a_degree(rig, poses12, seed):
    """The issue's bar: crank errors of +-1..2 deg from a dozen noisy level + heave readings
    (a 0.05 deg digital level, heave to 0.2 mm), to better than 0.1 deg, within 3.5 standard errors."""
    rng = np.random.default_rng(seed)
    e = np.radians(rng.choice([-1, 1], 3) * rng.uniform(1.0, 2.0, 3))
    built = LegGeometry.from_design(rig.geometry)
    m = simulate(poses12, e, built, rng, sigma_deg=0.05, sigma_mm=0.2)
    res = calibrate(rig, m, sigma_deg=0.05, sigma_mm=0.2)
    assert res.rank == 3 and not res.unidentified
    err = np.degrees(res.crank_errors - e)
    std = np.array([res.parameter(f"zero{n}").std for n in (1, 2, 3)])
    assert np.abs(err).max() < 0.1, err
    assert np.all(np.abs(err) < 3.5 * std), (err, std)
    assert res.rms_after["roll_deg"] < res.rms_before["roll_deg"]
    # the rig file's offsets plus the crank error
    assert res.zero_offsets == pytest.approx(np.radians([0, 0, 0.5]) + res.crank_errors)


def test_common_mode_without_heave_is_said_and_kept(rig, poses12):
    rng = np.random.default_rng(7)
    e = np.radians([1.5, -1.0, 2.0])
    m = simulate(poses12, e, LegGeometry.from_design(rig.geometry), rng, heave=False)
    res = calibrate(rig, m)
    assert res.rank == 2 and len(res.unidentified) == 1
    d = res.unidentified[0]
    assert "common to all three" in d.description and "level cannot see it" in d.description
    assert set(d.weights) == {"zero1", "zero2", "zero3"} and d.std > 1.0  # weakly seen at best
    # the differential part is found; the common part stays the rig file's (never invented)
    assert abs(math.degrees(res.crank_errors.mean())) < 0.01  # (the held direction is the weakest one)
    diff = np.degrees((res.crank_errors - res.crank_errors.mean()) - (e - e.mean()))
    assert np.abs(diff).max() < 0.1, diff
    # ... and with heave, it is fitted
    m2 = simulate(poses12, e, LegGeometry.from_design(rig.geometry), rng, sigma_mm=0.2)
    assert calibrate(rig, m2, sigma_mm=0.2).rank == 3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_geometry_errors_fitted_back_within_the_standard_errors(rig, seed):
    """A rig with crank errors and every leg's lengths and azimuths off; 30 D-optimal poses with heave
    (a dial gauge). What the fit says it identified agrees with the truth's identifiable part within
    the reported standard errors; what it holds, it names."""
    poses = _geometry_poses(rig)
    rng = np.random.default_rng(100 + seed)
    e, built = random_build(rig, rng, zero_deg=2.0, length_mm=0.5, azimuth_deg=0.2)
    m = simulate(poses, e, built, rng, sigma_mm=0.05)
    res = calibrate(rig, m, "geometry", sigma_mm=0.05)
    truth = np.concatenate(
        [np.degrees(e), built.as_array()[:4].ravel() * 1e3, np.degrees(built.as_array()[4:]).ravel()]
    )
    params = [res.parameter(n) for n in res.free_names]  # the 21 free ones (not the heave datum)
    start = np.array([p.start for p in params])
    fit = np.array([p.value for p in params])
    std = np.array([p.std for p in params])
    assert res.free == 21 and 12 <= res.rank < 21 and not res.parameter("heave_datum").fitted
    seen = res.basis @ (res.basis.T @ (truth - start))  # the part of the truth the data determine
    z = (fit - start - seen) / std
    assert np.abs(z).max() < 4.0, z.round(2)
    assert 0.3 < math.sqrt(np.mean(z**2)) < 2.0, z.round(2)
    assert 0.7 < res.sigma < 1.4  # the residuals match the noise: the model is complete
    names = {d.description for d in res.unidentified}
    assert any("rotation of the whole base about z" in t for t in names)  # a yaw no instrument sees


_GEOMETRY_POSES: dict[str, np.ndarray] = {}


def _geometry_poses(rig: Rig) -> np.ndarray:
    if "p" not in _GEOMETRY_POSES:
        _GEOMETRY_POSES["p"] = select_poses(rig, 30, fit="geometry", heave=True, sigma_mm=0.05)
    return _GEOMETRY_POSES["p"]


def test_roll_pitch_only_geometry_fit_names_what_angles_cannot_see(rig):
    poses = _geometry_poses(rig)
    rng = np.random.default_rng(11)
    e, built = random_build(rig, rng, zero_deg=1.0, length_mm=0.3, azimuth_deg=0.1)
    res = calibrate(rig, simulate(poses, e, built, rng, heave=False), "geometry")
    texts = " ".join(d.description for d in res.unidentified)
    assert "overall size" in texts and "rotation of the whole base" in texts and "plate's centre" in texts
    assert res.rms_after["roll_deg"] < 0.08


# ------------------------------------------------------------------------------- poses
def test_heave_from_the_floor_fits_its_zero_too(rig_file, rig, tmp_path, capsys):
    """Heights taped from the floor (an unknown zero): --heave-datum free fits the zero as well."""
    rng = np.random.default_rng(31)
    e = np.radians([1.4, -1.1, 1.8])
    poses = select_poses(rig, 12, heave=True, sigma_mm=0.05, heave_datum="free")
    m = simulate(poses, e, LegGeometry.from_design(rig.geometry), rng, sigma_mm=0.05)
    floor = Measurements(m.crank, m.roll, m.pitch, m.heave + 0.6123)  # the plate is 612.3 mm above the mark at h0
    res = calibrate(rig, floor, heave_datum="free", sigma_mm=0.05)
    d = res.parameter("heave_datum")
    assert d.fitted and abs(d.value - 612.3) < 4 * d.std + 1e-9
    assert res.rank == 4 and np.abs(np.degrees(res.crank_errors - e)).max() < 4 * max(
        res.parameter(f"zero{n}").std for n in (1, 2, 3)
    )
    f = tmp_path / "floor.csv"
    write_measurements(f, floor)
    assert main(["calibrate", str(f), "--rig", str(rig_file), "--heave-datum", "free", "--sigma-mm", "0.05"]) == 0
    assert "heave_datum" in capsys.readouterr().out
    # read as heights above h0 they cannot fit this rig
    assert main(["calibrate", str(f), "--rig", str(rig_file)]) == 1
    assert "do not describe this rig" in capsys.readouterr().err


def test_d_optimal_poses_beat_random_ones(rig):
    n = 8
    chosen = select_poses(rig, n, heave=True)
    assert chosen.shape == (n, 3) and np.abs(chosen[0]).max() < rig.actuators[2].crank_step  # home first (to a step)
    assert len({tuple(p) for p in np.round(chosen, 9)}) == n  # each pose once
    assert np.abs(chosen).max() <= rig.geometry.motor_limit
    assert np.array_equal(chosen, np.array([rig.actuators.quantise(c) for c in chosen]))  # whole steps
    legs = LegGeometry.from_design(rig.geometry)
    x0 = np.concatenate([np.zeros(3), legs.as_array().ravel(), [0.0]])

    def logdet(c: np.ndarray) -> float:
        J = Model(legs, c, True, math.radians(0.05), 0.5e-3).jacobian(x0, free_parameters("offsets"))
        return float(np.linalg.slogdet(J.T @ J)[1])

    cand = candidate_poses(rig)
    rng = np.random.default_rng(0)
    best = logdet(chosen)
    for _ in range(20):
        assert best > logdet(cand[rng.choice(len(cand), n, replace=False)])
    geo = select_poses(rig, 24, fit="geometry")
    assert np.abs(geo).max() > 0.6 * rig.geometry.motor_limit  # the geometry needs the far poses


# ------------------------------------------------------------------------ rig file, CLI
def test_cli_writes_a_rig_file_that_loads_keeps_comments_and_corrects_the_offsets(rig_file, rig, poses12, tmp_path):
    e = np.radians([1.2, -1.7, 0.9])
    rng = np.random.default_rng(21)
    meas = tmp_path / "meas.csv"
    write_measurements(meas, simulate(poses12, e, LegGeometry.from_design(rig.geometry), rng, sigma_mm=0.2))
    out = tmp_path / "new.toml"
    rc = main(["calibrate", str(meas), "--rig", str(rig_file), "--out", str(out), "--sigma-mm", "0.2"])
    assert rc == 0
    text = out.read_text()
    for comment in ("# my seat, as designed", "# crank", "# levelled once already", "# set by eye"):
        assert comment in text
    assert "p3dof calibrate: was +0.5000" in text
    new = Rig.load(out)
    got = np.array([a.zero_offset for a in new.actuators.motors])
    assert np.degrees(got - np.radians([0, 0, 0.5])) == pytest.approx(np.degrees(e), abs=0.1)
    assert rig_file.read_text() == RIG  # the source is untouched
    # the same physical poses, read with the corrected offsets, need no further correction
    m2 = read_measurements(meas, rig.geometry.motor_limit)
    shifted = Measurements(m2.crank + (got - np.radians([0, 0, 0.5])), m2.roll, m2.pitch, m2.heave)
    again = calibrate(new, shifted, sigma_mm=0.2)
    assert np.abs(np.degrees(again.crank_errors)).max() < 1e-3


def test_cli_geometry_fit_writes_the_legs_and_json(rig_file, rig, tmp_path, capsys):
    poses = _geometry_poses(rig)
    rng = np.random.default_rng(5)
    e, built = random_build(rig, rng, zero_deg=1.0, length_mm=0.5, azimuth_deg=0.2)
    meas = tmp_path / "meas.csv"
    write_measurements(meas, simulate(poses, e, built, rng, sigma_mm=0.05))
    out = tmp_path / "built.toml"
    args = ["calibrate", str(meas), "--rig", str(rig_file), "--fit", "geometry", "--sigma-mm", "0.05"]
    assert main([*args, "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["fit"] == "geometry" and rep["written"] == str(out) and len(rep["parameters"]) == 22
    assert rep["rms_after"]["heave_mm"] < rep["rms_before"]["heave_mm"]
    assert rep["unidentified"] and all(d["description"] for d in rep["unidentified"])
    new = Rig.load(out)
    assert new.legs is not None and new.geometry == rig.geometry  # the design stays; the legs are recorded
    assert new.legs.l2 == pytest.approx(tuple(np.array(built.l2)), abs=1.5e-3)
    assert "[calibration]" in out.read_text() and "# crank" in out.read_text()
    assert any(line.startswith("as built") for line in new.describe())
    # the next calibration starts from the recorded legs
    assert main(["calibrate", str(meas), "--rig", str(out), "--sigma-mm", "0.05"]) == 0
    assert "offsets" in capsys.readouterr().out


def test_cli_plan_prints_a_csv_to_fill_in(rig_file, capsys):
    assert main(["calibrate", "--plan", "6", "--heave", "--rig", str(rig_file)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if not ln.startswith("#")]
    assert lines[0] == "m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg,heave_mm" and len(lines) == 7
    assert lines[1] == "0.000,0.000,0.050,,,"  # home, on motor 3's steps (its zero offset is 0.5 deg)


BAD = [
    ("", "empty"),
    ("# only a comment\n", "empty"),
    ("m1_deg,m2_deg,m3_deg,roll_deg\n0,0,0,0\n", "missing column 'pitch_deg'"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg,yaw_deg\n0,0,0,0,0,0\n", "unknown column 'yaw_deg'"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n", "only a header"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,nan,0,0\n", "line 2, m3_deg: 'nan' is not a finite number"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,inf,0\n", "is not a finite number"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,,0\n", "line 2, roll_deg: '' is not a number"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,0\n", "4 values for 5 columns"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,60,0,0,0\n", "beyond the motor limit"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,95,0\n", "beyond +/-60"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg,m1_deg\n0,0,0,0,0,0\n", "appears twice"),
    ("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,0,0\n1,0,0,0,0\n", "2 pose(s): a calibration needs at least 3"),
]


@pytest.mark.parametrize(("text", "why"), BAD)
def test_bad_measurement_files_give_one_line_errors(rig_file, tmp_path, capsys, text, why):
    f = tmp_path / "m.csv"
    f.write_text(text)
    out = tmp_path / "new.toml"
    rc = main(["calibrate", str(f), "--rig", str(rig_file), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert why in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out.exists()


def test_bad_invocations(rig_file, tmp_path, capsys):
    f = tmp_path / "m.csv"
    f.write_text("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,0,0\n")
    assert main(["calibrate", str(tmp_path / "none.csv"), "--rig", str(rig_file)]) == 1
    assert "cannot read the measurements" in capsys.readouterr().err
    assert main(["calibrate", "--rig", str(rig_file)]) == 1
    assert "give the measurements CSV" in capsys.readouterr().err
    assert main(["calibrate", str(f), "--out", str(tmp_path / "x.toml")]) == 1  # no rig file to correct
    assert "--rig" in capsys.readouterr().err
    assert main(["calibrate", str(f), "--rig", str(rig_file), "--out", str(tmp_path / "no" / "dir" / "x.toml")]) != 0
    assert main(["calibrate", str(f), "--rig", str(rig_file), "--sigma-deg", "-1"]) == 64
    few = tmp_path / "few.csv"
    few.write_text("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n0,0,0,0,0\n20,0,0,0,0\n0,20,0,0,0\n")
    assert main(["calibrate", str(few), "--rig", str(rig_file), "--fit", "geometry", "--max-std", "1e6"]) == 1
    assert "too few poses: 3 rows give 6 readings" in capsys.readouterr().err
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00garbage")
    assert main(["calibrate", str(tmp_path / "bin.csv"), "--rig", str(rig_file)]) == 1


def test_unreachable_rows_for_the_rig_are_refused(tmp_path):
    """Crank angles inside the limit at which the rig file's rig cannot assemble."""
    tight = tomllib.loads(template())
    tight["geometry"].update(R_mm=281.33, r_mm=230.0, l1_mm=120.0, l2_mm=120.0, motor_limit_deg=90.0)
    rig = Rig.from_dict(tight)
    crank = np.radians([[0, 0, 0], [80, -80, 80], [10, 0, 0], [0, 10, 0]])
    m = Measurements(crank, np.zeros(4), np.zeros(4))
    with pytest.raises(CalibrationError, match="row 2: the rig as the rig file describes it cannot assemble"):
        calibrate(rig, m)


def test_rig_file_calibration_table_is_validated():
    base = template()
    with pytest.raises(RigError, match=r"calibration.l1_mm: must be three numbers"):
        Rig.from_dict(tomllib.loads(base + "\n[calibration]\nl1_mm = [90, 90]\n"))
    with pytest.raises(RigError, match=r"calibration.bogus: unknown key"):
        Rig.from_dict(tomllib.loads(base + "\n[calibration]\nbogus = 1\n"))
    r = Rig.from_dict(tomllib.loads(base + '\n[calibration]\nnote = "x"\nl2_mm = [241, 242, 243]\n'))
    assert r.legs is not None and r.legs.l2 == pytest.approx((0.241, 0.242, 0.243)) and r.legs.r == (0.23,) * 3


def test_write_rig_refuses_an_unwritable_target(rig_file, rig, poses12, tmp_path):
    m = simulate(poses12, np.radians([1, 1, 1]), LegGeometry.from_design(rig.geometry))
    res = calibrate(Rig.load(rig_file), m)
    target = tmp_path / "ro"
    target.mkdir()
    with pytest.raises(RigError, match="cannot write"):
        write_rig(rig_file, target, res)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.text(alphabet="m123_degrolpitchav,.-+eEinfNa0123456789 \n#", max_size=200))
def test_fuzzed_measurement_files_never_crash(tmp_path, body):
    f = tmp_path / "fuzz.csv"
    f.write_text("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg\n" + body)
    try:
        m = read_measurements(f, math.radians(45))
    except CalibrationError as e:
        assert "\n" not in str(e)
    else:
        assert np.isfinite(m.crank).all() and np.abs(m.crank).max(initial=0) <= math.radians(45) + 1e-9


@settings(max_examples=10, deadline=None)
@given(
    data=st.lists(
        st.tuples(
            st.floats(-44, 44),
            st.floats(-44, 44),
            st.floats(-44, 44),
            st.floats(-59, 59),
            st.floats(-59, 59),
            st.floats(-900, 900),
        ),
        min_size=3,
        max_size=8,
    ),
    heave=st.booleans(),
)
def test_fits_of_garbage_end_in_a_result_or_one_line(data, heave):
    """Readings that no rig could produce: a result (with a large residual ratio) or a CalibrationError."""
    _fit_garbage(np.array(data), heave, "offsets")


def test_a_geometry_fit_of_garbage_ends_in_one_line():
    # once a GeometryError (a negative crank length) escaped from the search
    a = np.array([[0, 0, 0, 0, 0, 0]] * 7 + [[0, 39.1, 0, -27.95, 0, 0]], float)
    _fit_garbage(a, False, "geometry")


def _fit_garbage(a: np.ndarray, heave: bool, fit: str) -> None:
    m = Measurements(np.radians(a[:, :3]), np.radians(a[:, 3]), np.radians(a[:, 4]), a[:, 5] * 1e-3 if heave else None)
    try:
        res = calibrate(Rig(), m, fit)
    except CalibrationError as e:
        assert "\n" not in str(e)
    else:
        assert np.isfinite(res.crank_errors).all() and np.isfinite(res.sigma)


def test_accuracy_study_runs_and_improves_the_rig(rig):
    from p3dof.calibration.study import accuracy

    a = accuracy(rig, 6, seeds=2, sigma_mm=0.05)
    assert a.common_seen == 1.0 and a.rank == 3
    assert a.rms < 0.2 and a.tilt_after < a.tilt_before and a.heave_after < a.heave_before
    b = accuracy(rig, 6, seeds=2, heave=False)
    assert b.common_seen == 0.0 and b.rms_differential < 0.2 and b.heave_after == pytest.approx(b.heave_before, rel=0.2)


def test_repeated_poses_are_not_more_poses_and_noise_free_readings_keep_the_stated_uncertainty(rig, poses12):
    """The same pose measured a dozen times is one pose (refused, with the count of distinct ones);
    readings better than the stated instrument (noise-free here) leave the standard errors at what
    that instrument allows, not at zero."""
    built = LegGeometry.from_design(rig.geometry)
    e = np.radians([1.0, -1.5, 0.5])
    rng = np.random.default_rng(0)
    one = simulate(np.repeat(poses12[:2], 6, axis=0), e, built, rng, sigma_deg=0.05, sigma_mm=0.2)
    with pytest.raises(CalibrationError, match="only 2 distinct crank pose"):
        calibrate(rig, one, sigma_deg=0.05, sigma_mm=0.2)
    exact = simulate(poses12, e, built, rng, sigma_deg=0.0, sigma_mm=0.0)
    res = calibrate(rig, exact, sigma_deg=0.05, sigma_mm=0.2)
    std = np.array([res.parameter(f"zero{n}").std for n in (1, 2, 3)])
    assert res.sigma < 0.01 and np.all(std > 1e-3), (res.sigma, std)  # deg: a 0.05 deg level's worth
    assert np.abs(np.degrees(res.crank_errors - e)).max() < 1e-6


def test_a_free_heave_datum_without_heights_is_refused(rig, poses12):
    """--heave-datum free asks for the zero of the heave readings: without readings it is an error
    that says so, not silently the design datum."""
    built = LegGeometry.from_design(rig.geometry)
    m = simulate(poses12, np.radians([1.0, -1.0, 0.5]), built, np.random.default_rng(1), sigma_deg=0.05)
    m = Measurements(m.crank, m.roll, m.pitch, None)
    with pytest.raises(CalibrationError, match="no heave_mm column"):
        calibrate(rig, m, heave_datum="free")
    assert calibrate(rig, m).rank >= 2  # the design datum: fits as before
