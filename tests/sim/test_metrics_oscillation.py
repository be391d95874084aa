"""The tilt-command verdict in ``gsq simulate``'s metrics (sim.metrics, gs_core.spectrum) on real
closed loops: the thesis' design behind an inner loop with a 0.3 s delay oscillates, the thesis'
own loop does not (the design for the delayed loop does not either, docs/design.md; its design
takes 7 s, too long for here)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tools.cli import main

PROFILE = str(Path(__file__).resolve().parents[2] / "docs" / "vehicle-profile-0.3.example.toml")


def _run(tmp_path, *args):
    out = tmp_path / "m.json"
    assert main(["simulate", "--scenario", "circle-tangent", "--feedforward", "--quiet",
                 "--json", str(out), *args]) in (0, 1)
    return json.loads(out.read_text())["tilt_oscillation"]


def test_thesis_design_behind_a_delayed_inner_loop_oscillates(tmp_path):
    v = _run(tmp_path, "--vehicle-profile", PROFILE, "--design-model", "thesis", "--set", "duration=12",
             "--plant-rate", "200")
    assert v["oscillation"] is True, v
    assert 0.15 <= v["freq_hz"] <= 0.5 and v["amp_deg"] > 10.0


def test_thesis_loop_does_not(tmp_path):
    v = _run(tmp_path)
    assert v["oscillation"] is False, v


def test_tilt_command_is_the_setpoint_the_bridge_would_send(table_pi):
    """Thesis table: the observer's next-step attitude (x_hat one step later), turned to the world."""
    from gs_core.controller import Controller
    from gs_core.model import IPHI, IPSI, ITHETA
    from gs_core.reference import make_scenario
    from gs_core.spectrum import world_tilt
    from sim.closed_loop import simulate
    from sim.metrics import tilt_command

    res = simulate(Controller(table_pi, feedback="output"), make_scenario("circle"), duration=2.0)
    assert not res.profile_model
    cmd = tilt_command(res)
    assert cmd.shape == (res.n - 1, 2)
    np.testing.assert_allclose(cmd, world_tilt(res.x_hat[1:][:, [ITHETA, IPHI, IPSI]]))
