import json
import math

import numpy as np
import pytest

import p3dof
from p3dof.cli import main
from p3dof.model import workspace


def test_extents_are_on_the_edge():
    p = p3dof.Platform()
    e = workspace.extents(p)
    assert 0.05 < e.heave_up < 0.09 and -0.09 < e.heave_down < -0.04
    assert math.radians(12) < e.roll < math.radians(25)
    assert e.pitch_nose_up < 0 < e.pitch_nose_down
    # at the edge one motor is at its limit, a little beyond is unreachable
    for t in (p3dof.Target(heave=e.heave_up), p3dof.Target(roll=e.roll), p3dof.Target(pitch=e.pitch_nose_up)):
        assert np.max(np.abs(p.inverse(t).motor_angles)) > math.radians(44.99)
        try:
            p.inverse(t.scaled(1.001))
            raise AssertionError("beyond the edge must be unreachable")
        except p3dof.UnreachableError:
            pass


def test_tilt_grid_consistent_with_scalar_ik():
    p = p3dof.Platform()
    roll, pitch, reach, use = workspace.tilt_grid(p, 0.01, n=21)
    for i in range(0, 21, 5):
        for j in range(0, 21, 5):
            try:
                sol = p.inverse(p3dof.Target(0.01, roll[j], pitch[i]))
                assert reach[i, j] and abs(np.max(np.abs(sol.motor_angles)) - use[i, j]) < 1e-12
            except p3dof.UnreachableError:
                assert not reach[i, j] and np.isnan(use[i, j])


def test_cli_workspace(tmp_path, capsys):
    assert main(["workspace", "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["heave_up_mm"] > 50 and (tmp_path / "workspace.png").stat().st_size > 10000


def test_jacobian_grid_matches_scalar_and_flags_the_edge():
    p = p3dof.Platform()
    roll, pitch, J, cond = workspace.jacobian_grid(p, 0.0, n=11)
    i, j = 5, 7
    np.testing.assert_allclose(J[i, j], p.motor_jacobian(p3dof.Target(0.0, roll[j], pitch[i])), atol=1e-6)
    assert np.isnan(cond[0, 0]) and np.isfinite(cond[5, 5]) and cond[5, 5] >= 1.0


def test_motor_rates_at_home():
    r = workspace.motor_rates_at()
    # heave moves all three motors alike; roll leaves motor 1 (front) still at home
    p = p3dof.Platform()
    J = p.motor_jacobian(p3dof.Target())
    np.testing.assert_allclose(J[:, 0], J[0, 0], rtol=1e-6)
    assert abs(J[0, 1]) < 1e-6 and J[1, 1] > 0 > J[2, 1]
    assert r.heave_100mm_s == pytest.approx(math.degrees(0.1 * J[0, 0]), rel=1e-9)
