"""``gsq hil``: the core as firmware, flying the simulated vehicle through a CAN bus.

The firmware process: a gain table (``--table``, or designed from the scenario/controller
options of ``gsq simulate``), a fixed-step loop on the monotonic clock (100 Hz; it sleeps in
select() on the MAVLink socket taking telemetry as it comes and spins the last millisecond),
``Controller.step`` on position/yaw telemetry (by default the compiled C step of gs_cstep, the
firmware's own source, where it was built: ``--step-backend``), u mapped to four rotor forces by inverting (4.3)
(:class:`gs_core.mixer.Mixer`), normalised commands sent as DroneCAN
``uavcan.equipment.esc.RawCommand`` on the CAN bus (:mod:`mavwire.can_bus`). It flies a
take-off / mission / landing plan (:func:`gs_core.flight_plan.flight_plan`) and stops the motors.

Run the vehicle in motor-input mode first::

    gsq vehicle --motor-input udp_multicast --connect udpin:127.0.0.1:14540
    gsq hil --can udp_multicast --connect udpout:127.0.0.1:14540 --scenario helix \\
        --set duration=20 --set turns=1 --set yaw_turns=2 --report

Exit codes: 0 the plan was flown, 3 telemetry went stale (motors stopped), 1 the flight
diverged (the estimate more than --max-error from the reference, or the core refused its step:
motors stopped), 2 a user error. The decisions are gs_core.loop's, as in gsq fly. See docs/hil.md.
"""
from __future__ import annotations

import argparse
import json
import math
import select
import sys
import time

#: the loop busy-waits this long before each step (select() wakes late under load)
SPIN_S = 0.001


