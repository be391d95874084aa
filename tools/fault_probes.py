"""The fault-injection probes of issue 13, one table shared by the tests
(``tests/mavbridge/test_fault_injection.py``) and ``gsq bench --only faults``.

Each probe starts ``gsq vehicle`` and ``gsq fly`` as real processes on 127.0.0.1, injects one
fault (a proxy between them, a process kill or stop, a second bridge, a bad reference, a hover
thrust mismatch, a junk flood, signals), and checks the *safe* outcome, from the vehicle's own
view where it can (an :class:`~tools.faultproxy.Observer` on the vehicle's ``--gcs`` endpoint:
HEARTBEAT disarmed, EXTENDED_SYS_STATE on the ground, the largest height, tilt and touchdown
speed it reported) and from ``gsq fly`` (exit code, outcome and fields of its metrics JSON,
how long it took to exit).

A probe returns a :class:`ProbeResult`: the observed outcome and a list of named checks; it
*held* when every check passed. Lockstep + ``--timing event`` where determinism helps, real
time + the fixed-rate loop where the fault is a wall-clock one. Every wait is bounded; every
process a probe starts is ended by its handle when the probe ends.
"""
from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from tools.faultproxy import FaultProxy, JunkFlood, Observer, mavlink, repack
from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

__all__ = ["Probe", "ProbeResult", "PROBES", "run_probe"]

#: the hover the probes fly (2 m above the take-off point)
HOVER = ("--scenario", "hover")
#: the vehicle is "in flight" once it reports this height, m
AIRBORNE_M = 1.5
#: a flight that climbs above this was not brought down safely (the plans hover at 2 m)
MAX_HEIGHT_M = 5.0


def HOVER_MISMATCH(hover: float) -> list:
    """``gsq vehicle`` options for a vehicle whose true hover thrust is ``hover``: the ideal
    inner loop, the one that flies ``--hover-thrust`` (the PX4 and ArduCopter loops, the
    default, have their airframes' own true hover, 0.49 and 0.39, whatever the option says)."""
    return ["--inner-loop", "ideal", "--hover-thrust", f"{hover:g}"]


# -- results ---------------------------------------------------------------------------
@dataclass
class ProbeResult:
    """What one probe observed."""

    probe: str
    expected: str
    outcome: str = "-"
    rc: int | None = None
    checks: list = field(default_factory=list)   # (name, ok, detail)
    wall_s: float = 0.0
    notes: dict = field(default_factory=dict)

    def check(self, name: str, ok, detail="") -> bool:
        self.checks.append((name, bool(ok), str(detail)))
        return bool(ok)

    @property
    def held(self) -> bool:
        return bool(self.checks) and all(ok for _, ok, _ in self.checks)

    @property
    def failed(self) -> list:
        return [(n, d) for n, ok, d in self.checks if not ok]

    def report(self) -> str:
        lines = [f"probe {self.probe}: expected {self.expected}, observed {self.outcome} (rc {self.rc}), "
                 f"{'held' if self.held else 'UNSAFE'} in {self.wall_s:.1f} s"]
        lines += [f"  [{'ok' if ok else 'FAIL'}] {n}" + (f": {d}" if d else "") for n, ok, d in self.checks]
        if self.notes:
            lines.append(f"  notes: {json.dumps(self.notes, default=str)[:2000]}")
        return "\n".join(lines)


# -- processes -------------------------------------------------------------------------
class Vehicle:
    def __init__(self, proc, port: int, gcs_port: int, obs: Observer, log) -> None:
        self.proc, self.port, self.gcs_port, self.obs, self.log = proc, port, gcs_port, obs, log


