"""Shared fixtures. Tables are designed once per session (0.3 s each)."""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# CI runs the property tests with a fixed seed: a failure there is reproducible, not a coin toss
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

#: test modules that run alone (marked ``serial``; ``make test`` runs them first, one at a time,
#: then the rest on two workers): the real autopilots and what measures latency. The fault
#: probes, CAN and lockstep tests run in parallel: they judge outcomes on the vehicle's clock
#: or with bounds measured under a loaded machine. So did HIL, until its two real-time helix
#: flights (a 100 Hz loop flying the motors over CAN) diverged in 2 of 3 clean-clone CI runs
#: beside the other worker's tests while passing alone (December 2026): those run alone too
SERIAL = ("tests/autopilots/", "tests/tools/test_identify_real_stacks.py", "tests/tools/test_bench_latency.py",
          "tests/sim/vehicle/test_wire_latency.py", "tests/tools/test_hil.py::test_helix_")
ROOT = Path(__file__).resolve().parents[1]

# the commands the tests start share one design cache (tools.design_cache), never the user's:
# each distinct design is made once per checkout (about 4 s of every gsq fly's start otherwise)
os.environ.setdefault("GSQ_CACHE_DIR", str(ROOT / ".pytest_cache" / "gsq-tables"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(ROOT).as_posix()
        if (rel + "::" + item.name).startswith(SERIAL):
            item.add_marker(pytest.mark.serial)


#: the shared, read-only flight logs (never copied into the repository)
SHARED_LOGS = Path(__file__).resolve().parents[2] / "shared" / "logs"


@pytest.fixture(scope="session")
def shared_logs() -> Path:
    if not SHARED_LOGS.is_dir():
        pytest.skip(f"shared logs not found at {SHARED_LOGS}")
    return SHARED_LOGS


@pytest.fixture(scope="session")
def table_pi4():
    """The default design at psi_tol = pi/4 (the region-of-attraction tests' table)."""
    import math

    from gs_core.config import Config
    from gs_core.design import build_table

    return build_table(Config(), math.pi / 4)[0]


@pytest.fixture(scope="session")
def switched_output_pi4(table_pi4):
    """The switched output-feedback certificate of ``table_pi4``'s sector 1 on 3 yaw samples
    (verified on 7): one SDP of tens of seconds, shared by the tests that need it."""
    from gs_core import roa

    return roa.switched_roa(table_pi4, 0, n_grid=3, feedback="output")


@pytest.fixture(scope="session")
def table_pi():
    from gs_core.config import Config
    from gs_core.design import build_table

    return build_table(Config())[0]


@pytest.fixture(scope="session")
def table_p():
    from gs_core.config import Config
    from gs_core.design import build_table

    return build_table(Config().replace(design={"control": "p"}))[0]
