"""MAVSDK-Python 4.x client flight against ``gsq vehicle`` (run as a subprocess by
test_real_peers.py, so that MAVSDK's C++ library and threads stay out of pytest).

Usage: python mavsdk_flight.py PORT   (MAVSDK listens on udpin://127.0.0.1:PORT, the vehicle
sends there with --connect udpout:127.0.0.1:PORT). Prints one JSON object.
"""
import asyncio
import json
import sys
import time

from mavsdk.asyncio import Mavsdk, Configuration, ComponentType
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, Attitude

async def main(port):
    out = {"log": []}
    def log(*a):
        out["log"].append(" ".join(str(x) for x in a))
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10.0)
        out["found"] = system is not None
        if system is None:
            return out
        out["connected"] = await system.is_connected()
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        latest = {}
        async def watch(name, gen, f):
            async for v in gen:
                latest[name] = f(v)
                latest[name + "_n"] = latest.get(name + "_n", 0) + 1
        tasks = [asyncio.create_task(watch("pos", tel.subscribe_position(), lambda p: p.relative_altitude_m)),
                 asyncio.create_task(watch("att", tel.subscribe_attitude_euler(), lambda a: (a.roll_deg, a.pitch_deg, a.yaw_deg))),
                 asyncio.create_task(watch("armed", tel.subscribe_armed(), bool)),
                 asyncio.create_task(watch("mode", tel.subscribe_flight_mode(), str))]
        await asyncio.sleep(1.5)
        log("before", latest)
        out["telemetry"] = {"pos_n": latest.get("pos_n", 0), "att_n": latest.get("att_n", 0)}
        await act.arm()
        await asyncio.sleep(0.5)
        out["armed"] = latest.get("armed")
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await off.start()
        await asyncio.sleep(0.5)
        out["mode_offboard"] = latest.get("mode")
        out["alt_start"] = latest.get("pos")
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.62))   # +0.24 g for 1 s
        await asyncio.sleep(1.0)
        await off.set_attitude(Attitude(3.0, 0.0, 0.0, 0.38))   # -0.24 g for 1 s, roll 3 deg
        await asyncio.sleep(1.0)
        await off.set_attitude(Attitude(3.0, 0.0, 0.0, 0.5))    # hover thrust: hold
        await asyncio.sleep(0.8)
        out["alt_climb"] = latest.get("pos")
        out["att_hold"] = latest.get("att")
        alts = []
        for _ in range(10):
            await asyncio.sleep(0.1)
            alts.append(latest.get("pos"))
        out["alts_hold"] = alts
        out["still_offboard"] = latest.get("mode")
        await off.stop()
        await asyncio.sleep(0.3)
        out["mode_after_stop"] = latest.get("mode")
        await act.land()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 15 and latest.get("armed"):
            await asyncio.sleep(0.2)
        out["landed_alt"] = latest.get("pos")
        out["disarmed"] = not latest.get("armed")
        for t in tasks:
            t.cancel()
    return out

if __name__ == "__main__":
    print(json.dumps(asyncio.run(main(int(sys.argv[1])))))
