"""Unit tests of the airframe: attitude loop, motors, ground (pure, no sockets)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.config import Limits
from gs_core.params import Params
from mavwire import frames
from sim.vehicle.attitude import AttitudeCommand, AttitudeLoop
from sim.vehicle.config import vehicle_limits
from sim.vehicle.dynamics import Airframe

G = Params().g


def hover_state(z=5.0, psi=0.0):
    x = np.zeros(12)
    x[2] = z
    x[5] = psi
    return x


def airframe(**kw):
    kw.setdefault("limits", vehicle_limits())
    return Airframe(Params(), **kw)


def u1_for(thrust, hover=0.5):
    """The bridge's mapping inverted: u1 = g thrust / hover."""
    return G * thrust / hover


def test_hover_thrust_holds_altitude():
    af = airframe(x0=hover_state(5.0))
    af.u = [G, 0.0, 0.0, 0.0]  # motors already spun up
    cmd = AttitudeCommand(u1=u1_for(0.5))
    af.advance(cmd, 3000)
    x = af.x
    assert abs(x[2] - 5.0) < 1e-6
    assert max(abs(v) for v in x[6:9]) < 1e-6
    assert af.t == pytest.approx(3.0)


def test_below_hover_stays_on_the_ground():
    af = airframe()
    assert af.on_ground
    for thrust in (0.0, 0.3, 0.49, 0.5):
        af.advance(AttitudeCommand(u1=u1_for(thrust)), 500)
        assert af.on_ground and af.x[2] == 0.0
    af.advance(None, 100)  # disarmed
    assert af.x[2] == 0.0


def test_lifts_off_above_hover_and_never_goes_below_ground():
    af = airframe()
    af.advance(AttitudeCommand(u1=u1_for(0.6)), 1500)
    assert not af.on_ground and af.x[2] > 0.5 and af.x[8] > 0
    zs = []
    for _ in range(400):  # cut the motors: it falls and lands
        af.advance(None, 10)
        zs.append(af.x[2])
    assert min(zs) >= 0.0
    assert af.on_ground and af.x[2] == 0.0 and af.touchdown_speed > 1.0
    assert all(v == 0.0 for v in af.x[6:12])


@pytest.mark.parametrize("roll,pitch,yaw", [(10, -5, 30), (-20, 15, -170), (0, 0, 179)])
def test_attitude_is_tracked_within_degrees_in_300ms(roll, pitch, yaw):
    psi0 = frames.model_euler_from_mavlink(0.0, 0.0, math.radians(yaw - 15))[2]
    af = airframe(x0=hover_state(20.0, float(psi0)))
    af.u = [G, 0.0, 0.0, 0.0]
    th, ph, ps = frames.model_euler_from_mavlink(math.radians(roll), math.radians(pitch),
                                                 math.radians(yaw))
    cmd = AttitudeCommand(float(th), float(ph), float(ps), u1=G)
    af.advance(cmd, 300)
    r, p, y = frames.mavlink_euler_from_model(af.x[3], af.x[4], af.x[5])
    assert abs(math.degrees(r) - roll) < 2.0
    assert abs(math.degrees(p) - pitch) < 2.0
    assert abs(math.degrees(frames.shortest_angle(y, math.radians(yaw)))) < 3.0


def test_step_response_is_well_damped():
    af = airframe(x0=hover_state(20.0))
    af.u = [G, 0.0, 0.0, 0.0]
    step = math.radians(10)
    peak = 0.0
    for _ in range(600):
        af.step(AttitudeCommand(phi=step, u1=G))
        peak = max(peak, af.x[4])
    assert peak - step < math.radians(1.0)          # overshoot below 1 deg
    assert abs(af.x[4] - step) < math.radians(0.1)


def test_rate_feedforward_tracks_a_ramp():
    af = airframe(x0=hover_state(20.0))
    af.u = [G, 0.0, 0.0, 0.0]
    rate = 0.5  # rad/s of yaw
    for k in range(1000):
        t = (k + 1) * af.h
        af.step(AttitudeCommand(psi=rate * t, psi_dot=rate, u1=G))
    assert abs(af.x[5] - rate * 1.0) < math.radians(0.5)


