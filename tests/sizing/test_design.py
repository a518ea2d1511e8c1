"""Rig design (p3dof.sizing.design): the Pareto front on constructed data, the known optimum of a
constructed objective, the virtual-work torques against the dynamics, and `p3dof design`."""

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import p3dof
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.rig import Rig
from p3dof.sizing.design import Bounds, evaluate_candidate, holding_torques, optimise, rig_text, sweep
from p3dof.sizing.pareto import pareto_front


def test_pareto_front_on_constructed_points():
    pts = np.array([[1, 1], [2, 0], [0, 2], [0.5, 0.5], [1, 1], [2, 2.5], [np.nan, 9]])
    front = pareto_front(pts, [+1, +1])
    assert front.tolist() == [False, False, False, False, False, True, False]  # (2, 2.5) beats all
    front = pareto_front(pts[:5], [+1, +1])
    assert front.tolist() == [True, True, True, False, True]  # ties stay (neither dominates)
    assert pareto_front(pts[:5], [-1, -1]).tolist() == [False, True, True, True, False]  # minimised
    rng = np.random.default_rng(3)
    v = rng.normal(size=(300, 3))
    f = pareto_front(v, [1, -1, 1])
    w = v * [1, -1, 1]
    for i in np.flatnonzero(f):  # brute force: no point dominates a front point
        assert not (((w >= w[i]).all(axis=1)) & ((w > w[i]).any(axis=1))).any()
    for i in np.flatnonzero(~f):  # and every other point is dominated
        assert (((w >= w[i]).all(axis=1)) & ((w > w[i]).any(axis=1))).any()


def test_optimise_finds_the_known_optimum_of_a_constructed_objective():
    b = Bounds(R=(0.25, 0.35), r=(0.2, 0.26), l1=(0.07, 0.12), l2=(0.22, 0.3), motor_limit=(math.radians(45),) * 2)

    def objective(g):
        return -((g.R - 0.31) ** 2 + (g.r - 0.215) ** 2 + 4 * (g.l1 - 0.1) ** 2 + (g.l2 - 0.27) ** 2)

    g, v = optimise(b, objective, n=128, seed=2, refine=400)
    assert (g.R, g.r, g.l1, g.l2) == pytest.approx((0.31, 0.215, 0.1, 0.27), abs=1e-3)
    assert g.motor_limit == pytest.approx(math.radians(45)) and v > -1e-6


def test_virtual_work_torques_match_the_dynamics_payload_share():
    """holding_torques (closed form, payload only) = dynamics(95 kg) - dynamics(0 kg) (the links)."""
    from p3dof.sizing.dynamics import PlatformDynamics

    full, empty = PlatformDynamics(payload_kg=95.0, com_height_m=0.3), PlatformDynamics(payload_kg=0.0)
    p = Platform()
    poses = np.array([[0.0, 0.0, 0.0], [0.01, 0.05, -0.04], [-0.02, -0.08, 0.06]])
    vw = holding_torques(p, poses, 95.0, 0.3)
    for pose, tau in zip(poses, vw):
        th = p.inverse_batch(*pose[:, None]).motor_angles[0]
        np.testing.assert_allclose(tau, full.holding_torques(th) - empty.holding_torques(th), rtol=1e-5)


def test_candidate_objectives_and_a_sweep():
    ev = evaluate_candidate(TABLE_I)
    assert ev["feasible"] == 1.0 and 120 < ev["heave_mm"] < 135 and 15 < ev["roll_deg"] < 20
    assert ev["torque_Nm"] > 30 and 1 < ev["dexterity"] < 20 and ev["parasitic_mm"] < 5
    longer = evaluate_candidate(PlatformGeometry(l1=0.11, l2=TABLE_I.l2, R=TABLE_I.R, r=TABLE_I.r))
    assert longer["heave_mm"] > ev["heave_mm"] and longer["torque_Nm"] > ev["torque_Nm"]  # reach costs torque
    res = sweep(Bounds.around(TABLE_I, 0.15), n=64, seed=1, objectives=("heave_mm", "torque_Nm"))
    assert res.pareto.sum() >= 2 and res.feasible.sum() > 30
    f = np.flatnonzero(res.pareto)
    h, t = res.values["heave_mm"][f], res.values["torque_Nm"][f]
    order = np.argsort(h)
    assert (np.diff(t[order]) >= -1e-9).all()  # on a 2-objective front more reach means more torque
    assert res.ranked and set(res.ranked) == set(f.tolist())
    with pytest.raises(p3dof.InvalidInputError, match="choose from"):
        sweep(Bounds.around(TABLE_I), n=8, objectives=("beauty",))
    with pytest.raises(p3dof.InvalidInputError, match="bounds"):
        Bounds(R=(0.3, 0.2), r=(0.2, 0.2), l1=(0.1, 0.1), l2=(0.2, 0.2), motor_limit=(0.7, 0.7))


def test_rig_text_loads_as_a_rig(tmp_path):
    g = PlatformGeometry(R=0.3, r=0.21, l1=0.1, l2=0.26, motor_limit=math.radians(40))
    path = tmp_path / "c.toml"
    path.write_text(rig_text(g, "cand", "a comment"))
    rig = Rig.load(path)
    assert rig.name == "cand" and pytest.approx(0.3) == rig.geometry.R and rig.geometry.l2 == pytest.approx(0.26)
    assert math.degrees(rig.geometry.motor_limit) == pytest.approx(40)


def test_p3dof_design_writes_a_pareto_plot_and_rig_files(tmp_path):
    out = tmp_path / "design"
    cmd = [sys.executable, "-m", "p3dof", "design", "--candidates", "64", "--objectives", "heave_mm,roll_deg,torque_Nm"]
    r = subprocess.run([*cmd, "--best", "3", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Pareto front" in r.stdout and "this " in r.stdout
    assert (out / "pareto.png").stat().st_size > 20_000
    with open(out / "candidates.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 64 and sum(int(x["pareto"]) for x in rows) >= 1
    files = sorted(out.glob("candidate-*.toml"))
    assert len(files) == 3
    for f in files:
        rig = Rig.load(f)  # each loads, and is the candidate it says it is
        assert 0.8 * TABLE_I.R <= rig.geometry.R <= 1.2 * TABLE_I.R
        run = subprocess.run(
            [sys.executable, "-m", "p3dof", "fk", "--motors", "0", "0", "0", "--rig", str(f), "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 0, run.stderr
    j = subprocess.run(
        [*cmd, "--best", "1", "--out", str(tmp_path / "j"), "--json", "--R-mm", "250", "300"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    d = json.loads(j.stdout)
    assert d["candidates"] == 64 and 250 <= d["best"][0]["R_mm"] <= 300
    for bad, match in (
        (["--objectives", "beauty"], "choose from"),
        (["--R-mm", "-5", "300"], "bounds must be finite"),
        (["--R-mm", "300", "200"], "the low bound 300 is above the high bound 200"),
        (["--limit-deg", "10", "120"], "(0, 90] deg"),
        (["--candidates", "1"], "not in 2..1000000"),
        (["--best", "-1"], "not in 0..1000"),
        (["--task-tilt-deg", "99"], "must be in"),
    ):
        b = subprocess.run([*cmd, "--out", str(tmp_path / "b"), *bad], capture_output=True, text=True, timeout=120)
        assert b.returncode != 0 and match in b.stderr and "Traceback" not in b.stderr, (bad, b.stderr)
    b = subprocess.run([*cmd, "--out", "/proc/nope"], capture_output=True, text=True, timeout=60)
    assert b.returncode != 0 and "cannot create" in b.stderr
