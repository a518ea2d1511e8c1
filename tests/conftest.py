from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

import p3dof

settings.register_profile("default", deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("default")


@pytest.fixture(scope="session")
def platform() -> p3dof.Platform:
    return p3dof.Platform()


# What `make test-fast` leaves out: a test is "e2e" when its module starts processes, browsers,
# firmware, devices or live loops on the wall clock, builds the CAD or runs whole sessions (seen in
# the module's source), or the test itself is long; everything else is a unit test of the library.
# The marker is set here, from what the code does, so a new test is sorted without anyone
# remembering to mark it.
_E2E_SIGNS = (
    "subprocess",
    "run_realtime",
    "Emulator",
    "FakeUdp",
    "selenium",
    "simavr",
    "from p3dof.cli import main",
    "tests.games",
    "ViewServer",
    "LocalCluster",
    "cadquery",
    "nbclient",
    "run_bench",
    "search_fix",
    "tune(",
)
_E2E_TESTS = ("test_pareto_front_of_many", "test_vectorised_design", "test_mpc_beats", "test_every_backend_recovers")
_module_is_e2e: dict[str, bool] = {}


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = str(getattr(item, "path", item.fspath))
        if path not in _module_is_e2e:
            try:
                src = Path(path).read_text(encoding="utf-8")
            except OSError:
                src = ""
            _module_is_e2e[path] = any(s in src for s in _E2E_SIGNS)
        if _module_is_e2e[path] or item.name.startswith(_E2E_TESTS):
            item.add_marker(pytest.mark.e2e)
