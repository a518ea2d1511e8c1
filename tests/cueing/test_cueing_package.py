"""The cueing package's seams: create_cueing picks the profile's algorithm and returns a Cueing, the
algorithm is an enum whose values are the TOML text, and every public name imports from the package."""

import pytest

import p3dof.cueing
from p3dof.cueing import Algorithm, Cueing, MotionCueing, MpcCueing, Profile, create_cueing, load_profile
from p3dof.exceptions import InvalidInputError
from p3dof.model.kinematics import Platform
from p3dof.telemetry import TelemetrySample


def test_create_cueing_builds_the_profiles_algorithm():
    plat = Platform()
    classical: Cueing = create_cueing(load_profile(), plat, 0.01)
    mpc: Cueing = create_cueing(load_profile("mpc"), plat, 0.01)
    assert type(classical) is MotionCueing and type(mpc) is MpcCueing
    s = TelemetrySample(t=0.0, accel=(-3.0, 2.0, 0.5), angular_velocity=(0.1, 0.0, 0.0))
    for cue in (classical, mpc):
        cue.live = (0.5, 1.0, 1.0, 1.0)
        assert all(abs(v) < 1.0 for v in cue.update(s, 0.01).as_array())
        cue.reset()
    assert classical.timing() == {} and mpc.timing()["solves"] == 1.0


def test_algorithm_is_the_toml_text():
    assert Profile().algorithm is Algorithm.CLASSICAL and load_profile("mpc").algorithm is Algorithm.MPC
    assert load_profile({"algorithm": "mpc"}).algorithm == "mpc" and f"{Algorithm.MPC}" == "mpc"
    assert [a.value for a in Algorithm] == ["classical", "mpc"]
    with pytest.raises(InvalidInputError, match="must be one of classical, mpc"):
        load_profile({"algorithm": "MPC"})


def test_public_names_import_from_the_package():
    for name in p3dof.cueing.__all__:
        assert getattr(p3dof.cueing, name) is not None, name
