"""Backend selection (gs_cstep.make_controller, gs_cstep.available): auto / c / numpy, the
fallback where the C step is unavailable (GSQ_CSTEP_DISABLE, as without a compiler) or does not
implement the configuration (a vehicle-profile table with a delay beyond the C step's longest,
the interp/switch/exact schedulers)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import gs_cstep
from gs_core.config import Config
from gs_core.controller import Controller
from gs_cstep import CController, make_controller

#: why the C step cannot run here (no compiler or cffi, GSQ_CSTEP_DISABLE): the tests skip; a
#: stale build is no reason to skip (the tests then fail on it)
WHY = "" if gs_cstep.available().startswith("the compiled C step is stale") else gs_cstep.available()
needs_c = pytest.mark.skipif(bool(WHY), reason=f"C step: {WHY}")


@needs_c
def test_auto_and_c_give_the_c_step(table_pi):
    for backend in ("auto", "c"):
        ctl, note = make_controller(table_pi, backend=backend, scheduler="sector")
        assert type(ctl) is CController and ctl.backend == "c" and note == "step backend: c (compiled gs_step.c)"
    ctl, note = make_controller(table_pi, backend="numpy")
    assert type(ctl) is Controller and note == "step backend: numpy"


def test_disabled_c_step_falls_back_under_auto_and_refuses_under_c(table_pi, monkeypatch):
    monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
    assert gs_cstep.available() == "disabled by GSQ_CSTEP_DISABLE=1"
    ctl, note = make_controller(table_pi, backend="auto")
    assert type(ctl) is Controller
    assert note == "step backend: numpy (C step not used: disabled by GSQ_CSTEP_DISABLE=1)"
    with pytest.raises(ValueError, match="--step-backend c: disabled by GSQ_CSTEP_DISABLE=1"):
        make_controller(table_pi, backend="c")
    monkeypatch.setenv(gs_cstep.DISABLE_ENV, "0")
    assert "GSQ_CSTEP_DISABLE" not in gs_cstep.available()


@needs_c
@pytest.mark.parametrize("scheduler", ["interp", "exact"])
def test_unsupported_scheduler(table_pi, scheduler):
    ctl, note = make_controller(table_pi, backend="auto", scheduler=scheduler, force=True)
    assert type(ctl) is Controller and f"not {scheduler!r}" in note
    with pytest.raises(ValueError, match=f"sector and fixed schedulers, not {scheduler!r}"):
        make_controller(table_pi, backend="c", scheduler=scheduler, force=True)
    with pytest.raises(ValueError, match="not 'interp'"):
        CController(table_pi, scheduler="interp")


def _as_profile_table(table_pi, delay, drag_quadratic=0.0):
    """The thesis table's arrays labelled as designed for a vehicle profile with this delay on
    every channel (what the selection reads; designing a real one takes seconds), L widened to
    the profile's y (x, y, z, theta, phi, psi)."""
    from gs_core.table import GainTable
    from gs_core.vehicle_profile import AxisResponse, VehicleProfile

    prof = VehicleProfile(name="t", hover_thrust=0.4, drag_quadratic=drag_quadratic,
                          roll=AxisResponse(8.0, 0.9, delay),
                          pitch=AxisResponse(8.0, 0.9, delay), yaw=AxisResponse(5.0, 1.0, delay))
    L = np.zeros((table_pi.n_sectors, 12, 6))
    L[..., [0, 1, 2, 5]] = table_pi.L
    L_fixed = np.zeros((12, 6))
    L_fixed[:, [0, 1, 2, 5]] = table_pi.L_fixed
    table = GainTable(psi_star=table_pi.psi_star, K=table_pi.K, L=L, K_fixed=table_pi.K_fixed,
                      L_fixed=L_fixed,
                      meta={**table_pi.meta, "model": {"kind": "profile", "profile": prof.to_dict()}})
    assert table.model_kind == "profile"
    return table


@needs_c
def test_a_profile_table_runs_on_the_c_step_up_to_its_longest_delay(table_pi):
    ok = _as_profile_table(table_pi, 0.2)   # 20 steps
    ctl, note = make_controller(ok, backend="auto")
    assert type(ctl) is CController and ctl.profile_model and note.startswith("step backend: c")
    long = _as_profile_table(table_pi, 0.7)  # 70 steps > GS_MAX_DELAY
    ctl, note = make_controller(long, backend="auto")
    assert type(ctl) is Controller and "at most 64 steps" in note and "'t' needs 70" in note
    with pytest.raises(ValueError, match="at most 64 steps"):
        make_controller(long, backend="c")


@needs_c
def test_a_profile_with_quadratic_drag_runs_on_the_c_step(table_pi):
    quad = _as_profile_table(table_pi, 0.2, drag_quadratic=0.033)
    ctl, note = make_controller(quad, backend="auto")
    assert type(ctl) is CController and ctl.drag_quadratic == 0.033
    assert gs_cstep.controller.table_fields(ctl)["drag_quadratic"] == 0.033


def test_bad_backend_name(table_pi):
    with pytest.raises(ValueError, match="step backend must be one of"):
        make_controller(table_pi, backend="fortran")


@needs_c
def test_c_controller_runs_the_core_constructor_checks(table_pi):
    # the core's own validation of the options
    with pytest.raises(ValueError, match="hysteresis must be in"):
        CController(table_pi, hysteresis=0.3, scheduler="sector")
    with pytest.raises(ValueError, match="preview must be True or False"):
        CController(table_pi, preview="yes")
    c = CController(table_pi, hysteresis=0.1)
    assert c.scheduler.hysteresis == 0.1 and c.scheduler.worst_deviation == 0.5 * table_pi.sector_width + 0.1
    c = CController(table_pi, scheduler="fixed")
    assert "fixed gain" in c.schedule_warning
    c.step(np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0]))
    assert c.sector == 0 and c.switches == 0 and c.psi_star == table_pi.meta.get("psi_fixed", 0.0)


@needs_c
def test_a_module_built_from_other_sources_is_refused(table_pi, monkeypatch):
    monkeypatch.setattr(gs_cstep, "_source_hash", lambda: "0" * 64)
    gs_cstep._module_problem.cache_clear()
    try:
        assert gs_cstep.available().startswith("the compiled C step is stale")
        with pytest.raises(ImportError, match="stale"):
            CController(table_pi)
        ctl, note = make_controller(table_pi, backend="auto")
        assert type(ctl) is Controller and "stale" in note
    finally:
        monkeypatch.undo()
        gs_cstep._module_problem.cache_clear()
    assert gs_cstep.available() == ""
