"""Integration: ``gsq identify`` on the real ArduCopter SITL of ../shared/autopilots.

Started by hand as its README says, in a scratch directory (pytest's tmp_path, outside the
repository), instance 5 (TCP 5810; other engineers use 0-4), ``--speedup 5`` with the
manoeuvre stepping on the vehicle's clock. Checks what docs/identify.md reports: the half-step
time of roll and pitch is the README's 0.28-0.32 s (within a 20 ms margin), angle boost, the
hover thrust near 0.37, and the vehicle disarmed after LAND. About 30 s of wall time.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from gs_core.identify import step_time
from gs_core.vehicle_profile import VehicleProfile
from tools.procs import gsq_command, stop_process

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
ARDUCOPTER = REPO.parent / "shared" / "autopilots" / "arducopter"


def test_identify_arducopter_sitl(tmp_path):
    exe = ARDUCOPTER / "arducopter"
    if not exe.exists():
        pytest.skip(f"ArduCopter SITL not found at {ARDUCOPTER} (../shared/autopilots)")
    (tmp_path / "guid.parm").write_text("GUID_OPTIONS 8\n")
    log = (tmp_path / "arducopter.out").open("w")
    ac = subprocess.Popen(
        [str(exe), "--model", "quad", "--speedup", "5", "--defaults",
         f"{ARDUCOPTER / 'copter.parm'},{tmp_path / 'guid.parm'}", "-I5", "--wipe"],
        cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        out = tmp_path / "ac.toml"
        r = subprocess.run(gsq_command("identify", "--connect", "tcp:127.0.0.1:5810",
                                       "--speedup", "5", "-o", str(out), "--json",
                                       str(tmp_path / "ac.json")),
                           cwd=REPO, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        prof = VehicleProfile.from_toml(out)
        for ax in (prof.roll, prof.pitch):
            assert 0.26 <= step_time(ax.wn, ax.zeta, ax.delay, 0.5) <= 0.34, ax
            assert ax.zeta > 0.7                                  # well damped, no overshoot
        assert prof.angle_boost is True
        assert prof.hover_thrust == pytest.approx(0.37, abs=0.02)
        summary = json.loads((tmp_path / "ac.json").read_text())["manoeuvre"]
        assert summary["aborted"] is None and summary["landing"].startswith("disarmed")
    finally:
        stop_process(ac)
        log.close()
