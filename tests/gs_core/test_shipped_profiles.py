"""The profiles shipped in gs_core/profiles (docs/identify.md) and the name-or-path resolver."""
from __future__ import annotations

import pytest

from gs_core.identify import step_time
from gs_core.vehicle_profile import IDEAL, VehicleProfile, resolve_profile, shipped_profiles

SHIPPED = ("arducopter-sitl", "px4-sih", "gsq-vehicle-ideal", "gsq-vehicle-ardupilot",
           "gsq-vehicle-px4")


def test_every_shipped_profile_loads_and_says_where_it_came_from():
    names = shipped_profiles()
    assert set(SHIPPED) <= set(names) and "ideal" in names
    for n in SHIPPED:
        p = resolve_profile(n)
        assert isinstance(p, VehicleProfile) and p.name == n
        # the manoeuvre's command, or the drag refitted from logs with the manoeuvre's for the rest
        assert p.source.startswith("gsq identify --connect") or (
            p.source.startswith("gsq identify --drag-only")
            and "everything but the drag from" in p.source
            and "gsq identify --connect" in p.source), p.source
        assert "/work/" not in p.source and "/tmp/" not in p.source
        for ax in ("roll", "pitch", "yaw"):
            assert p.fit[ax]["r2"] > 0.95, (n, ax, p.fit[ax])


def test_the_real_stacks_profiles_carry_their_facts():
    ac, px4 = resolve_profile("arducopter-sitl"), resolve_profile("px4-sih")
    assert ac.angle_boost and not px4.angle_boost
    # the README's ArduCopter lag (0.28-0.32 s) is the half-step time of the fitted model
    for ax in (ac.roll, ac.pitch):
        assert 0.28 <= step_time(ax.wn, ax.zeta, ax.delay, 0.5) <= 0.33
    assert px4.hover_thrust == pytest.approx(0.49, abs=0.01)     # README: true SIH hover 0.49
    # SIH's linear drag per unit mass SIH_KDV / SIH_MASS = 1.0 1/s, what circle flights on it
    # measured (0.965-1.070 1/s total; the manoeuvre's doublets gave 0.58 and 0.76, and the
    # design with 0.58 lagged 1.2 m on the circle: docs/autopilots.md)
    assert px4.drag + 0.005 == pytest.approx(1.0, abs=0.05)
    # the built-in PX4 personality has the same drag per unit mass (sim.vehicle.inner_loop.SIH_DRAG)
    assert resolve_profile("gsq-vehicle-px4").drag + 0.005 == pytest.approx(1.005, rel=0.1)
    # ArduCopter SITL's frame drag is 0.242 v + 0.033 v|v| per unit mass on its truth
    # (sim/vehicle/aero.py); its guided logs (../shared/logs) identify 0.233 + 0.0338
    assert ac.drag + 0.005 == pytest.approx(0.242, abs=0.015)
    assert ac.drag_quadratic == pytest.approx(0.033, abs=0.004)
    assert ac.fit["drag"]["replaced"]["drag_total"] == pytest.approx(0.27, abs=0.01)  # manoeuvre
    # the built-in ArduCopter personality has the same frame drag (sim.vehicle.aero), and its
    # profile the same two coefficients, identified from a Lissajous flight on it
    ap = resolve_profile("gsq-vehicle-ardupilot")
    assert ap.drag == pytest.approx(ac.drag, abs=0.02)
    assert ap.drag_quadratic == pytest.approx(ac.drag_quadratic, abs=0.005)
    # the other shipped profiles have a linear drag only
    for n in ("px4-sih", "gsq-vehicle-px4", "gsq-vehicle-ideal", "px4-sih-kdv0"):
        assert resolve_profile(n).drag_quadratic == 0.0, n


def test_resolve_by_path_and_refuse_unknown_names(tmp_path):
    assert resolve_profile("ideal") is IDEAL
    src = resolve_profile("px4-sih")
    import tomli_w

    f = tmp_path / "mine.toml"
    f.write_text(tomli_w.dumps({"profile": src.to_dict()}))
    assert resolve_profile(str(f)) == src
    with pytest.raises(ValueError, match="unknown vehicle profile 'nope'.*arducopter-sitl"):
        resolve_profile("nope")
    with pytest.raises(ValueError, match="not found"):
        resolve_profile(str(tmp_path / "missing.toml"))


def test_the_drag_off_px4_profile_is_px4_sih_without_its_drag():
    """px4-sih-kdv0 (SIH with SIH_KDV 0) is derived, not identified by a manoeuvre: px4-sih's
    inner loop and hover thrust (the drag acts on the translation only) and the drag a
    flight on that stack identified (gsq identify BASE.tlog: 0.0105 1/s in total)."""
    off, on = resolve_profile("px4-sih-kdv0"), resolve_profile("px4-sih")
    assert "px4-sih-kdv0" in shipped_profiles() and off.name == "px4-sih-kdv0"
    assert (off.roll, off.pitch, off.yaw) == (on.roll, on.pitch, on.yaw)
    assert (off.hover_thrust, off.thrust_tau, off.angle_boost) == (on.hover_thrust, on.thrust_tau, on.angle_boost)
    assert off.drag + off.fit["drag"]["params_drag"] == pytest.approx(off.fit["drag"]["drag_total"], abs=1e-9)
    assert 0.0 <= off.drag < 0.02 < on.drag
    assert "--sih-kdv 0" in off.source and "/work/" not in off.source and "/tmp/" not in off.source