def register(sub) -> None:
    from gs_core.flight_plan import RUN_ACCEL
    from gs_core.step_shaping import STEP_ACCEL
    from tools.cmd_fly import RUN_ACCEL_HELP, STEP_ACCEL_HELP
    from tools.cmd_simulate import add_controller_options, add_scenario_options

    p = sub.add_parser("hil", help="run the core as firmware: motor commands on a CAN bus",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_options(p)
    add_controller_options(p, feedback=False)
    from tools.step_backend import add_step_backend_option

    add_step_backend_option(p)
    g = p.add_argument_group("HIL")
    g.add_argument("--can", default="udp_multicast", metavar="SPEC",
                   help="CAN bus for the motor commands (default udp_multicast: loopback only)")
    g.add_argument("--connect", default="udpout:127.0.0.1:14540", metavar="URL",
                   help="MAVLink to the vehicle's telemetry (default udpout:127.0.0.1:14540)")
    g.add_argument("--rate", type=float, default=100.0, dest="rate_hz",
                   help="control rate, Hz (must be 1 / the table's dt; default 100)")
    g.add_argument("--telemetry-hz", type=float, default=100.0,
                   help="LOCAL_POSITION_NED / ATTITUDE rate requested from the vehicle")
    g.add_argument("--f-max", type=float, metavar="N",
                   help="rotor force at full command, N (default m g); same as the vehicle's")
    g.add_argument("--core-limits", choices=("mixer", "table"), default="mixer",
                   help="core saturation: the mixer's authority at hover (default), or the table's")
    g.add_argument("--node-id", type=int, default=10, help="our DroneCAN node id (default 10)")
    g.add_argument("--stale-timeout", type=float, default=0.5,
                   help="telemetry older than this stops the flight, s (default 0.5)")
    g.add_argument("--max-error", type=float, default=5.0, metavar="M",
                   help="telemetry this far from the reference ends the flight as diverged "
                        "(motors stopped, exit 1), m (default 5)")
    g.add_argument("--connect-timeout", type=float, default=15.0)
    g.add_argument("--climb-rate", type=float, default=1.0)
    g.add_argument("--descent-rate", type=float, default=0.5)
    g.add_argument("--run-accel", type=float, default=RUN_ACCEL, metavar="M_S2", help=RUN_ACCEL_HELP)
    g.add_argument("--step-accel", type=float, default=STEP_ACCEL, metavar="M_S2", help=STEP_ACCEL_HELP)
    g = p.add_argument_group("faults (seeded)")
    g.add_argument("--drop-motor", type=float, default=0.0, metavar="P",
                   help="drop this fraction of the motor commands")
    g.add_argument("--late-motor", type=float, default=0.0, metavar="S",
                   help="hold every motor command this long before sending it")
    g.add_argument("--seed", type=int, default=0)
    g = p.add_argument_group("output")
    g.add_argument("--report", action="store_true",
                   help="print the loop's achieved rate, jitter and end-to-end latency")
    g.add_argument("--json", metavar="PATH", help="write the metrics as JSON")
    p.set_defaults(func=run)


def _pct(v, q):
    import numpy as np

    return float(np.percentile(v, q)) if len(v) else float("nan")


def core_limits(table_limits, mixer):
    """The core's saturation inside what the rotors deliver at hover (docs/hil.md)."""
    from gs_core.config import Limits

    a = mixer.authority()
    u1_max = min(table_limits.u1_max, 4.0 * mixer.f_max / mixer.params.m)
    ang = tuple(min(t, x) for t, x in zip(table_limits.u_ang_max, a))
    return Limits(u1_min=table_limits.u1_min, u1_max=u1_max, u_ang_max=ang)


class Firmware:
    """The fixed-step loop (module docstring). ``run()`` returns the metrics dict."""

    def __init__(self, args, ctl, mission, link, bus, mixer, echo=print) -> None:
        import numpy as np

        from mavwire.can_bus import MotorCommandSender
        from mavbridge.telemetry import Telemetry

        self.args, self.ctl, self.mission, self.link, self.bus = args, ctl, mission, link, bus
        self.mixer = mixer
        self.echo = echo
        self.telem = Telemetry()
        self.sender = MotorCommandSender(bus, node_id=args.node_id)
        self.rng = np.random.default_rng(args.seed)
        self.dt = 1.0 / args.rate_hz
        self.late: list = []       # (release time, throttles, arrival of the sample or nan)
        self.stop = ""
        self.jitter_us: list[float] = []
        self.latency_us: list[float] = []
        self.step_times: list[float] = []
        self.errors: list[float] = []
        self.frames = {"sent": 0, "dropped": 0, "delayed": 0}
        self.saturated = 0
        self.outcome = "not started"

    # -- I/O -------------------------------------------------------------------
    def _drain(self) -> None:
        for rx in self.link.poll():
            self.telem.update(rx)

    def _wait(self, timeout: float) -> None:
        fds = []
        port = getattr(self.link.conn, "port", None)
        if port is not None and hasattr(port, "fileno"):
            fds.append(port)
        if timeout <= 0:
            return
        if fds:
            try:
                select.select(fds, [], [], timeout)
                return
            except (OSError, ValueError):
                pass
        time.sleep(min(timeout, 0.001))

    def _send_due(self, now: float) -> None:
        while self.late and self.late[0][0] <= now:
            _, c, t_meas = self.late.pop(0)
            self._send(c, t_meas)

    def _send(self, c, t_meas: float) -> None:
        self.sender.send(c)
        self.frames["sent"] += 1
        if not math.isnan(t_meas):
            self.latency_us.append((time.monotonic() - t_meas) * 1e6)

    def _motor(self, c, t_meas: float) -> None:
        a = self.args
        if a.drop_motor > 0 and self.rng.random() < a.drop_motor:
            self.frames["dropped"] += 1
            return
        if a.late_motor > 0:
            self.frames["delayed"] += 1
            self.late.append((time.monotonic() + a.late_motor, c, t_meas))
            self._send_due(time.monotonic())
            return
        self._send(c, t_meas)

    def _stop_motors(self, seconds: float = 0.3) -> None:
        self.late.clear()
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.sender.stop()
            time.sleep(self.dt)

    # -- phases ----------------------------------------------------------------
    def connect(self) -> None:
        from mavbridge.link import mavlink
        from mavbridge.telemetry import acquire

        a = self.args
        streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: a.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE: a.telemetry_hz}
        try:
            acquire(self.link, self.telem, streams, timeout=a.connect_timeout)
        except TimeoutError as e:
            raise RuntimeError(str(e)) from None
        # give the requested rate a moment to take effect
        t1 = time.monotonic() + 0.3
        while time.monotonic() < t1:
            self._wait(0.02)
            self._drain()

    def run(self) -> dict:
        import numpy as np

        from gs_core.flight_plan import flight_plan

        a, ctl, dt = self.args, self.ctl, self.dt
        t_wall0 = time.monotonic()
        self.connect()
        plan = flight_plan(self.mission, self.telem.pos.copy(), float(self.telem.euler[2]),
                           climb_rate=a.climb_rate, descent_rate=a.descent_rate, run_accel=a.run_accel,
                           step_accel=a.step_accel)
        m0 = plan.leg_start("mission")
        m1 = m0 + self.mission.duration
        k = 0
        self.echo(f"gsq hil: connected; flying a {plan.duration:.1f} s plan "
                  f"(mission {m0:.1f}..{m1:.1f} s) at {a.rate_hz:g} Hz, motor commands on {a.can}")
        from gs_core.loop import ControlLoop, LoopBounds

        # the one control loop (gs_core.loop): step on a sample's arrival, predict when it is late,
        # stop the motors on stale telemetry, a refused step or an estimate beyond --max-error
        loop = ControlLoop(ctl, LoopBounds(stale_timeout=a.stale_timeout, max_track_error=a.max_error))
        loop.offer(self.telem.measurement(), time.monotonic())
        t0 = None
        self.outcome = "flown"
        while True:
            # ---- wait for the next tick: select() on the socket, spin the last ms ---------
            while True:
                now = time.monotonic()
                self._send_due(now)
                if loop.due(now) or self.stop:
                    break
                nt = loop.next_t
                wait = (nt - 0.5 * dt if loop.pending else nt + 0.5 * dt) - now - SPIN_S
                if self.late:
                    wait = min(wait, self.late[0][0] - now)
                if now - self.telem.pos_mono > a.stale_timeout:
                    break
                if wait > 0:
                    self._wait(min(wait, 0.05))
                for rx in self.link.poll():
                    if self.telem.update(rx) == "position":
                        loop.offer(self.telem.measurement(), rx.t_mono)
            now = time.monotonic()
            self.link.heartbeat(now)
            if self.stop:
                self.outcome = f"stopped ({self.stop})"
                break
            if now - self.telem.pos_mono > a.stale_timeout:
                self.outcome = f"telemetry stale for more than {a.stale_timeout:g} s"
                break
            slot = loop.slot(now)
            t0 = slot if t0 is None else t0
            t = slot - t0
            if t > plan.duration:
                break
            self.jitter_us.append((now - slot) * 1e6)
            self.step_times.append(now)
            r = plan.output(t)
            tick = loop.tick(now, r)
            if tick.kind == "stale":
                self.outcome = f"telemetry stale for more than {a.stale_timeout:g} s"
                break
            if tick.kind == "diverged":
                self.outcome = f"diverged ({tick.reason} at t = {t:.2f} s)"
                break
            if tick.kind == "refused":
                self.outcome = f"diverged (the core refused its step at t = {t:.2f} s: {tick.reason})"
                break
            mix = self.mixer.mix(tick.u)
            if mix.saturated:
                self.saturated += 1
            c = self.mixer.throttle(mix.forces)
            new = tick.y is not None
            self._motor(c, self.telem.pos_mono if new else math.nan)
            if new and m0 <= t <= m1:
                self.errors.append(float(np.linalg.norm(tick.y[:3] - r[:3])))
            k += 1
        self._stop_motors()
        wall = time.monotonic() - t_wall0
        return self.metrics(k, wall)

    def metrics(self, steps: int, wall: float) -> dict:
        import numpy as np

        st = np.array(self.step_times)
        rate = (len(st) - 1) / (st[-1] - st[0]) if len(st) > 1 else float("nan")
        jit = np.abs(np.array(self.jitter_us))
        per = np.abs(np.diff(st) * 1e6 - 1e6 * self.dt) if len(st) > 1 else np.array([])
        e = np.array(self.errors)
        return {
            "outcome": self.outcome, "steps": steps, "wall_s": wall,
            "rate_hz_target": self.args.rate_hz, "rate_hz_achieved": float(rate),
            "start_jitter_us_median": _pct(jit, 50), "start_jitter_us_p99": _pct(jit, 99),
            "start_jitter_us_max": float(jit.max()) if len(jit) else float("nan"),
            "period_jitter_us_median": _pct(per, 50), "period_jitter_us_p99": _pct(per, 99),
            "latency_us_median": _pct(self.latency_us, 50),
            "latency_us_p99": _pct(self.latency_us, 99),
            "latency_samples": len(self.latency_us),
            "motor_frames": dict(self.frames), "mixer_saturated_steps": self.saturated,
            "mission_rmse_m": float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan"),
            "mission_max_err_m": float(e.max()) if len(e) else float("nan"),
            "mission_samples": int(len(e)),
            "switches": int(self.ctl.switches),
            "faults": {"drop_motor": self.args.drop_motor, "late_motor": self.args.late_motor,
                       "seed": self.args.seed},
            "step_backend": getattr(self.ctl, "backend", "numpy"),
            "can": self.args.can, "core_limits": {
                "u1_min": self.ctl.limits.u1_min, "u1_max": self.ctl.limits.u1_max,
                "u_ang_max": list(self.ctl.limits.u_ang_max)},
            "mixer": {"f_max": self.mixer.f_max, "thrust_model": self.mixer.thrust_model,
                      "authority_hover": list(self.mixer.authority())},
        }


