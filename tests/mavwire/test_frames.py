"""Tests of mavwire.frames: MAVLink NED/FRD <-> model ENU/FLU conversions."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mavwire import frames as fr

PI = math.pi
P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU <-> NED
D = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD
ATOL = 1e-9

# Sensible ranges: |pitch| < 85 deg, roll within (-pi, pi), yaw anywhere (wrapped).
pitch = st.floats(-math.radians(85), math.radians(85))
roll = st.floats(-3.1, 3.1)
yaw = st.floats(-10.0, 10.0)
rate = st.floats(-10.0, 10.0)
coord = st.floats(-1e4, 1e4)
vec3 = arrays(float, 3, elements=coord)
vecN3 = st.integers(1, 6).flatmap(lambda n: arrays(float, (n, 3), elements=coord))
unit_quat = arrays(float, 4, elements=st.floats(-1.0, 1.0)).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def gamma_41(theta, phi, psi):
    """Eq. (4.1) of the thesis, written out term by term."""
    ct, st_, cf, sf, cp, sp = (math.cos(theta), math.sin(theta), math.cos(phi),
                               math.sin(phi), math.cos(psi), math.sin(psi))
    return np.array([
        [cp * ct, cp * st_ * sf - sp * cf, cp * st_ * cf + sp * sf],
        [sp * ct, sp * st_ * sf + cp * cf, sp * st_ * cf - cp * sf],
        [-st_, ct * sf, ct * cf],
    ])


def quat_close(q1, q2, atol=ATOL):
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < atol


def assert_angle(a, b, atol=ATOL):
    assert abs(float(fr.shortest_angle(a, b))) < atol, (a, b)


def vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


# ----------------------------------------------------------------------------- vectors
def test_vector_conversions_known_values():
    np.testing.assert_array_equal(fr.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(fr.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(fr.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(fr.frd_to_flu([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(fr.enu_to_ned([[1, 2, 3], [4, 5, 6]]), [[2, 1, -3], [5, 4, -6]])
    np.testing.assert_array_equal(fr.flu_to_frd([[1, 2, 3], [4, 5, 6]]), [[1, -2, -3], [4, -5, -6]])


@given(st.one_of(vec3, vecN3))
def test_world_vector_round_trips(v):
    ned = fr.enu_to_ned(v)
    assert ned.shape == v.shape
    np.testing.assert_array_equal(ned[..., 0], v[..., 1])
    np.testing.assert_array_equal(fr.ned_to_enu(ned), v)
    np.testing.assert_array_equal(fr.enu_to_ned(fr.ned_to_enu(v)), v)


@given(st.one_of(vec3, vecN3))
def test_body_vector_round_trips(v):
    frd = fr.flu_to_frd(v)
    assert frd.shape == v.shape
    np.testing.assert_array_equal(frd[..., 1], -v[..., 1])
    np.testing.assert_array_equal(fr.frd_to_flu(frd), v)
    np.testing.assert_array_equal(fr.flu_to_frd(fr.frd_to_flu(v)), v)


# ----------------------------------------------------------------------------- angles
@pytest.mark.parametrize("a, expected", [
    (0.0, 0.0), (PI, PI), (-PI, PI), (3 * PI, PI), (-3 * PI, PI), (2 * PI, 0.0),
    (PI + 0.1, -PI + 0.1), (-PI - 0.1, PI - 0.1), (7.0, 7.0 - 2 * PI), (-7.0, -7.0 + 2 * PI),
    (13 * 2 * PI + 0.5, 0.5),
])
def test_wrap_pi_known(a, expected):
    assert float(fr.wrap_pi(a)) == pytest.approx(expected, abs=1e-9)


@given(st.floats(-1e4, 1e4))
def test_wrap_pi_range_and_congruence(a):
    w = float(fr.wrap_pi(a))
    assert -PI < w <= PI
    k = (a - w) / (2 * PI)
    assert abs(k - round(k)) < 1e-9



@pytest.mark.parametrize("a", [np.nextafter(PI, 4.0), np.nextafter(-PI, -4.0), -PI, PI])
def test_wrap_pi_float_edges_stay_in_half_open_range(a):
    # pi - remainder(pi - a, 2 pi) rounds to -pi just above pi: it must come out as +pi.
    w = float(fr.wrap_pi(a))
    assert -PI < w <= PI
    assert abs(w - a) < 1e-12 or abs(abs(w - a) - 2 * PI) < 1e-12

def test_wrap_pi_keeps_shape():
    out = fr.wrap_pi(np.array([[0.0, 4.0], [-4.0, PI]]))
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, [[0.0, 4.0 - 2 * PI], [-4.0 + 2 * PI, PI]])


def test_shortest_angle_across_pi():
    assert float(fr.shortest_angle(PI - 0.1, -PI + 0.1)) == pytest.approx(-0.2)
    assert float(fr.shortest_angle(-PI + 0.1, PI - 0.1)) == pytest.approx(0.2)
    assert float(fr.shortest_angle(0.1, 2 * PI)) == pytest.approx(0.1)
    assert float(fr.shortest_angle(0.3, 0.1)) == pytest.approx(0.2)


@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_unwrap_is_congruent_and_closest(prev, new):
    u = float(fr.unwrap(prev, new))
    k = (u - new) / (2 * PI)
    assert abs(k - round(k)) < 1e-9
    assert abs(u - prev) <= PI + 1e-9


@pytest.mark.parametrize("start, turns", [(0.0, 6), (100.0, -6), (-PI, 6.5)])
def test_unwrap_reconstructs_six_turns(start, turns):
    t = np.linspace(0.0, 1.0, 2000)
    continuous = start + 2 * PI * turns * t + 0.3 * np.sin(20 * t)
    telemetry = fr.wrap_pi(continuous)
    assert np.all(np.abs(telemetry) <= PI)
    out = [float(continuous[0])]
    for y in telemetry[1:]:
        out.append(float(fr.unwrap(out[-1], y)))
    np.testing.assert_allclose(out, continuous, atol=1e-9)
    assert abs(out[-1] - out[0]) > 2 * PI * 5.9


# ----------------------------------------------------------------------------- attitude
@pytest.mark.parametrize("psi_enu, yaw_ned, heading_ned", [
    (0.0, PI / 2, (0.0, 1.0, 0.0)),      # facing east
    (PI / 2, 0.0, (1.0, 0.0, 0.0)),      # facing north
    (PI, -PI / 2, (0.0, -1.0, 0.0)),     # facing west
    (-PI / 2, PI, (-1.0, 0.0, 0.0)),     # facing south
])
def test_known_headings(psi_enu, yaw_ned, heading_ned):
    roll_, pitch_, yaw_ = fr.mavlink_euler_from_model(0.0, 0.0, psi_enu)
    assert float(yaw_) == pytest.approx(yaw_ned, abs=1e-12)
    assert float(roll_) == 0.0 and float(pitch_) == 0.0
    R = fr.R_ned_frd_from_quat(fr.quat_ned_frd_from_model(0.0, 0.0, psi_enu))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], heading_ned, atol=1e-12)
    np.testing.assert_allclose(fr.gamma(0.0, 0.0, psi_enu) @ [1.0, 0.0, 0.0],
                               fr.ned_to_enu(heading_ned), atol=1e-12)
    assert_angle(fr.model_euler_from_mavlink(0.0, 0.0, yaw_ned)[2], psi_enu)


@pytest.mark.parametrize("theta", [0.1, 0.5, 1.2])
def test_positive_model_pitch_tilts_thrust_east_and_is_mavlink_nose_down(theta):
    thrust_enu = fr.gamma(theta, 0.0, 0.0) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(thrust_enu, [math.sin(theta), 0.0, math.cos(theta)], atol=1e-12)
    assert thrust_enu[0] > 0  # towards +x ENU (east)
    R = fr.R_ned_frd_from_quat(fr.quat_ned_frd_from_model(theta, 0.0, 0.0))
    thrust_ned = R @ [0.0, 0.0, -1.0]  # FRD "up"
    np.testing.assert_allclose(thrust_ned, [0.0, math.sin(theta), -math.cos(theta)], atol=1e-12)
    np.testing.assert_allclose(thrust_ned, fr.enu_to_ned(thrust_enu), atol=1e-12)
    # The nose (FRD x) goes down: MAVLink pitch is negative.
    assert (R @ [1.0, 0.0, 0.0])[2] > 0
    roll_, pitch_, yaw_ = fr.mavlink_euler_from_model(theta, 0.0, 0.0)
    assert float(pitch_) == pytest.approx(-theta) and float(roll_) == 0.0


def test_positive_model_pitch_facing_north_tilts_thrust_north():
    thrust_ned = fr.R_ned_frd_from_quat(fr.quat_ned_frd_from_model(0.3, 0.0, PI / 2)) @ [0, 0, -1.0]
    np.testing.assert_allclose(thrust_ned, [math.sin(0.3), 0.0, -math.cos(0.3)], atol=1e-12)


@pytest.mark.parametrize("phi", [0.1, 0.5, 1.2])
def test_positive_model_roll_tilts_thrust_south_and_is_mavlink_right_down(phi):
    thrust_enu = fr.gamma(0.0, phi, 0.0) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(thrust_enu, [0.0, -math.sin(phi), math.cos(phi)], atol=1e-12)
    assert thrust_enu[1] < 0  # towards -y ENU (south)
    R = fr.R_ned_frd_from_quat(fr.quat_ned_frd_from_model(0.0, phi, 0.0))
    thrust_ned = R @ [0.0, 0.0, -1.0]
    np.testing.assert_allclose(thrust_ned, [-math.sin(phi), 0.0, -math.cos(phi)], atol=1e-12)
    np.testing.assert_allclose(thrust_ned, fr.enu_to_ned(thrust_enu), atol=1e-12)
    # The right wing (FRD y) goes down: MAVLink roll is positive.
    assert (R @ [0.0, 1.0, 0.0])[2] > 0
    roll_, pitch_, _ = fr.mavlink_euler_from_model(0.0, phi, 0.0)
    assert float(roll_) == pytest.approx(phi) and float(pitch_) == 0.0


@given(pitch, roll, yaw)
def test_gamma_is_eq_41(theta, phi, psi):
    np.testing.assert_allclose(fr.gamma(theta, phi, psi), gamma_41(theta, phi, psi), atol=1e-12)
    np.testing.assert_allclose(fr.gamma(theta, phi, psi), Rz(psi) @ Ry(theta) @ Rx(phi), atol=1e-12)


@given(pitch, roll, yaw)
def test_matrix_consistency(theta, phi, psi):
    expected = P @ gamma_41(theta, phi, psi) @ D
    q = fr.quat_ned_frd_from_model(theta, phi, psi)
    assert q.shape == (4,) and q[0] >= 0
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(fr.R_ned_frd_from_quat(q), expected, atol=1e-12)
    # MAVLink Euler angles are ZYX in NED/FRD: Rz(yaw) Ry(pitch) Rx(roll).
    r, p, y = (float(a) for a in fr.mavlink_euler_from_model(theta, phi, psi))
    np.testing.assert_allclose(Rz(y) @ Ry(p) @ Rx(r), expected, atol=1e-12)
    assert -PI < y <= PI


@given(pitch, roll, yaw)
def test_euler_round_trip_model_mavlink_model(theta, phi, psi):
    th, ph, ps = fr.model_euler_from_mavlink(*fr.mavlink_euler_from_model(theta, phi, psi))
    assert float(th) == pytest.approx(theta, abs=ATOL)
    assert float(ph) == pytest.approx(phi, abs=ATOL)
    assert_angle(ps, psi)
    assert -PI < float(ps) <= PI


@given(roll, pitch, yaw)
def test_euler_round_trip_mavlink_model_mavlink(r, p, y):
    r2, p2, y2 = fr.mavlink_euler_from_model(*fr.model_euler_from_mavlink(r, p, y))
    assert float(r2) == pytest.approx(r, abs=ATOL)
    assert float(p2) == pytest.approx(p, abs=ATOL)
    assert_angle(y2, y)


@given(pitch, roll, yaw)
def test_quaternion_round_trip_model_quat_model(theta, phi, psi):
    th, ph, ps = fr.model_euler_from_quat_ned_frd(fr.quat_ned_frd_from_model(theta, phi, psi))
    assert float(th) == pytest.approx(theta, abs=ATOL)
    assert_angle(ph, phi)
    assert_angle(ps, psi)



@pytest.mark.parametrize("q, expected", [
    ([math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5)], (0.0, 0.0, PI)),          # NED yaw -pi/2: facing west
    ([0.0, math.sqrt(0.5), -math.sqrt(0.5), 0.0], (0.0, PI, PI)),           # upside down, facing west
    ([0.0, 0.0, 0.0, 1.0], (0.0, 0.0, -PI / 2)),      # NED yaw pi: facing south
])
def test_quaternion_to_model_euler_uses_half_open_range(q, expected):
    out = [float(a) for a in fr.model_euler_from_quat_ned_frd(q)]
    assert all(-PI < a <= PI for a in out), out
    np.testing.assert_allclose(out, expected, atol=1e-12)

@given(unit_quat)
def test_plain_float_quaternion_takes_the_scalar_path_with_the_same_angles(q):
    """A pymavlink ``q`` (four plain floats) is converted with math; an ndarray with numpy:
    the same angles."""
    fast = fr.model_euler_from_quat_ned_frd([float(v) for v in q])
    assert all(type(a) is float for a in fast)
    slow = [float(a) for a in fr.model_euler_from_quat_ned_frd(np.asarray(q))]
    for a, b in zip(fast, slow):
        d = abs(a - b)
        assert min(d, 2 * PI - d) < 1e-12, (fast, slow)     # +-pi may land on either side


@pytest.mark.parametrize("q", [[1.01, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0],
                               [1.0, 0.0, float("nan"), 0.0], (0.5, 0.5, 0.5, float("inf"))])
def test_plain_float_quaternion_is_checked_like_an_array(q):
    for form in (q, np.asarray(q)):
        with pytest.raises(ValueError):
            fr.model_euler_from_quat_ned_frd(form)


@given(unit_quat)
def test_quaternion_round_trip_quat_model_quat(q):
    theta, phi, psi = fr.model_euler_from_quat_ned_frd(q)
    assume(abs(float(theta)) < math.radians(85))
    q2 = fr.quat_ned_frd_from_model(theta, phi, psi)
    assert quat_close(q2, q)
    assert q2[0] >= 0


@given(unit_quat)
def test_quat_from_R_round_trip(q):
    R = fr.R_ned_frd_from_quat(q)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    q2 = fr.quat_from_R(R)
    assert q2[0] >= 0
    assert quat_close(q2, q)
    np.testing.assert_allclose(fr.R_ned_frd_from_quat(q2), R, atol=1e-12)


@pytest.mark.parametrize("R, q", [
    (np.eye(3), [1, 0, 0, 0]),
    (np.diag([1.0, -1.0, -1.0]), [0, 1, 0, 0]),   # pi about x: w = 0, x branch
    (np.diag([-1.0, 1.0, -1.0]), [0, 0, 1, 0]),   # pi about y
    (np.diag([-1.0, -1.0, 1.0]), [0, 0, 0, 1]),   # pi about z
    (Rz(PI / 2), [math.cos(PI / 4), 0, 0, math.sin(PI / 4)]),
    (P, [0, math.sqrt(0.5), math.sqrt(0.5), 0]),  # ENU->NED: pi about (1, 1, 0)/sqrt 2
])
def test_quat_from_R_known(R, q):
    assert quat_close(fr.quat_from_R(R), q, atol=1e-12)


def test_batches_match_scalar_calls():
    th = np.array([0.1, -0.4, 1.3])
    ph = np.array([-2.0, 0.3, 0.0])
    ps = np.array([3.0, -1.0, 0.5])
    G = fr.gamma(th, ph, ps)
    q = fr.quat_ned_frd_from_model(th, ph, ps)
    assert G.shape == (3, 3, 3) and q.shape == (3, 4)
    R = fr.R_ned_frd_from_quat(q)
    assert R.shape == (3, 3, 3)
    np.testing.assert_allclose(fr.quat_from_R(R), q, atol=1e-12)
    euler = fr.model_euler_from_quat_ned_frd(q)
    rates = fr.body_rates_frd_from_model_euler_rates(th, ph, ps, 0.2, -0.1, 0.3)
    for i in range(3):
        np.testing.assert_allclose(G[i], gamma_41(th[i], ph[i], ps[i]), atol=1e-12)
        np.testing.assert_allclose(q[i], fr.quat_ned_frd_from_model(th[i], ph[i], ps[i]), atol=1e-15)
        np.testing.assert_allclose([e[i] for e in euler], [th[i], ph[i], ps[i]], atol=1e-12)
        np.testing.assert_allclose(
            [r[i] for r in rates],
            fr.body_rates_frd_from_model_euler_rates(th[i], ph[i], ps[i], 0.2, -0.1, 0.3),
            atol=1e-15)


def test_scalar_inputs_give_scalar_outputs():
    for out in (fr.mavlink_euler_from_model(0.1, 0.2, 0.3),
                fr.model_euler_from_quat_ned_frd([1.0, 0.0, 0.0, 0.0]),
                fr.body_rates_frd_from_model_euler_rates(0.1, 0.2, 0.3, 1.0, 2.0, 3.0)):
        assert all(np.ndim(a) == 0 for a in out)


# ----------------------------------------------------------------------------- body rates
def test_body_rates_known_values():
    # Pure yaw rate, level: psi_dot > 0 is counter-clockwise seen from above (ENU z up),
    # i.e. negative yawspeed in FRD (z down).
    p, q, r = fr.body_rates_frd_from_model_euler_rates(0.0, 0.0, 0.7, 0.0, 0.0, 0.5)
    np.testing.assert_allclose([p, q, r], [0.0, 0.0, -0.5], atol=1e-15)
    # Model pitch rate > 0 (nose going down) is negative pitchspeed in FRD.
    np.testing.assert_allclose(fr.body_rates_frd_from_model_euler_rates(0, 0, 0, 0.5, 0, 0),
                               [0.0, -0.5, 0.0], atol=1e-15)
    # Model roll rate > 0 (right side going down) is positive rollspeed.
    np.testing.assert_allclose(fr.body_rates_frd_from_model_euler_rates(0, 0, 0, 0, 0.5, 0),
                               [0.5, 0.0, 0.0], atol=1e-15)


@given(pitch, roll, yaw, rate, rate, rate)
@settings(max_examples=60)
def test_body_rates_match_finite_differenced_rotation(theta, phi, psi, thd, phd, psd):
    h = 1e-6

    def angles(t):
        return theta + thd * t, phi + phd * t, psi + psd * t

    # FLU/ENU: skew(omega_flu) = Gamma^T dGamma/dt
    dG = (gamma_41(*angles(h)) - gamma_41(*angles(-h))) / (2 * h)
    omega_flu = vee(gamma_41(theta, phi, psi).T @ dG)
    # FRD/NED: skew(omega_frd) = R^T dR/dt with R from the MAVLink quaternion
    R = lambda t: fr.R_ned_frd_from_quat(fr.quat_ned_frd_from_model(*angles(t)))  # noqa: E731
    omega_frd = vee(R(0.0).T @ (R(h) - R(-h)) / (2 * h))
    pqr = np.array(fr.body_rates_frd_from_model_euler_rates(theta, phi, psi, thd, phd, psd))
    np.testing.assert_allclose(pqr, omega_frd, atol=1e-5)
    np.testing.assert_allclose(pqr, D @ omega_flu, atol=1e-5)


@given(pitch, roll, yaw, rate, rate, rate)
def test_body_rates_round_trip_from_euler_rates(theta, phi, psi, thd, phd, psd):
    pqr = fr.body_rates_frd_from_model_euler_rates(theta, phi, psi, thd, phd, psd)
    back = fr.model_euler_rates_from_body_rates_frd(theta, phi, psi, *pqr)
    np.testing.assert_allclose(back, [thd, phd, psd], atol=1e-9)


@given(pitch, roll, yaw, rate, rate, rate)
def test_body_rates_round_trip_from_body_rates(theta, phi, psi, p, q, r):
    rates = fr.model_euler_rates_from_body_rates_frd(theta, phi, psi, p, q, r)
    back = fr.body_rates_frd_from_model_euler_rates(theta, phi, psi, *rates)
    np.testing.assert_allclose(back, [p, q, r], atol=1e-9)


def test_euler_rates_raise_at_gimbal_lock():
    with pytest.raises(ValueError, match="gimbal"):
        fr.model_euler_rates_from_body_rates_frd(PI / 2, 0.0, 0.0, 0.1, 0.2, 0.3)


# ----------------------------------------------------------------------------- validation
BAD = [math.nan, math.inf, -math.inf]
CALLS = {
    "enu_to_ned": lambda x: fr.enu_to_ned([1.0, x, 0.0]),
    "ned_to_enu": lambda x: fr.ned_to_enu([[1.0, 2.0, 3.0], [x, 0.0, 0.0]]),
    "flu_to_frd": lambda x: fr.flu_to_frd([x, 0.0, 0.0]),
    "frd_to_flu": lambda x: fr.frd_to_flu([0.0, 0.0, x]),
    "wrap_pi": lambda x: fr.wrap_pi(x),
    "unwrap_prev": lambda x: fr.unwrap(x, 0.0),
    "unwrap_new": lambda x: fr.unwrap(0.0, x),
    "shortest_angle": lambda x: fr.shortest_angle(0.0, x),
    "gamma": lambda x: fr.gamma(0.0, x, 0.0),
    "mavlink_euler_from_model": lambda x: fr.mavlink_euler_from_model(x, 0.0, 0.0),
    "model_euler_from_mavlink": lambda x: fr.model_euler_from_mavlink(0.0, 0.0, x),
    "quat_ned_frd_from_model": lambda x: fr.quat_ned_frd_from_model(0.0, 0.0, x),
    "model_euler_from_quat_ned_frd": lambda x: fr.model_euler_from_quat_ned_frd([1.0, 0, 0, x]),
    "R_ned_frd_from_quat": lambda x: fr.R_ned_frd_from_quat([1.0, x, 0.0, 0.0]),
    "quat_from_R": lambda x: fr.quat_from_R([[1.0, 0, 0], [0, 1.0, x], [0, 0, 1.0]]),
    "body_rates_frd": lambda x: fr.body_rates_frd_from_model_euler_rates(0, 0, 0, 0, x, 0),
    "euler_rates": lambda x: fr.model_euler_rates_from_body_rates_frd(0, 0, 0, 0, 0, x),
}


@pytest.mark.parametrize("bad", BAD, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name", sorted(CALLS))
def test_non_finite_inputs_raise(name, bad):
    CALLS[name](0.0)  # the same call with a finite value is accepted
    with pytest.raises(ValueError, match="finite"):
        CALLS[name](bad)


@pytest.mark.parametrize("func", [fr.enu_to_ned, fr.ned_to_enu, fr.flu_to_frd, fr.frd_to_flu])
@pytest.mark.parametrize("shape", [(), (2,), (4,), (3, 2), (2, 3, 3), (0,)])
def test_vector_wrong_shape_raises(func, shape):
    with pytest.raises(ValueError, match="shape"):
        func(np.zeros(shape))


@pytest.mark.parametrize("func", [fr.R_ned_frd_from_quat, fr.model_euler_from_quat_ned_frd])
@pytest.mark.parametrize("shape", [(3,), (5,), (4, 4, 1), ()])
def test_quaternion_wrong_shape_raises(func, shape):
    with pytest.raises(ValueError, match="shape"):
        func(np.ones(shape))


@pytest.mark.parametrize("func", [fr.R_ned_frd_from_quat, fr.model_euler_from_quat_ned_frd])
@pytest.mark.parametrize("q", [[1.01, 0, 0, 0], [0, 0, 0, 0], [0.5, 0.5, 0.5, 0.4],
                               [[1, 0, 0, 0], [0.9, 0, 0, 0]]])
def test_non_unit_quaternion_raises(func, q):
    with pytest.raises(ValueError, match="unit"):
        func(q)


def test_nearly_unit_quaternion_is_accepted_and_normalised():
    R = fr.R_ned_frd_from_quat([1.0005, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("R", [np.diag([1.0, 1.0, -1.0]), 1.1 * np.eye(3), np.ones((3, 3))])
def test_quat_from_R_rejects_non_rotations(R):
    with pytest.raises(ValueError, match="rotation"):
        fr.quat_from_R(R)


@pytest.mark.parametrize("shape", [(3,), (4, 4), (3, 3, 3, 3)])
def test_quat_from_R_wrong_shape_raises(shape):
    with pytest.raises(ValueError, match="shape"):
        fr.quat_from_R(np.zeros(shape))


def test_angle_arguments_must_broadcast():
    with pytest.raises(ValueError, match="broadcast"):
        fr.gamma(np.zeros(2), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="1-D"):
        fr.mavlink_euler_from_model(np.zeros((2, 2)), 0.0, 0.0)
    with pytest.raises(ValueError, match="numeric"):
        fr.wrap_pi("north")


@given(yaw, rate)
def test_mavlink_yaw_rate_is_the_derivative_of_the_mavlink_yaw(psi, psd):
    h = 1e-6
    _, _, y1 = fr.mavlink_euler_from_model(0.0, 0.0, psi + psd * h)
    _, _, y0 = fr.mavlink_euler_from_model(0.0, 0.0, psi - psd * h)
    assert float(fr.mavlink_yaw_rate_from_model(psd)) == pytest.approx(
        float(fr.shortest_angle(y1, y0)) / (2 * h), abs=1e-5)
    np.testing.assert_allclose(fr.mavlink_yaw_rate_from_model(np.array([psd, -psd])), [-psd, psd])
    with pytest.raises(ValueError):
        fr.mavlink_yaw_rate_from_model(math.nan)
