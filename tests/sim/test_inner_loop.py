"""sim.inner_loop.InnerLoopPlant: the plant (4.4) behind an inner loop that realises a vehicle
profile (delay, second-order attitude response, thrust lag, angle boost, drag)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.params import Params
from gs_core.vehicle_profile import AxisResponse, VehicleProfile
from sim.inner_loop import InnerLoopPlant, thesis_bridge_setpoint

G = Params().g


def prof(**kw):
    base = dict(name="t", hover_thrust=0.4, roll=AxisResponse(8.0, 0.9, 0.1),
                pitch=AxisResponse(6.0, 0.7, 0.2), yaw=AxisResponse(4.0, 1.0, 0.05))
    base.update(kw)
    return VehicleProfile(**base)


def second_order_step(t, wn, zeta):
    """Unit step response of a'' = wn^2 (1 - a) - 2 zeta wn a' (zeta < 1), from rest."""
    wd = wn * math.sqrt(1 - zeta ** 2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))


def test_pitch_step_follows_the_profile_after_its_delay():
    plant = InnerLoopPlant(Params(), prof())
    step = 0.1
    ts, th = [], []
    for k in range(100):  # 1 s in 10 ms commands
        plant.advance([G, step, 0.0, 0.0], 0.01)
        ts.append(0.01 * (k + 1))
        th.append(plant.x[3])
    ts, th = np.array(ts), np.array(th)
    assert np.all(np.abs(th[ts <= 0.2 - 1e-9]) < 1e-12)  # nothing before the 0.2 s delay
    expect = step * second_order_step(ts - 0.2, 6.0, 0.7)
    after = ts > 0.2
    # the inner loop samples at the plant rate (1 kHz, ZOH): about h / 2 of extra lag,
    # measured 1.5e-4 rad here
    assert np.max(np.abs(th[after] - expect[after])) < 2e-4


def test_yaw_setpoint_is_taken_the_short_way_round():
    plant = InnerLoopPlant(Params(), prof(), x0=np.r_[np.zeros(5), 3.0, np.zeros(6)])
    for _ in range(300):
        plant.advance([G, 0.0, 0.0, -3.0 + 2 * math.pi - 0.1], 0.01)  # = 3.183 - 2 pi .. near
    assert plant.x[5] == pytest.approx(2 * math.pi - 3.1, abs=1e-3)  # went up, not down 6 rad


def test_angle_boost_cancels_the_senders_cosine_and_thrust_lags():
    p = prof(angle_boost=True, thrust_tau=0.05, thrust_delay=0.2)
    plant = InnerLoopPlant(Params(), p)
    for _ in range(200):  # 2 s: everything settled
        plant.advance([12.0, 0.2, -0.1, 0.0], 0.01)
    assert plant.u[0] == pytest.approx(12.0, rel=1e-6)  # boost: / cos(tilt) of the same target
    plant.advance([5.0, 0.2, -0.1, 0.0], 0.1)
    assert plant.u[0] == pytest.approx(12.0, rel=1e-6)  # within the 0.2 s delay: unchanged
    plant.advance([5.0, 0.2, -0.1, 0.0], 0.15)
    assert 5.0 < plant.u[0] < 12.0  # after it, the first-order lag


def test_profile_drag_is_added_to_the_plant():
    plant = InnerLoopPlant(Params(), prof(drag=0.5), x0=np.r_[np.zeros(6), 2.0, 0, 0, np.zeros(3)])
    plant.advance([G, 0.0, 0.0, 0.0], 0.01)
    decel = (2.0 - plant.x[6]) / 0.01
    assert decel == pytest.approx(2.0 * (0.5 + Params().drag[0]), rel=1e-2)


def test_measurements_carry_the_attitude_or_not():
    x0 = np.r_[1.0, 2.0, 3.0, 0.1, -0.2, 0.3, np.zeros(6)]
    plant = InnerLoopPlant(Params(), prof(), x0=x0)
    assert np.allclose(plant.measure_output(), [1, 2, 3, 0.1, -0.2, 0.3])
    assert plant.measure("state").shape == (12,)
    plant4 = InnerLoopPlant(Params(), prof(), x0=x0, measure_attitude=False)
    assert np.allclose(plant4.measure_output(), [1, 2, 3, 0.3])
    # the delay line starts at the command that holds the initial attitude
    plant.advance([G, 0.1, -0.2, 0.3], 0.05)
    assert np.allclose(plant.x[3:6], [0.1, -0.2, 0.3], atol=1e-9)


def test_thesis_adapter_sends_the_observers_next_attitude():
    class Ctl:
        x_hat = np.r_[np.zeros(3), 0.05, -0.02, 0.4, np.zeros(6)]

    sp = thesis_bridge_setpoint(Ctl())
    assert np.allclose(sp(np.array([9.0, 3.0, 2.0, 1.0])), [9.0, 0.05, -0.02, 0.4])


def test_bad_input_is_a_clear_error():
    plant = InnerLoopPlant(Params(), prof())
    with pytest.raises(ValueError, match="4 finite"):
        plant.advance([G, math.nan, 0, 0], 0.01)
    with pytest.raises(ValueError, match="whole number"):
        plant.advance([G, 0, 0, 0], 0.0105)
    with pytest.raises(ValueError, match="VehicleProfile"):
        InnerLoopPlant(Params(), {"name": "x"})