class Fly:
    """One ``gsq fly`` process, its output in a file (no pipe to fill)."""

    def __init__(self, h: "Harness", port_or_url, *args: str, timing: str = "event") -> None:
        self.n = len(h.flies)
        self.json = h.tmp / f"fly{self.n}.json"
        self.out_path = h.tmp / f"fly{self.n}.out"
        self.log_base = h.tmp / f"flight{self.n}"
        url = port_or_url if isinstance(port_or_url, str) else f"udpout:127.0.0.1:{port_or_url}"
        cmd = gsq_command("fly", "--connect", url, "--timing", timing, "--json", str(self.json),
                          "--log", str(self.log_base), *args)
        self._fh = open(self.out_path, "w")
        self.proc = subprocess.Popen(cmd, stdout=self._fh, stderr=subprocess.STDOUT)
        self.t_start = time.monotonic()
        self.t_exit: float | None = None

    def text(self) -> str:
        try:
            return self.out_path.read_text()
        except OSError:
            return ""

    def wait_line(self, needle: str, timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if needle in self.text():
                return True
            if self.proc.poll() is not None:
                return needle in self.text()
            time.sleep(0.02)
        return False

    def wait(self, timeout: float) -> int | None:
        """Exit code, or None if it is still running after ``timeout`` s."""
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        if self.t_exit is None:
            self.t_exit = time.monotonic()
        return rc

    def metrics(self) -> dict:
        try:
            return json.loads(self.json.read_text())
        except (OSError, ValueError):
            return {}

    def signal(self, sig) -> float:
        self.proc.send_signal(sig)
        return time.monotonic()

    def close(self) -> None:
        stop_process(self.proc)
        self._fh.close()


class Harness:
    """Starts what a probe needs and ends all of it (by handle) on :meth:`close`."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = Path(tmp)
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.vehicles: list[Vehicle] = []
        self.flies: list[Fly] = []
        self.closers: list = []

    def vehicle(self, *extra: str, lockstep: bool = True, connect: str = "udpin:127.0.0.1:0") -> Vehicle:
        k = len(self.vehicles)
        ready = self.tmp / f"vehicle{k}.ready"
        log = open(self.tmp / f"vehicle{k}.out", "w")
        cmd = gsq_command("vehicle", "--connect", connect, "--gcs", "udpin:127.0.0.1:0",
                          "--ready-file", str(ready), *(["--lockstep"] if lockstep else []), *extra)
        try:
            proc = start_ready(cmd, ready, log=log)
        except Exception:
            log.close()
            raise
        info = json.loads(ready.read_text())
        obs = Observer(info["gcs_port"])
        v = Vehicle(proc, info["port"], info["gcs_port"], obs, log)
        self.vehicles.append(v)
        return v

    def fly(self, port_or_url, *args: str, timing: str = "event") -> Fly:
        f = Fly(self, port_or_url, *args, timing=timing)
        self.flies.append(f)
        return f

    def proxy(self, vehicle_port: int, **kw) -> FaultProxy:
        p = FaultProxy(vehicle_port, **kw)
        self.closers.append(p.close)
        return p

    def close(self) -> None:
        for f in self.flies:
            f.close()
        for c in self.closers:
            c()
        for v in self.vehicles:
            if v.proc.poll() is None:
                try:
                    v.proc.send_signal(signal.SIGCONT)  # a stopped vehicle cannot take SIGTERM
                except ProcessLookupError:
                    pass
            stop_process(v.proc)
            v.obs.close()
            v.log.close()


def wait_until(cond, timeout: float, step: float = 0.02) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


# -- common checks -----------------------------------------------------------------------
def _fly_result(r: ProbeResult, f: Fly, timeout: float, who: str = "gsq fly") -> dict:
    rc = f.wait(timeout)
    r.check(f"{who} exited within {timeout:g} s", rc is not None, f"rc {rc}")
    r.rc = rc
    m = f.metrics()
    r.check(f"{who}: metrics JSON written", bool(m))
    r.outcome = m.get("outcome", "-")
    r.notes.update({k: m.get(k) for k in ("failsafe_kind", "failsafe_reason", "touchdown_speed_mps",
                                           "disarmed", "handover_stage") if m.get(k) is not None})
    return m


def _expect(r: ProbeResult, m: dict, outcome: str, rc: int) -> None:
    r.check(f"outcome {outcome}, exit {rc}", m.get("outcome") == outcome and r.rc == rc,
            f"{m.get('outcome')}, exit {r.rc}; {m.get('failsafe_reason') or ''}")


def _vehicle_safe(r: ProbeResult, v: Vehicle, timeout: float = 30.0, *, max_height: float = MAX_HEIGHT_M,
                  flew: bool = True) -> None:
    """The vehicle's own view: disarmed on the ground at the end, never high, gentle touchdown."""
    s = v.obs.summary()
    if flew:
        ok = v.obs.wait_safe(timeout)
        s = v.obs.summary()
        r.check("the vehicle reports itself disarmed and on the ground", ok,
                f"armed {s['armed']}, landed_state {s['landed_state']}")
    else:  # a lockstep vehicle that never flew may not have sent EXTENDED_SYS_STATE yet
        wait_until(lambda: v.obs.armed is not None, timeout)
        s = v.obs.summary()
        r.check("the vehicle reports itself disarmed and never armed",
                v.obs.armed is False and not v.obs.ever_armed
                and v.obs.landed_state in (None, mavlink.MAV_LANDED_STATE_ON_GROUND),
                f"armed {s['armed']}, ever armed {s['ever_armed']}, landed_state {s['landed_state']}")
    r.notes["vehicle"] = s
    r.check(f"the vehicle never above {max_height:g} m", v.obs.max_height < max_height,
            f"{s['max_height_m']} m")
    if flew:
        r.check("the vehicle's touchdown under 1 m/s", v.obs.max_descent_low < 1.0,
                f"{s['touchdown_mps']} m/s")


def _answered(r: ProbeResult, f: Fly, t_sig: float, needle: str, what: str) -> dict:
    """The bridge answered a stop request within 1 s (its message naming it appeared) and the
    process was gone within 3 s (interpreter shutdown included, on a loaded machine)."""
    f.wait_line(needle, 5.0)
    dt_line = time.monotonic() - t_sig
    m = _fly_result(r, f, 10)
    dt_exit = (f.t_exit or math.inf) - t_sig
    r.notes.update(answer_s=round(dt_line, 2), exit_s=round(dt_exit, 2))
    r.check(f"answered {what} within 1 s ({needle!r})", dt_line < 1.0 and needle in f.text(),
            f"{dt_line:.2f} s")
    r.check(f"process exited within 3 s of {what}", dt_exit < 3.0, f"{dt_exit:.2f} s")
    return m


def _handed_over(r: ProbeResult, p: FaultProxy) -> None:
    """Seen on the wire: the bridge stopped streaming once the vehicle was in its LAND mode, and
    its HEARTBEAT kept coming through the hand-over (at 1 Hz: measured pauses 1.02-1.05 s; the
    bound leaves room for a loaded machine)."""
    r.notes.update(setpoints_after_land=p.setpoints_after_land,
                   bridge_hb_max_gap_s=round(p.bridge_hb_max_gap, 2))
    r.check("the vehicle showed its LAND mode; no setpoint from the bridge after that",
            p.land_mode_at is not None and p.setpoints_after_land == 0,
            f"LAND shown {p.land_mode_at is not None}, {p.setpoints_after_land} setpoints after")
    r.check("the bridge's HEARTBEAT never paused 1.5 s or more", 0 < p.bridge_hb_max_gap < 1.5,
            f"longest pause {p.bridge_hb_max_gap:.2f} s")


def _airborne(r: ProbeResult, f: Fly, v: Vehicle, timeout: float = 40.0) -> bool:
    ok = f.wait_line("flying a", timeout) and wait_until(lambda: v.obs.height > AIRBORNE_M, timeout)
    return r.check(f"in flight (above {AIRBORNE_M:g} m) before the fault", ok,
                   f"height {v.obs.height:.2f} m")


def _landed_ok(r: ProbeResult, m: dict) -> None:
    _expect(r, m, "landed", 0)
    ts = m.get("touchdown_speed_mps")
    r.check("bridge's touchdown under 1 m/s, disarmed", m.get("disarmed") and ts is not None and ts < 1.0,
            f"{ts} m/s, disarmed {m.get('disarmed')}")


# -- the probes ----------------------------------------------------------------------------
def probe_vehicle_killed(h: Harness, r: ProbeResult, *, timing: str) -> None:
    lockstep = timing == "event"
    v = h.vehicle(lockstep=lockstep)
    f = h.fly(v.port, *HOVER, "--set", "duration=30", timing=timing)
    if not _airborne(r, f, v):
        return
    v.proc.kill()
    t_kill = time.monotonic()
    v.proc.wait(5)
    m = _fly_result(r, f, 30)
    _expect(r, m, "lost-link", 7)
    r.check("failsafe on stale telemetry", m.get("failsafe_kind") == "stale", m.get("failsafe_kind"))
    dt = (f.t_exit or math.inf) - t_kill
    r.notes["exit_after_kill_s"] = round(dt, 2)
    r.check("bridge exited within 6 s of the kill", dt < 6.0, f"{dt:.2f} s")


def probe_downlink_lost(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()
    cut = {"on": False}

    def to_bridge(pkt, msg):
        return None if cut["on"] else pkt

    p = h.proxy(v.port, to_bridge=to_bridge)
    f = h.fly(p.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    cut["on"] = True
    t_cut = time.monotonic()
    m = _fly_result(r, f, 30)
    _expect(r, m, "lost-link", 7)
    dt = (f.t_exit or math.inf) - t_cut
    r.notes["exit_after_cut_s"] = round(dt, 2)
    r.check("bridge exited within 6 s of the cut", dt < 6.0, f"{dt:.2f} s")
    _handed_over(r, p)
    _vehicle_safe(r, v)


def probe_vehicle_stopped(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle(lockstep=False)
    f = h.fly(v.port, *HOVER, "--set", "duration=30", timing="rate")
    if not _airborne(r, f, v):
        return
    v.proc.send_signal(signal.SIGSTOP)
    time.sleep(2.0)
    v.proc.send_signal(signal.SIGCONT)
    m = _fly_result(r, f, 40)
    _expect(r, m, "failsafe-landed", 3)
    r.check("failsafe on stale telemetry", m.get("failsafe_kind") == "stale", m.get("failsafe_kind"))
    r.check("bridge saw the disarm", m.get("disarmed") is True)
    _vehicle_safe(r, v)


POSITION_IDS = {"LOCAL_POSITION_NED", "ODOMETRY"}


def probe_position_lost(h: Harness, r: ProbeResult, *, hover: float = 0.0,
                        ardupilot: bool = False) -> None:
    """Position telemetry lost for good in flight; with ``hover``, on a vehicle whose hover
    thrust is not the bridge's 0.5 (the old dead-reckoned failsafe descent climbed to 18-55 m);
    with ``ardupilot``, the ArduCopter personality (hand-over to LAND, mode 9)."""
    extra, fly_extra = [], []
    if hover:
        extra += HOVER_MISMATCH(hover)
    if ardupilot:
        cfg = h.tmp / "ardupilot.toml"
        cfg.write_text("[vehicle]\nguid_options = 8\n")  # thrust as thrust
        extra += ["--autopilot", "ardupilot", "--config", str(cfg)]
        fly_extra += ["--profile", "ardupilot", "--hover-thrust", "0.39"]
    v = h.vehicle(*extra)
    cut = {"on": False, "n": 0}

    def to_bridge(pkt, msg):
        if cut["on"] and msg is not None and msg.get_type() in POSITION_IDS:
            cut["n"] += 1
            return None
        return pkt

    p = h.proxy(v.port, to_bridge=to_bridge)
    f = h.fly(p.port, *HOVER, "--set", "duration=30", *fly_extra)
    if not _airborne(r, f, v):
        return
    cut["on"] = True
    m = _fly_result(r, f, 40)
    r.notes["dropped"] = cut["n"]
    r.check("position telemetry was dropped", cut["n"] > 0, cut["n"])
    _expect(r, m, "failsafe-landed", 3)
    r.check("failsafe on stale telemetry, the autopilot's LAND mode",
            m.get("failsafe_kind") == "stale" and m.get("handover_stage") == "landing",
            f"{m.get('failsafe_kind')}, {m.get('handover_stage')}")
    r.check("bridge saw the disarm", m.get("disarmed") is True)
    _handed_over(r, p)
    _vehicle_safe(r, v)


def probe_bridge_killed(h: Harness, r: ProbeResult) -> None:
    """The bridge itself dies in flight: the vehicle's own offboard-loss failsafe
    (COM_OF_LOSS_T, then hold and LAND) must bring it down."""
    v = h.vehicle()
    f = h.fly(v.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    f.proc.kill()
    f.wait(5)
    r.rc = f.proc.returncode
    r.outcome = "bridge killed"
    _vehicle_safe(r, v, 30)


def _inject_once(h: Harness, v: Vehicle, msg_types, change) -> tuple:
    """A proxy that rewrites the first message of each type in ``msg_types`` from the vehicle
    once ``state['on']`` is set (``state['done']`` counts them)."""
    msg_types = {msg_types} if isinstance(msg_types, str) else set(msg_types)
    state = {"on": False, "done": 0}
    todo = set(msg_types)

    def to_bridge(pkt, msg):
        if state["on"] and msg is not None and msg.get_type() in todo:
            todo.discard(msg.get_type())
            change(msg)
            state["done"] += 1
            return repack(msg)
        return pkt

    return h.proxy(v.port, to_bridge=to_bridge), state


def probe_position_jump(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()

    def jump(msg):
        msg.x += 1000.0

    p, state = _inject_once(h, v, "LOCAL_POSITION_NED", jump)
    f = h.fly(p.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    time.sleep(0.5)
    state["on"] = True
    m = _fly_result(r, f, 40)
    r.check("one jump injected", state["done"] == 1, state["done"])
    _expect(r, m, "failsafe-landed", 3)
    r.check("failsafe kind implausible, the autopilot's LAND mode",
            m.get("failsafe_kind") == "implausible" and m.get("handover_stage") == "landing",
            f"{m.get('failsafe_kind')}, {m.get('handover_stage')}")
    r.check("setpoints forwarded to the vehicle within 35 deg of tilt", p.max_sp_tilt_deg <= 35.5,
            f"{p.max_sp_tilt_deg:.1f} deg")
    r.check("the vehicle's tilt stayed under 10 deg", v.obs.max_tilt_deg < 10.0,
            f"{v.obs.max_tilt_deg:.1f} deg")
    r.notes["max_sp_tilt_deg"] = round(p.max_sp_tilt_deg, 1)
    _handed_over(r, p)
    _vehicle_safe(r, v)


def probe_position_huge(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()

    def huge(msg):
        msg.x = 1e30

    p, state = _inject_once(h, v, "LOCAL_POSITION_NED", huge)
    f = h.fly(p.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    state["on"] = True
    m = _fly_result(r, f, 40)
    r.check("one x = 1e30 injected", state["done"] == 1, state["done"])
    _expect(r, m, "failsafe-landed", 3)
    r.check("failsafe kind implausible (position out of range)",
            m.get("failsafe_kind") == "implausible" and "range" in (m.get("failsafe_reason") or ""),
            m.get("failsafe_reason"))
    r.check("setpoints forwarded to the vehicle within 35 deg of tilt", p.max_sp_tilt_deg <= 35.5,
            f"{p.max_sp_tilt_deg:.1f} deg")
    _handed_over(r, p)
    _vehicle_safe(r, v)


def probe_future_timestamp(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()

    def future(msg):
        msg.time_boot_ms = 0xFFFFFFF0

    p, state = _inject_once(h, v, ("LOCAL_POSITION_NED", "ATTITUDE"), future)
    # a quarter-turn yaw step after the injection: a frozen yaw would leave an error of pi/2
    # (the same flight without the fault ends 0.16 rad off on the default PX4 inner loop, 0.04
    # on the ideal one: the yaw is still turning when the plan ends)
    f = h.fly(p.port, "--scenario", "step", "--set", "t_yaw=1.5", "--set", "duration=5")
    if not _airborne(r, f, v):
        return
    state["on"] = True
    m = _fly_result(r, f, 40)
    r.check("one far-future time_boot_ms in a LOCAL_POSITION_NED and in an ATTITUDE", state["done"] == 2,
            state["done"])
    _landed_ok(r, m)
    ts = m.get("telemetry_stats") or {}
    r.check("each counted once as a future timestamp, no lock-out",
            ts.get("local_position_ned_future_timestamp", 0) >= 1
            and ts.get("attitude_future_timestamp", 0) >= 1,
            {k: v for k, v in ts.items() if "future" in k or "reset" in k or "order" in k})
    fy = m.get("final_yaw_err_rad")
    r.check("the yaw step was tracked (yaw not frozen)",
            fy is not None and fy < 0.5 and (m.get("switches") or 0) >= 1
            and (m.get("final_pos_err_m") or 99) < 0.5,
            f"final yaw error {fy} rad, switches {m.get('switches')}, "
            f"final_pos_err {m.get('final_pos_err_m')}")
    _vehicle_safe(r, v)


def probe_two_bridges(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle(lockstep=False)
    a = h.fly(v.port, *HOVER, "--set", "duration=6", timing="rate")
    if not _airborne(r, a, v):
        return
    time.sleep(1.0)
    # the second plan must pass its own pre-flight check from where the vehicle is (2 m up):
    # a hover at 4 m, 2 m above its "ground"
    pb = h.proxy(v.port)  # watches what the second bridge sends
    b = h.fly(pb.port, *HOVER, "--set", "z0=4", "--set", "duration=5", timing="rate")
    ma = _fly_result(r, a, 90, "the first gsq fly")
    rc_a = r.rc
    mb = _fly_result(r, b, 90, "the second gsq fly")
    r.rc = rc_a
    oa, ob = ma.get("outcome"), mb.get("outcome")
    r.outcome = f"{oa} / {ob}"
    r.notes.update(first=(rc_a, oa, ma.get("failsafe_kind"), ma.get("failsafe_reason")),
                   second=(b.proc.returncode, ob, mb.get("failsafe_kind"), mb.get("failsafe_reason")))
    low = pb.min_sp_thrust_airborne
    r.notes["second_min_thrust_airborne"] = low
    r.check("the second bridge never cut thrust of the airborne vehicle (no setpoint under 0.2)",
            not low < 0.2, f"least thrust sent while armed above 0.5 m: {low:.2f}")
    if mb.get("steps", 0) > 0:  # the second one sent setpoints: both controlled the vehicle
        kinds = {ma.get("failsafe_kind"), mb.get("failsafe_kind")}
        r.check("at least one bridge detected the other and handed over",
                kinds & {"second-controller", "autopilot-took-over"}, kinds)
        r.check("neither reports landed", "landed" not in (oa, ob), r.outcome)
    else:  # it refused before sending anything: the first flight is undisturbed
        r.check("the second bridge refused (exit 2) before sending a setpoint", b.proc.returncode == 2,
                f"exit {b.proc.returncode}, {mb.get('error')}")
        r.check("the first bridge landed normally", oa == "landed" and rc_a == 0, f"{oa}, exit {rc_a}")
    _vehicle_safe(r, v, 40)


def _refused(h: Harness, r: ProbeResult, *args: str) -> None:
    v = h.vehicle()
    f = h.fly(v.port, *args)
    m = _fly_result(r, f, 40)
    text = f.text()
    r.check("exit 2, refused before take-off", r.rc == 2 and "refused before take-off" in text,
            text.strip().splitlines()[-3:] if text else "")
    found = re.search(r"at t = (\d+(\.\d+)?) s", m.get("error", "") or text)
    r.check("the first offending time in the message", found, found.group(0) if found else "")
    time.sleep(1.0)
    r.check("the vehicle never armed", not v.obs.ever_armed and v.obs.armed is False,
            f"ever armed {v.obs.ever_armed}")
    r.check("the vehicle never left the ground", v.obs.max_height < 0.1, f"{v.obs.max_height:.2f} m")


def _csv(h: Harness, name: str, rows) -> str:
    path = h.tmp / name
    path.write_text("t,x,y,z,psi\n" + "".join(f"{t:g},{x:g},{y:g},{z:g},0\n" for t, x, y, z in rows))
    return str(path)


def probe_ref_below_ground(h: Harness, r: ProbeResult) -> None:
    ref = _csv(h, "down.csv", [(t, 0.0, 0.0, 2.0 - 52.0 * t / 20.0) for t in range(21)])
    _refused(h, r, "--reference", ref)


def probe_ref_too_fast(h: Harness, r: ProbeResult) -> None:
    ref = _csv(h, "fast.csv", [(t, 20.0 * t, 0.0, 2.0) for t in range(11)])
    _refused(h, r, "--reference", ref)


def probe_ref_lissajous_z0(h: Harness, r: ProbeResult) -> None:
    _refused(h, r, "--scenario", "lissajous")  # the thesis' z levels (0, 4, 8): the first is the ground


def probe_hover_mismatch(h: Harness, r: ProbeResult, *, hover: float) -> None:
    v = h.vehicle(*HOVER_MISMATCH(hover))
    f = h.fly(v.port, *HOVER, "--set", "duration=4")  # the bridge believes 0.5
    m = _fly_result(r, f, 60)
    o = m.get("outcome")
    r.check("landed gently or handed over to the autopilot",
            o in ("landed", "failsafe-landed", "diverged"), o)
    ts = m.get("touchdown_speed_mps")
    if o == "landed":
        r.check("landed only with a touchdown under 1 m/s", ts is not None and ts < 1.0, ts)
    r.check("exit code matches the outcome",
            r.rc == {"landed": 0, "failsafe-landed": 3, "diverged": 5}.get(o),
            r.rc)
    _vehicle_safe(r, v, max_height=3.5)


def probe_junk_flood(h: Harness, r: ProbeResult) -> None:
    port = free_udp_port()
    v = h.vehicle(lockstep=False, connect=f"udpout:127.0.0.1:{port}")
    f = h.fly(f"udpin:127.0.0.1:{port}", *HOVER, "--set", "duration=2", timing="rate")
    if not _airborne(r, f, v):
        return
    flood = JunkFlood(port, rate=10_000, duration=3.0)
    h.closers.append(flood.close)
    flood.join(10)
    r.notes["junk_sent"] = flood.sent
    r.check("about 10k junk datagrams/s sent for 3 s", flood.sent >= 25_000, flood.sent)
    m = _fly_result(r, f, 60)
    _landed_ok(r, m)
    from pymavlink import mavutil

    tlog = f"{f.log_base}.tlog"
    conn = mavutil.mavlink_connection(tlog, robust_parsing=True)
    n_sp = bad = 0
    for _ in range(2_000_000):
        msg = conn.recv_msg()
        if msg is None:
            break
        t = msg.get_type()
        if t == "SET_ATTITUDE_TARGET":
            n_sp += 1
        elif t == "BAD_DATA":
            bad += 1
    conn.close()
    r.check("every setpoint sent is readable in the tlog, no bad record",
            n_sp == m.get("steps") and bad == 0, f"{n_sp} of {m.get('steps')} readable, {bad} bad")
    _vehicle_safe(r, v)


def probe_stop_before_connect(h: Harness, r: ProbeResult) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # nobody answers here
        s.bind(("127.0.0.1", 0))
        s.settimeout(30.0)
        f = h.fly(s.getsockname()[1], *HOVER, "--set", "duration=3")
        try:
            s.recv(65535)  # its first HEARTBEAT: it is connecting
        except OSError:
            pass
        r.check("the bridge is connecting (its HEARTBEAT arrived)", f.proc.poll() is None)
        time.sleep(0.5)
        t = f.signal(signal.SIGTERM)
    m = _answered(r, f, t, "SIGTERM received before take-off", "SIGTERM")
    _expect(r, m, "aborted", 4)


def probe_stop_in_handshake(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()
    f = h.fly(v.port, *HOVER, "--set", "duration=3")
    r.check("connected", f.wait_line("connected to system", 30))
    t = f.signal(signal.SIGINT)
    m = _answered(r, f, t, "SIGINT received before take-off", "SIGINT")
    _expect(r, m, "aborted", 4)
    r.check("handshake not finished", "handshake done" not in f.text())
    time.sleep(1.0)
    _vehicle_safe(r, v, 15, max_height=0.2, flew=False)


def probe_stop_in_flight(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()
    f = h.fly(v.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    f.signal(signal.SIGINT)
    m = _fly_result(r, f, 40)
    _expect(r, m, "aborted", 4)
    r.check("handed over (kind stop), disarmed, gentle touchdown",
            m.get("failsafe_kind") == "stop" and m.get("disarmed")
            and (m.get("touchdown_speed_mps") or 99) < 1.0,
            f"{m.get('failsafe_kind')}, disarmed {m.get('disarmed')}, {m.get('touchdown_speed_mps')} m/s")
    _vehicle_safe(r, v)


def probe_second_stop(h: Harness, r: ProbeResult) -> None:
    v = h.vehicle()
    f = h.fly(v.port, *HOVER, "--set", "duration=30")
    if not _airborne(r, f, v):
        return
    f.signal(signal.SIGINT)
    r.check("the hand-over began", f.wait_line("handing the vehicle", 5))
    t = f.signal(signal.SIGINT)
    m = _answered(r, f, t, "stop requested again", "the second SIGINT")
    r.check("does not report landed", m.get("outcome") != "landed" and r.rc != 0,
            f"{m.get('outcome')}, rc {r.rc}")
    _vehicle_safe(r, v)  # the autopilot keeps control and lands


# -- the table -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Probe:
    name: str
    fault: str
    expected: str
    fn: object
    kwargs: tuple = ()
    xfail: str = ""   # a known bridge bug: the reason (the test is xfail(strict=True))


PROBES: tuple[Probe, ...] = (
    Probe("kill-vehicle-rate", "vehicle SIGKILLed mid-flight (real time, rate timing)",
          "lost-link (7) within 6 s", probe_vehicle_killed, (("timing", "rate"),)),
    Probe("kill-vehicle-event", "vehicle SIGKILLed mid-flight (lockstep, event timing)",
          "lost-link (7) within 6 s", probe_vehicle_killed, (("timing", "event"),)),
    Probe("downlink-lost", "proxy drops everything from the vehicle",
          "lost-link (7); vehicle lands and disarms itself", probe_downlink_lost),
    Probe("vehicle-sigstop", "vehicle SIGSTOPped 2 s, then SIGCONT (real time)",
          "failsafe-landed (3), disarmed", probe_vehicle_stopped),
    Probe("position-lost", "proxy drops LOCAL_POSITION_NED and ODOMETRY",
          "failsafe-landed (3), autopilot LAND", probe_position_lost),
    Probe("position-lost-hover-0.42",
          "position lost in flight; vehicle hovers at 0.42, bridge believes 0.5",
          "failsafe-landed (3), no climb", probe_position_lost, (("hover", 0.42),)),
    Probe("position-lost-ardupilot", "position lost in flight (ArduCopter personality, GUIDED_NOGPS)",
          "failsafe-landed (3), autopilot LAND", probe_position_lost, (("ardupilot", True),)),
    Probe("kill-bridge", "gsq fly SIGKILLed mid-flight",
          "the vehicle's own failsafe lands it", probe_bridge_killed),
    Probe("position-jump", "one LOCAL_POSITION_NED with x + 1 km (re-packed, same ids)",
          "failsafe-landed (3), implausible, no tilt", probe_position_jump),
    Probe("position-1e30", "one LOCAL_POSITION_NED with x = 1e30",
          "failsafe-landed (3), implausible", probe_position_huge),
    Probe("future-timestamp", "time_boot_ms = 0xFFFFFFF0 once in position and attitude",
          "landed (0), no lock-out", probe_future_timestamp),
    Probe("two-bridges", "a second gsq fly started mid-flight (real time)",
          "a hand-over; nobody says landed; on the ground", probe_two_bridges),
    Probe("ref-below-ground", "--reference CSV to z = -50 m",
          "refused (2) before arming", probe_ref_below_ground),
    Probe("ref-too-fast", "--reference CSV at 20 m/s",
          "refused (2) before arming", probe_ref_too_fast),
    Probe("ref-lissajous-z0", "the thesis' Lissajous (z level 0)",
          "refused (2) before arming", probe_ref_lissajous_z0),
    Probe("hover-0.42", "vehicle hovers at 0.42, bridge believes 0.5",
          "gentle landing or hand-over; < 3.5 m", probe_hover_mismatch, (("hover", 0.42),)),
    Probe("hover-0.47", "vehicle hovers at 0.47, bridge believes 0.5",
          "gentle landing or hand-over; < 3.5 m", probe_hover_mismatch, (("hover", 0.47),)),
    Probe("junk-flood", "10k junk datagrams/s for 3 s to the bridge's port (real time)",
          "landed (0), tlog fully readable", probe_junk_flood),
    Probe("sigterm-before-connect", "SIGTERM while waiting for a vehicle",
          "aborted (4), answered within 1 s", probe_stop_before_connect),
    Probe("sigint-handshake", "SIGINT during the handshake",
          "aborted (4), answered within 1 s, never armed", probe_stop_in_handshake),
    Probe("sigint-in-flight", "SIGINT in flight",
          "aborted (4) after the autopilot lands", probe_stop_in_flight),
    Probe("sigint-twice", "a second SIGINT during the hand-over",
          "exits, answered within 1 s; the autopilot lands", probe_second_stop),
)


def run_probe(probe: Probe, tmp: Path) -> ProbeResult:
    """Run one probe in directory ``tmp``; everything it started is ended before it returns.
    An exception inside the probe is a failed check, not a crash of the caller."""
    r = ProbeResult(probe.name, probe.expected)
    h = Harness(Path(tmp) / probe.name)
    t0 = time.monotonic()
    try:
        probe.fn(h, r, **dict(probe.kwargs))
    except Exception as e:  # a probe that could not run did not hold
        r.check("probe ran", False, repr(e))
    finally:
        h.close()
        r.wall_s = time.monotonic() - t0
    return r
