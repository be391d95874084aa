"""MAVLink 2 whatever is imported first: fresh interpreters import modules in a given order,
then frame a HEARTBEAT through a pymavlink connection opened without a dialect (so framed by
``mavutil``'s own dialect choice) and send it over real UDP on 127.0.0.1; byte 0 of the
datagram is the frame's magic (MAVLink 2: 0xFD, MAVLink 1: 0xFE).

Before :mod:`mavwire` re-selected the dialect, the first two orders framed MAVLink 1:
``sim.vehicle.link`` imports ``pymavlink.mavutil`` before its project imports, and
``dronecan`` imports it through its MAVLink CAN driver.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

MAGIC_V2, MAGIC_V1 = 0xFD, 0xFE

#: the child: import in order, then one HEARTBEAT over a pymavlink udpout connection
_CHILD = r"""
import importlib, json, os, socket, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
from pymavlink import mavutil
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx.bind(("127.0.0.1", 0))
rx.settimeout(5.0)
conn = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % rx.getsockname()[1], source_system=1)
conn.mav.heartbeat_send(18, 8, 0, 0, 4)
data = rx.recv(512)
conn.close()
rx.close()
out = {"magic": data[0], "mavutil": mavutil.mavlink.WIRE_PROTOCOL_VERSION,
       "env": os.environ.get("MAVLINK20")}
bridge = sys.modules.get("mavbridge.link")
if bridge is not None:
    out["bridge"] = bridge.mavlink.WIRE_PROTOCOL_VERSION
print(json.dumps(out))
"""


def _first_frame(*modules: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}  # as a fresh shell has it
    r = subprocess.run([sys.executable, "-c", _CHILD, *modules], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("order", [
    ("sim.vehicle.link",),
    ("dronecan", "mavwire"),
    ("pymavlink.mavutil", "mavbridge.link"),
], ids=lambda o: "-then-".join(o))
def test_mavlink2_on_the_wire_whatever_comes_first(order):
    out = _first_frame(*order)
    assert out["magic"] == MAGIC_V2, f"{order}: magic {out['magic']:#x} (MAVLink 1 is {MAGIC_V1:#x})"
    assert out["mavutil"] == "2.0"
    assert out.get("bridge", "2.0") == "2.0"  # the bridge's own `mavlink` module, too


def test_without_mavwire_pymavlink_frames_mavlink1():
    """The control: the child's environment really starts without MAVLINK20, so the orders
    above check mavwire and not an inherited variable."""
    out = _first_frame("pymavlink.mavutil")
    assert out["env"] is None
    assert out["magic"] == MAGIC_V1