def test_motor_lag_first_order():
    tau = 0.02
    af = airframe(x0=hover_state(50.0), motor_tau=tau, limits=None)
    af.u = [0.0, 0.0, 0.0, 0.0]
    n = int(round(tau / af.h))
    af.advance(AttitudeCommand(u1=10.0), n)
    assert af.u[0] == pytest.approx(10.0 * (1 - math.exp(-1)), rel=1e-9)
    af.set_motor_tau(0.0)
    af.step(AttitudeCommand(u1=3.0))
    assert af.u[0] == 3.0


def test_motor_limits_clip_the_command():
    lim = Limits(u1_min=1.0, u1_max=15.0, u_ang_max=(5.0, 6.0, 2.0))
    af = airframe(x0=hover_state(50.0), limits=lim, motor_tau=0.0)
    af.step(AttitudeCommand(theta=1.0, phi=-1.0, psi=1.0, u1=100.0))
    assert af.u_cmd == [15.0, 5.0, -6.0, 2.0]
    af.step(AttitudeCommand(u1=-3.0))
    assert af.u_cmd[0] == 1.0


def test_deterministic_and_seeded_noise():
    def run(seed):
        af = airframe(noise=(0.05, 0.01), seed=seed)
        ys = []
        for k in range(50):
            af.advance(AttitudeCommand(u1=u1_for(0.6), phi=0.05), 10)
            ys.append(af.measure())
        return af.x, ys
    x1, y1 = run(3)
    x2, y2 = run(3)
    x3, y3 = run(4)
    assert x1 == x2 and y1 == y2
    assert y1 != y3 and x1 == x3  # noise only on the measurement


def test_nonfinite_state_resets_to_ground():
    af = airframe(x0=hover_state(5.0), limits=None, motor_tau=0.0)
    af.step(AttitudeCommand(u1=float("inf")))
    assert af.resets == 1 and af.on_ground and all(map(math.isfinite, af.x))


def test_attitude_loop_validates_gains():
    with pytest.raises(ValueError):
        AttitudeLoop(wn=0.0)
    with pytest.raises(ValueError):
        AttitudeLoop(zeta=float("nan"))


