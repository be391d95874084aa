import numpy as np

from gs_core.model import rk4_step
from gs_core.params import Params
from mavbridge import frames
from mavbridge.failsafe import Failsafe
from mavbridge.setpoint import SetpointMapping


def _u_from_setpoint(sp, hover, g):
    """What an ideal autopilot does with a level setpoint: u1 = g thrust / hover."""
    return np.array([g * sp.thrust / hover, 0.0, 0.0, 0.0])


def test_failsafe_descends_slowly_level_and_detects_touchdown_by_dead_reckoning():
    p = Params()
    x = np.zeros(12)
    x[2], x[8], x[5] = 6.0, 1.0, 0.7  # climbing at 1 m/s when telemetry is lost
    fs = Failsafe("test", x.copy(), ground_z=0.0, mapping=SetpointMapping(hover_thrust=0.5, g=p.g),
                  dt=0.01, descent_rate=0.5)
    vz = []
    for k in range(4000):
        sp = fs.step(None, None, False)
        roll, pitch, yaw = sp.euler
        assert abs(roll) < 1e-12 and abs(pitch) < 1e-12
        assert abs(frames.wrap_pi(yaw - frames.mavlink_euler_from_model(0, 0, 0.7)[2])) < 1e-9
        u = _u_from_setpoint(sp, 0.5, p.g)
        for _ in range(10):
            x = rk4_step(x, u, p, 0.001)
            if x[2] < 0:  # the ground
                x[2], x[8] = 0.0, 0.0
        vz.append(x[8])
        if fs.touchdown:
            break
    assert fs.touchdown == "dead-reckoned height 1 m below ground"
    assert x[2] == 0.0
    assert min(vz) > -0.7  # never faster than ~the descent rate
    assert np.median(vz[300:1000]) < -0.4  # really descending at ~0.5 m/s


def test_failsafe_uses_returning_telemetry_and_the_vehicles_landed_state():
    fs = Failsafe("t", np.zeros(12), ground_z=0.0, mapping=SetpointMapping(), dt=0.01)
    for _ in range(60):  # at rest on the ground for 0.6 s
        sp = fs.step(np.zeros(3), np.zeros(3), False)
    assert fs.touchdown == "telemetry at rest on the ground" and sp.thrust == 0.0
    fs2 = Failsafe("t", np.zeros(12), ground_z=0.0, mapping=SetpointMapping(), dt=0.01)
    fs2.step(None, None, True)
    assert fs2.touchdown == "vehicle reports on ground"
