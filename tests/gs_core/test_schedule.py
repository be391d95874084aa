import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.controller import Controller
from gs_core.design import build_table, design_point
from gs_core.model import T_yaw
from gs_core.schedule import OnlineSwitchScheduler, make_scheduler


@pytest.fixture(scope="module")
def fine_table():
    return build_table(Config(), math.pi / 180)[0]


def test_sector_scheduler_follows_6_1(table_pi):
    s = make_scheduler("sector", table_pi, hysteresis=0.0)
    w = math.pi / 6
    for psi, k in [(0.01, 0), (w + 0.01, 1), (2 * math.pi - 0.01, 11), (-0.01, 11), (4 * math.pi + 0.01, 0)]:
        s.update(psi)
        assert s.sector == k
        assert np.array_equal(s.K, table_pi.K[k])
        assert abs(psi - s.psi_star) <= w / 2 + 1e-12  # psi* is unwrapped near psi


def test_sector_switch_count_over_a_helix_of_yaw(table_pi):
    s = make_scheduler("sector", table_pi, hysteresis=0.0)
    for psi in np.linspace(0.001, 12 * math.pi - 0.001, 5000):  # six turns
        s.update(float(psi))
    assert s.switches == 6 * 12 - 1


def test_switch_rule_relinearises_at_the_current_yaw(fine_table):
    s = make_scheduler("switch", fine_table, psi_tol=math.pi / 6)
    s.update(0.3)
    assert s.switches == 0 and abs(s.psi_star - 0.3) <= math.radians(0.5) + 1e-12
    s.update(0.3 + math.pi / 6 - 0.01)  # within tolerance: no switch
    assert s.switches == 0
    s.update(0.3 + math.pi / 6 + 0.02)
    assert s.switches == 1 and abs(s.psi_star - (0.3 + math.pi / 6 + 0.02)) <= math.radians(0.5) + 1e-12
    k = fine_table.sector_of(0.3 + math.pi / 6 + 0.02)
    assert np.array_equal(s.K, fine_table.K[k])


def test_switch_refuses_a_coarse_table(table_pi):
    with pytest.raises(ValueError, match="coarser than psi_tol"):
        make_scheduler("switch", table_pi, psi_tol=0.1)


def test_online_switch_solves_at_the_exact_yaw(table_pi):
    s = OnlineSwitchScheduler(table_pi, psi_tol=math.pi / 6)
    s.update(0.4321)
    assert np.allclose(s.K, design_point(0.4321, table_pi.config).K, atol=1e-9)
    assert np.allclose(s.K, table_pi.K_fixed @ T_yaw(0.4321, 16), atol=1e-8)


def test_interp_is_continuous_and_hits_the_centres(table_pi):
    s = make_scheduler("interp", table_pi)
    for k, c in enumerate(table_pi.psi_star):
        s.update(float(c))
        assert np.allclose(s.K, table_pi.K[k], atol=1e-12)
    psis = np.linspace(-0.5, 2 * math.pi + 0.5, 4001)
    Ks = []
    for psi in psis:
        s.update(float(psi))
        Ks.append(s.K.copy())
    jumps = np.max(np.abs(np.diff(np.array(Ks), axis=0)))
    sector = make_scheduler("sector", table_pi)
    Ks2 = []
    for psi in psis:
        sector.update(float(psi))
        Ks2.append(sector.K.copy())
    assert jumps < 0.05 * np.max(np.abs(np.diff(np.array(Ks2), axis=0)))


@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5, 9.0])
def test_exact_is_the_rotation_of_the_base_design(table_pi, psi):
    s = make_scheduler("exact", table_pi)
    s.update(psi)
    pd = design_point(psi % (2 * math.pi), table_pi.config)
    assert np.allclose(s.K, pd.K, atol=1e-8)
    assert np.allclose(s.L, pd.L, atol=1e-8)


def test_exact_refuses_an_asymmetric_table():
    from gs_core.params import Params

    table, _ = build_table(Config(params=Params(k1=0.3)), math.pi / 2)
    with pytest.raises(ValueError, match="not yaw-symmetric"):
        make_scheduler("exact", table)


def test_unknown_scheduler():
    with pytest.raises(ValueError, match="unknown scheduler"):
        make_scheduler("magic", None)


def test_schedule_beyond_delta_crit_is_refused_unless_forced(table_pi, fine_table):
    wide = fine_table
    # switch with psi_tol = pi/2 exceeds delta_crit (~0.64 rad): refused with the reason
    with pytest.raises(ValueError, match="delta_crit"):
        Controller(wide, scheduler="switch", psi_tol=math.pi / 2)
    c = Controller(wide, scheduler="switch", psi_tol=math.pi / 2, force=True)
    assert "forced" in c.schedule_warning
    # pi/6 sectors are fine; a fixed gain is allowed with a warning
    assert Controller(table_pi, scheduler="sector").schedule_warning == ""
    assert "psi_fixed" in Controller(table_pi, scheduler="fixed").schedule_warning
    # sectors of pi/2 (worst deviation pi/4 = 0.785) are refused too
    quarter, _ = build_table(Config(), math.pi / 2)
    with pytest.raises(ValueError, match="delta_crit"):
        Controller(quarter, scheduler="sector")


def test_sector_hysteresis_stops_chattering_at_a_boundary(table_pi):
    rng = np.random.default_rng(3)
    psis = rng.normal(0.0, 0.01, 2000)  # yaw noise around the psi = 0 boundary of (6.1)
    plain = make_scheduler("sector", table_pi, hysteresis=0.0)
    hyst = make_scheduler("sector", table_pi, hysteresis=0.03)
    for psi in psis:
        plain.update(float(psi))
        hyst.update(float(psi))
    assert plain.switches > 500 and hyst.switches < plain.switches / 50
    assert hyst.worst_deviation == pytest.approx(math.pi / 12 + 0.03)
    # but a real turn still switches, once the yaw is past the band
    hyst.update(0.3)
    assert hyst.sector == 0 and abs(hyst.psi_star - math.pi / 12) < 1e-12
    with pytest.raises(ValueError, match="hysteresis"):
        make_scheduler("sector", table_pi, hysteresis=1.0)


def test_continuous_schedulers_never_count_switches(table_pi):
    for name in ("interp", "exact"):
        s = make_scheduler(name, table_pi)
        for psi in np.linspace(0, 4 * math.pi, 500):
            s.update(float(psi))
        assert s.switches == 0 and 0 <= s.sector < 12
