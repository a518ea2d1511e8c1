import pytest
from hypothesis import HealthCheck, settings

import p3dof

settings.register_profile("default", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("default")


@pytest.fixture(scope="session")
def platform() -> p3dof.Platform:
    return p3dof.Platform()
