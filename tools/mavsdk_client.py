"""A MAVSDK offboard client that answers each position sample with an attitude setpoint.

The reference for the wire-latency benchmark (``gsq bench --only latency``, docs/benchmarks.md):
what a MAVSDK user writes to fly attitude offboard as fast as MAVSDK allows. Run as its own
process (MAVSDK's C++ library and threads stay out of the caller)::

    python -m tools.mavsdk_client --port PORT --hover 10 --json out.json

MAVSDK 4.x (the ``test`` extra pins it) listens on ``udpin://127.0.0.1:PORT``; the vehicle
sends there (``gsq vehicle --connect udpout:127.0.0.1:PORT``). The flight: wait for the
autopilot, request LOCAL_POSITION_NED at ``--rate`` Hz (what ``gsq fly`` requests), arm, start
offboard attitude, climb to ``--height`` m, hover ``--hover`` s, descend, land and disarm
(``Action.land`` once low). Every position sample (``Telemetry.subscribe_position_velocity_ned``)
is answered at once with ``Offboard.set_attitude``: level at yaw 0 with the thrust of a small
altitude PD loop around ``--hover-thrust`` (so the vehicle really flies, as under ``gsq fly``).

``--api callback`` (default): MAVSDK's synchronous plugins; the setpoint is sent from the
telemetry callback, on MAVSDK's own callback thread: the shortest path MAVSDK offers.
``--api asyncio``: ``mavsdk.asyncio`` (``TelemetryAsync``, ``OffboardAsync``): each sample
travels to the event loop (``call_soon_threadsafe``) and each setpoint to an executor thread,
as in MAVSDK's asyncio examples.

Prints, and writes with ``--json``: samples answered, setpoints refused, phases reached,
``ok``. Exit 0 when the flight completed (landed and disarmed), 1 otherwise. Every wait is
bounded; ``--timeout`` bounds the whole run.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

__all__ = ["main", "Pilot"]


class Pilot:
    """The flight plan and the altitude PD loop (pure; fed NED down position and velocity).

    Phases: ``climb`` to ``height`` at ``climb_rate``, ``hover`` for ``hover_s``, ``descend`` at
    ``descent_rate`` to the ground, ``done``. The thrust tracks a moving altitude reference.
    """

    KP, KD = 0.12, 0.18   # thrust per m, per m/s of error (hover thrust 0.5 ~ 1 g)

    def __init__(self, *, height: float, hover_s: float, hover_thrust: float,
                 climb_rate: float = 1.0, descent_rate: float = 0.5) -> None:
        self.height, self.hover_s, self.hover = height, hover_s, hover_thrust
        self.climb_rate, self.descent_rate = climb_rate, descent_rate
        self.t0 = None
        self.ground_down = None
        self.phase = "climb"

    def _ref(self, t: float) -> tuple[float, float]:
        """Altitude above the start (m) and its rate (m/s) at plan time ``t``."""
        t_climb = self.height / self.climb_rate
        t_desc = self.height / self.descent_rate
        if t < t_climb:
            self.phase = "climb"
            return self.climb_rate * t, self.climb_rate
        if t < t_climb + self.hover_s:
            self.phase = "hover"
            return self.height, 0.0
        td = t - t_climb - self.hover_s
        if td < t_desc + 1.0:
            self.phase = "descend"
            return max(self.height - self.descent_rate * td, -0.3), -self.descent_rate
        self.phase = "done"
        return -0.3, 0.0

    def thrust(self, t: float, down: float, v_down: float) -> float:
        if self.t0 is None:
            self.t0, self.ground_down = t, down
        h_ref, v_ref = self._ref(t - self.t0)
        h, v = self.ground_down - down, -v_down
        u = self.hover + self.KP * (h_ref - h) + self.KD * (v_ref - v)
        return min(max(u, 0.1), 0.9)

    def altitude(self, down: float) -> float:
        return 0.0 if self.ground_down is None else self.ground_down - down


def _finite(*vals) -> bool:
    return all(math.isfinite(v) for v in vals)


def run_callback(args, out: dict, log) -> bool:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.telemetry import Telemetry

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpin://127.0.0.1:{args.port}")
        system = m.first_autopilot(timeout_s=args.connect_timeout)
        if system is None:
            log("no autopilot found")
            return False
        tel, off, act = Telemetry(system), Offboard(system), Action(system)
        pilot = Pilot(height=args.height, hover_s=args.hover, hover_thrust=args.hover_thrust)
        state = {"armed": False, "answered": 0, "refused": 0, "alt": 0.0, "max_alt": 0.0,
                     "fly": False}
        lock = threading.Lock()
        att = Attitude(0.0, 0.0, 0.0, 0.0)

        def on_armed(armed, _ud):
            state["armed"] = bool(armed)

        def on_pv(pv, _ud):  # MAVSDK's callback thread: answer at once
            p, v = pv.position, pv.velocity
            if not _finite(p.down_m, v.down_m_s):
                return
            with lock:
                if state["fly"]:
                    att.thrust_value = pilot.thrust(time.monotonic(), p.down_m, v.down_m_s)
                    state["alt"] = pilot.altitude(p.down_m)
                    state["max_alt"] = max(state["max_alt"], state["alt"])
                else:
                    att.thrust_value = 0.0
            try:
                off.set_attitude(att)
                state["answered"] += 1
            except Exception:  # an OffboardError: counted, never fatal in the callback
                state["refused"] += 1

        tel.subscribe_armed(on_armed)
        try:
            tel.set_rate_position_velocity_ned(args.rate)
        except Exception as e:  # the stream's default rate then
            log(f"set_rate_position_velocity_ned: {e}")
        tel.subscribe_position_velocity_ned(on_pv)
        off.set_attitude(att)
        t_end = time.monotonic() + args.connect_timeout
        while state["answered"] < 5 and time.monotonic() < t_end:
            time.sleep(0.02)
        out["phases"].append("telemetry")
        act.arm()
        out["phases"].append("armed")
        off.start()
        out["phases"].append("offboard")
        with lock:
            state["fly"] = True
        t_end = time.monotonic() + args.timeout
        while time.monotonic() < t_end:
            time.sleep(0.05)
            if pilot.phase == "done" or (pilot.phase == "descend" and state["alt"] < 0.05):
                break
        out["phases"].append(pilot.phase)
        try:
            act.land()   # the autopilot finishes the landing and disarms
        except Exception as e:
            log(f"land: {e}")
        t_end = time.monotonic() + 15.0
        while state["armed"] and time.monotonic() < t_end:
            time.sleep(0.05)
        out["answered"], out["refused"] = state["answered"], state["refused"]
        out["max_alt"] = round(state["max_alt"], 3)
        out["disarmed"] = not state["armed"]
        return out["disarmed"] and pilot.phase in ("descend", "done")
    finally:
        m.destroy()


def run_asyncio(args, out: dict, log) -> bool:
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async def main() -> bool:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{args.port}")
            system = await m.first_autopilot(timeout_s=args.connect_timeout)
            if system is None:
                log("no autopilot found")
                return False
            tel, off, act = TelemetryAsync(system), OffboardAsync(system), ActionAsync(system)
            pilot = Pilot(height=args.height, hover_s=args.hover, hover_thrust=args.hover_thrust)
            state = {"armed": False, "answered": 0, "refused": 0, "alt": 0.0, "max_alt": 0.0,
                     "fly": False}

            async def armed():
                async for a in tel.subscribe_armed():
                    state["armed"] = bool(a)

            async def answer():
                async for pv in tel.subscribe_position_velocity_ned():
                    p, v = pv.position, pv.velocity
                    if not _finite(p.down_m, v.down_m_s):
                        continue
                    thrust = 0.0
                    if state["fly"]:
                        thrust = pilot.thrust(time.monotonic(), p.down_m, v.down_m_s)
                        state["alt"] = pilot.altitude(p.down_m)
                        state["max_alt"] = max(state["max_alt"], state["alt"])
                    try:
                        await off.set_attitude(Attitude(0.0, 0.0, 0.0, thrust))
                        state["answered"] += 1
                    except Exception:
                        state["refused"] += 1

            tasks = [asyncio.create_task(armed()), asyncio.create_task(answer())]
            try:
                try:
                    await tel.set_rate_position_velocity_ned(args.rate)
                except Exception as e:
                    log(f"set_rate_position_velocity_ned: {e}")
                await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
                t_end = time.monotonic() + args.connect_timeout
                while state["answered"] < 5 and time.monotonic() < t_end:
                    await asyncio.sleep(0.02)
                out["phases"].append("telemetry")
                await act.arm()
                out["phases"].append("armed")
                await off.start()
                out["phases"].append("offboard")
                state["fly"] = True
                t_end = time.monotonic() + args.timeout
                while time.monotonic() < t_end:
                    await asyncio.sleep(0.05)
                    if pilot.phase == "done" or (pilot.phase == "descend" and state["alt"] < 0.05):
                        break
                out["phases"].append(pilot.phase)
                try:
                    await act.land()
                except Exception as e:
                    log(f"land: {e}")
                t_end = time.monotonic() + 15.0
                while state["armed"] and time.monotonic() < t_end:
                    await asyncio.sleep(0.05)
            finally:
                for t in tasks:
                    t.cancel()
            out["answered"], out["refused"] = state["answered"], state["refused"]
            out["max_alt"] = round(state["max_alt"], 3)
            out["disarmed"] = not state["armed"]
            return out["disarmed"] and pilot.phase in ("descend", "done")

    return asyncio.run(asyncio.wait_for(main(), args.timeout + 60.0))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.mavsdk_client", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=int, required=True,
                   help="MAVSDK listens on udpin://127.0.0.1:PORT (the vehicle's udpout)")
    p.add_argument("--api", choices=("callback", "asyncio"), default="callback")
    p.add_argument("--hover", type=float, default=10.0, help="hover time, s (default 10)")
    p.add_argument("--height", type=float, default=1.0, help="hover height, m (default 1)")
    p.add_argument("--hover-thrust", type=float, default=0.5, help="the vehicle's hover thrust")
    p.add_argument("--rate", type=float, default=50.0, help="position stream rate, Hz (50)")
    p.add_argument("--connect-timeout", type=float, default=15.0)
    p.add_argument("--timeout", type=float, default=60.0, help="longest flight, s")
    p.add_argument("--json", help="write the result here")
    args = p.parse_args(argv)
    out = {"api": args.api, "phases": [], "log": []}

    def log(text):
        out["log"].append(text)
        print(f"mavsdk_client: {text}", file=sys.stderr, flush=True)

    t0 = time.monotonic()
    try:
        ok = (run_callback if args.api == "callback" else run_asyncio)(args, out, log)
    except Exception as e:  # MAVSDK errors (arm refused, offboard refused, ...)
        log(f"{type(e).__name__}: {e}")
        ok = False
    out["ok"] = bool(ok)
    out["wall_s"] = time.monotonic() - t0
    text = json.dumps(out)
    print(text, flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
