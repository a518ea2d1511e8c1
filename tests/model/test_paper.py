"""The paper's literal transforms (eq. 1-13) against the closed form."""

import math

import numpy as np
import pytest
from hypothesis import assume, given

import p3dof
from p3dof.model import paper
from tests.strategies import targets


def test_leg_frames_match_azimuths():
    g = p3dof.PlatformGeometry()
    A = np.array([paper.T_A1_O(g)[:3, 3], paper.T_A2_O(g)[:3, 3], paper.T_A3_O(g)[:3, 3]])
    np.testing.assert_allclose(A, g.motor_points(), atol=1e-15)


def test_home_crank_points_at_centre():
    g = p3dof.PlatformGeometry()
    for n in (1, 2, 3):
        B = paper.knee_point(g, n, 0.0)
        assert np.linalg.norm(B) == pytest.approx(g.R - g.l1, abs=1e-14)
        assert B[2] == pytest.approx(0.0, abs=1e-15)
        # positive motor angle raises B_n
        assert paper.knee_point(g, n, 0.1)[2] > 0


@given(targets())
def test_paper_equations_match_closed_form(target):
    platform = p3dof.Platform()
    try:
        sol = platform.inverse(target)
    except p3dof.UnreachableError:
        assume(False)
        return
    g = platform.geometry
    C = paper.ball_points(g, sol.motor_angles, sol.knee_angles)
    np.testing.assert_allclose(C, sol.ball_points, atol=1e-12)
    np.testing.assert_allclose(paper.constraint_residuals(g, sol.motor_angles, sol.knee_angles), 0, atol=1e-12)
    _, C2 = platform.leg_points(sol.motor_angles, sol.knee_angles)
    np.testing.assert_allclose(C2, C, atol=1e-12)


def test_eq9_typo_differs_from_corrected_form():
    g = p3dof.PlatformGeometry()
    t31, t32 = math.radians(10), math.radians(95)
    corrected = paper.T_C3_B3(g, t32)
    printed = paper.T_C3_B3(g, t32, t31=t31, literal_typo=True)
    assert not np.allclose(corrected, printed)
    # the printed form makes the rod as long as the crank: |translation| = l1
    assert np.linalg.norm(printed[:3, 3]) == pytest.approx(g.l1)
    assert np.linalg.norm(corrected[:3, 3]) == pytest.approx(g.l2)


def test_bad_leg_index():
    with pytest.raises(ValueError, match="leg"):
        paper.leg_transform(p3dof.PlatformGeometry(), 4, 0, 0)