def _report_lines(m: dict) -> list[str]:
    f = m["motor_frames"]
    return [
        f"gsq hil: loop rate {m['rate_hz_achieved']:.2f} Hz (target {m['rate_hz_target']:g}), "
        f"{m['steps']} steps in {m['wall_s']:.1f} s",
        f"gsq hil: jitter: step start late by median {m['start_jitter_us_median']:.0f} us, "
        f"p99 {m['start_jitter_us_p99']:.0f} us, max {m['start_jitter_us_max']:.0f} us; "
        f"period |dT - T| median {m['period_jitter_us_median']:.0f} us, "
        f"p99 {m['period_jitter_us_p99']:.0f} us",
        f"gsq hil: latency telemetry arrival -> CAN frame sent: median "
        f"{m['latency_us_median']:.0f} us, p99 {m['latency_us_p99']:.0f} us "
        f"({m['latency_samples']} samples)",
        f"gsq hil: motor commands sent {f['sent']}, dropped {f['dropped']}, delayed {f['delayed']}; "
        f"mixer saturated in {m['mixer_saturated_steps']} steps",
    ]


def run(args) -> int:
    from mavwire.can_bus import open_bus
    from mavbridge.link import Link
    from sim.vehicle.motor_input import hil_mixer
    from tools.cli import UserError
    from tools.cmd_simulate import table_and_config, trajectory_from_args
    from tools.procs import on_stop_signals
    from tools.step_backend import make_controller

    if not 0.0 <= args.drop_motor < 1.0:
        raise UserError(f"--drop-motor must be in [0, 1), got {args.drop_motor}")
    if not (args.late_motor >= 0 and math.isfinite(args.late_motor)):
        raise UserError(f"--late-motor must be >= 0, got {args.late_motor}")
    mission = trajectory_from_args(args)
    table, scheduler, switch_tol, force = table_and_config(args)
    if abs(table.dt - 1.0 / args.rate_hz) > 1e-9:
        raise UserError(f"the table's dt ({table.dt} s) does not match --rate {args.rate_hz:g} Hz")
    mixer = hil_mixer(table.params, args.f_max)
    limits = core_limits(table.limits, mixer) if args.core_limits == "mixer" else None
    # the firmware in the loop: the compiled C step where available (--step-backend)
    ctl = make_controller(args, table, "gsq hil", feedback="output", scheduler=scheduler,
                          psi_tol=switch_tol, force=force, limits=limits)
    if ctl.schedule_warning:
        print(f"gsq hil: warning: {ctl.schedule_warning}", file=sys.stderr)
    lim = ctl.limits
    print(f"gsq hil: mixer f_max {mixer.f_max:.2f} N per rotor, hover authority "
          f"{', '.join(f'{v:.2f}' for v in mixer.authority())} rad/s^2; core limits u1 "
          f"[{lim.u1_min:g}, {lim.u1_max:.2f}], |u2,u3,u4| <= "
          f"{', '.join(f'{v:.2f}' for v in lim.u_ang_max)}", flush=True)
    bus = open_bus(args.can)
    link = None
    try:
        link = Link(args.connect, source_system=1, source_component=191)
        fw = Firmware(args, ctl, mission, link, bus, mixer, echo=lambda s: print(s, flush=True))

        try:
            with on_stop_signals(lambda name: setattr(fw, "stop", name)):
                m = fw.run()
        except RuntimeError as e:
            raise UserError(str(e)) from None
    finally:
        if link is not None:
            link.close()
        bus.shutdown()
    print(f"gsq hil: {m['outcome']}; mission tracking (telemetry vs reference) rmse "
          f"{m['mission_rmse_m']:.3f} m, max {m['mission_max_err_m']:.3f} m; "
          f"{m['switches']} sector switches", flush=True)
    if args.report:
        for line in _report_lines(m):
            print(line, flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(m, fh, indent=2)
            fh.write("\n")
    if m["outcome"] == "flown":
        return 0
    return 3 if m["outcome"].startswith("telemetry stale") else 1
