import math

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

import p3dof

settings.register_profile("default", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("default")


@pytest.fixture(scope="session")
def platform() -> p3dof.Platform:
    return p3dof.Platform()


def targets(max_heave=0.07, max_angle_deg=20.0):
    """Hypothesis strategy for (possibly unreachable) targets near the workspace."""
    a = math.radians(max_angle_deg)
    return st.builds(
        p3dof.Target,
        heave=st.floats(-max_heave, max_heave),
        roll=st.floats(-a, a),
        pitch=st.floats(-a, a),
    )
