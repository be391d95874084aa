"""Shared fixtures. Tables are designed once per session (0.3 s each)."""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

# no wall-clock deadline per example (Hypothesis' default is 200 ms): machines here are shared,
# and make test runs the offline tests at nice 19, where an example may wait for a core
# (nor its "too slow" health check, a wall-clock judgement of the data generation)
_UNTIMED = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("gsq", **_UNTIMED)
# CI runs the property tests with a fixed seed: a failure there is reproducible, not a coin toss
settings.register_profile("ci", derandomize=True, **_UNTIMED)
settings.load_profile("ci" if os.environ.get("CI") else "gsq")

#: test modules that run alone (marked ``serial``; ``make test`` runs them first, one at a time,
#: then the rest on two workers): the real autopilots and what measures latency. The fault
#: probes, CAN and lockstep tests run in parallel: they judge outcomes on the vehicle's clock
#: or with bounds measured under a loaded machine. So did HIL, until its two real-time helix
#: flights (a 100 Hz loop flying the motors over CAN) diverged in 2 of 3 clean-clone CI runs
#: beside the other worker's tests while passing alone (December 2026): those run alone too, and
#: so does the one e2e flight of a real-time vehicle with the fixed-rate loop (noise, loss and
#: latency): among the parallel integration tests alone its loop fell to 0.9x real time and the
#: vehicle landed hard (1 of 4 clean-clone CI runs; alone 2 of 2 pass)
SERIAL = ("tests/autopilots/", "tests/tools/test_identify_real_stacks.py", "tests/tools/test_bench_latency.py",
          "tests/sim/vehicle/test_wire_latency.py", "tests/tools/test_hil.py::test_helix_",
          "tests/mavbridge/test_bridge_e2e.py::test_noise_loss_and_latency_stay_within_bounds")
ROOT = Path(__file__).resolve().parents[1]

# the commands the tests start share one design cache (tools.design_cache), never the user's:
# each distinct design is made once per checkout (about 4 s of every gsq fly's start otherwise)
os.environ.setdefault("GSQ_CACHE_DIR", str(ROOT / ".pytest_cache" / "gsq-tables"))


#: where the ``offline`` tests live: the pure core and the offline simulation (no processes,
#: no sockets, no clocks: gs_core never touches the network, sim/closed_loop steps its own time),
#: unless marked ``integration``. ``make test`` runs them at the lowest CPU priority beside the
#: serial tests, on the core those leave idle
OFFLINE = ("tests/gs_core/", "tests/gs_cstep/", "tests/sim/")
NOT_OFFLINE = ("tests/sim/vehicle/",)   # the vehicle's servers and links


def pytest_collection_modifyitems(config, items):
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(ROOT).as_posix()
        if (rel + "::" + item.name).startswith(SERIAL):
            item.add_marker(pytest.mark.serial)
        elif (rel.startswith(OFFLINE) and not rel.startswith(NOT_OFFLINE)
              and item.get_closest_marker("integration") is None):
            item.add_marker(pytest.mark.offline)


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
