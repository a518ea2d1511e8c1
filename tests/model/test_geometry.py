import math

import numpy as np
import pytest

import p3dof
from p3dof import GeometryError, PlatformGeometry


def test_defaults_are_table_i():
    g = PlatformGeometry()
    assert (g.R, g.r, g.l1, g.l2) == (0.28133, 0.230, 0.090, 0.24163)
    assert g.motor_limit == pytest.approx(math.radians(45))
    assert g.azimuths == pytest.approx((0.0, 2 * math.pi / 3, 4 * math.pi / 3))
    assert g == p3dof.TABLE_I


def test_home_height_closes_the_legs():
    g = PlatformGeometry()
    # B_n at radius R - l1, height 0; C_n at radius r, height h: |BC| = l2.
    assert math.hypot(g.R - g.l1 - g.r, g.home_height) == pytest.approx(g.l2, abs=1e-15)
    assert g.home_height == pytest.approx(0.2385156, abs=1e-6)


@pytest.mark.parametrize("name", ["R", "r", "l1", "l2"])
@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf"), "abc"])
def test_bad_lengths_name_the_parameter(name, bad):
    with pytest.raises(GeometryError) as ei:
        PlatformGeometry(**{name: bad})
    assert ei.value.parameter == name
    assert name in str(ei.value)


def test_rod_too_short_to_assemble():
    with pytest.raises(GeometryError, match="assemble at home") as ei:
        PlatformGeometry(l2=0.03)
    assert ei.value.parameter == "l2"


@pytest.mark.parametrize("lim", [0.0, -0.1, 2.0, float("nan")])
def test_bad_motor_limit(lim):
    with pytest.raises(GeometryError) as ei:
        PlatformGeometry(motor_limit=lim)
    assert ei.value.parameter == "motor_limit"


def test_asymmetric_layout_rejected():
    with pytest.raises(GeometryError, match="symmetric"):
        PlatformGeometry(azimuths=(0.0, 2.0, 4.0))


def test_points_shapes_and_radii():
    g = PlatformGeometry()
    A, c = g.motor_points(), g.plate_points()
    assert A.shape == c.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(A, axis=1), g.R)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), g.r)
    # C_n triangle side is sqrt(3) r (eq. 13)
    assert np.linalg.norm(c[0] - c[1]) == pytest.approx(g.side)


def test_with_revalidates():
    g = PlatformGeometry().with_(l1=0.1)
    assert g.l1 == 0.1
    with pytest.raises(GeometryError):
        g.with_(l1=-1)


def test_geometry_error_is_a_value_error_and_p3dof_error():
    with pytest.raises(ValueError):
        PlatformGeometry(R=-1)
    with pytest.raises(p3dof.P3dofError):
        PlatformGeometry(R=-1)