def test_height_error_is_smooth_seeded_and_on_the_measured_z_only():
    """The estimator height error (height_error = (sigma, tau)) of a vehicle resting on the
    ground: std sigma over a long record, autocorrelation 1/e at tau, smooth (SIH's EKF: about
    0.011 m per 0.1 s); the true state does not move; the same seed gives the same error."""
    from sim.vehicle.dynamics import HEIGHT_ERROR_SHAPE

    assert np.mean(np.cos(2 * np.pi * np.array(HEIGHT_ERROR_SHAPE))) == pytest.approx(math.exp(-1), abs=1e-6)

    def record(seed, n=4000, every=100):  # 40 measurements 0.1 s apart: 4 s
        af = Airframe(rate=1000.0, height_error=(0.35, 6.0), seed=seed)
        z = []
        for k in range(n):
            af.step(None)
            if k % every == 0:
                z.append(af.measure()[2])
        assert af.x[2] == 0.0
        return af, np.array(z)

    (af, a), (_, b), (_, c) = record(3), record(3), record(4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.max(np.abs(np.diff(a))) < 0.03            # smooth: below 3 cm per 0.1 s
    t = np.arange(0.0, 3000.0, 0.5)
    e = np.array([af.height_error(s) for s in t])
    assert e.std() == pytest.approx(0.35, rel=0.1)
    lag = int(round(6.0 / 0.5))
    rho = float(np.mean((e[:-lag] - e.mean()) * (e[lag:] - e.mean())) / e.var())
    assert rho == pytest.approx(math.exp(-1), abs=0.1)
    # none by default; a half-given error is refused
    af = Airframe(rate=1000.0)
    af.step(None)
    assert af.measure()[2] == 0.0 and af.height_error(5.0) == 0.0
    for bad in ((0.3, 0.0), (-0.1, 5.0), (math.nan, 5.0)):
        with pytest.raises(ValueError, match="height_error"):
            Airframe(height_error=bad)


def test_horizontal_error_on_x_and_y_each_its_own():
    """horizontal_error = (sigma, tau) on the measured x and y (PX4 SIH's EKF on the ground,
    about 0.04 m, 2-4 s): std sigma and 1/e at tau on each axis, x and y independent, z and
    the true state untouched; the height error's values do not change with it."""
    af = Airframe(rate=1000.0, horizontal_error=(0.04, 3.0), seed=5)
    af.step(None)
    y = af.measure()
    ex, ey = af.horizontal_error(af.t)
    assert y[0] == ex and y[1] == ey and y[2] == 0.0 and af.x[0] == af.x[1] == 0.0
    t = np.arange(0.0, 2000.0, 0.25)
    e = np.array([af.horizontal_error(s) for s in t])
    for k in range(2):
        assert e[:, k].std() == pytest.approx(0.04, rel=0.1)
        lag = int(round(3.0 / 0.25))
        x = e[:, k] - e[:, k].mean()
        assert float(np.mean(x[:-lag] * x[lag:]) / x.var()) == pytest.approx(math.exp(-1), abs=0.1)
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.2
    both = Airframe(rate=1000.0, height_error=(0.35, 6.0), horizontal_error=(0.04, 3.0), seed=5)
    alone = Airframe(rate=1000.0, height_error=(0.35, 6.0), seed=5)
    assert both.height_error(7.5) == alone.height_error(7.5)
    with pytest.raises(ValueError, match="horizontal_error"):
        Airframe(horizontal_error=(0.04, 0.0))


def test_estimate_bands_put_each_bands_rms_into_its_band():
    """estimate_bands: the faster part of the estimate error, each octave band (f_lo, f_hi, rms)
    with its rms in that band and nothing outside it, on x, y (horizontal) and z (vertical), each
    axis its own seeded stream, added to the slow wander without changing it."""
    from scipy.signal import welch

    bands = {"horizontal": ((0.16, 0.32, 0.02), (0.64, 1.28, 0.005)), "vertical": ((0.08, 0.16, 0.03),)}
    af = Airframe(rate=1000.0, height_error=(0.35, 6.0), horizontal_error=(0.15, 4.5),
                  estimate_bands=bands, seed=2)
    slow = Airframe(rate=1000.0, height_error=(0.35, 6.0), horizontal_error=(0.15, 4.5), seed=2)
    fast = Airframe(rate=1000.0, estimate_bands=bands, seed=2)
    t = np.arange(0.0, 4096.0, 0.05)
    assert af.height_error(7.5) == pytest.approx(slow.height_error(7.5) + fast.height_error(7.5), abs=1e-15)
    e = np.array([(*fast.horizontal_error(s), fast.height_error(s)) for s in t])
    f, P = welch(e, fs=20.0, nperseg=8192, axis=0)
    df = f[1] - f[0]
    rms = lambda k, lo, hi: float(np.sqrt(P[(f >= lo) & (f < hi), k].sum() * df))  # noqa: E731
    for k in (0, 1):
        assert rms(k, 0.16, 0.32) == pytest.approx(0.02, rel=0.1)
        assert rms(k, 0.64, 1.28) == pytest.approx(0.005, rel=0.1)
        assert rms(k, 0.32, 0.64) < 0.002 and rms(k, 0.0, 0.16) < 0.002
    assert rms(2, 0.08, 0.16) == pytest.approx(0.03, rel=0.1) and rms(2, 0.16, 5.0) < 0.003
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.2
    af.step(None)
    y = af.measure()
    assert (y[0], y[1]) == af.horizontal_error(af.t) and y[2] == af.height_error(af.t)
    for bad, match in (({"horizontal": ((0.3, 0.1, 0.01),)}, "0 < f_lo < f_hi"),
                       ({"horizontal": ((0.1, 0.2),)}, "a band must be"),
                       ({"up": ()}, "unknown keys")):
        with pytest.raises(ValueError, match=match):
            Airframe(estimate_bands=bad)
