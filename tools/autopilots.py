"""Start and stop the real autopilots of ``../shared/autopilots`` (ArduCopter SITL, PX4 SIH).

Both are single processes with a physics model inside (``../shared/autopilots/README.md``).
:func:`start` runs one in a fresh temporary scratch directory, waits until it is ready and
returns an :class:`Autopilot`; :func:`running` is the same as a context manager; ``stop()``
ends the process by its PID (SIGTERM, SIGKILL after a bounded wait) and removes the scratch
directory.

- ``arducopter``: ``arducopter --model quad --speedup K --defaults copter.parm,extra.parm -I N
  --wipe`` in the scratch directory; ``extra.parm`` (written there) sets ``GUID_OPTIONS 8`` (the
  bridge's attitude path: thrust is thrust) plus any ``params``. MAVLink 2 on TCP
  ``5760 + 10 N``; the vehicle's clock starts when the first TCP client connects. It boots at
  ``--speedup max(K, 5)`` (its EKF needs about 40 s of vehicle time) and is then set to K with
  the SITL parameter ``SIM_SPEEDUP``.
- ``px4``: ``px4 -d etc -w RUN -i N`` with ``PX4_SIM_MODEL=sihsim_quadx``,
  ``PX4_SYS_AUTOSTART=10040`` and ``PX4_PARAM_<NAME>`` presets (defaults: COM_RC_IN_MODE 4,
  NAV_RCL_ACT 0, COM_RCL_EXCEPT 4: no RC is expected; ``sih_kdv`` sets SIH's linear drag);
  ``speedup`` becomes ``PX4_SIM_SPEED_FACTOR``. Offboard MAVLink link: the vehicle sends to UDP
  ``14540 + N`` (listen with ``udpin:127.0.0.1:14540+N``); system id ``N + 1``. The ``px4-*``
  command links its start-up script calls are made in the scratch directory (a copied tree may
  hold them as plain files).

Ready means: a HEARTBEAT from the autopilot, LOCAL_POSITION_NED and ATTITUDE streaming after
SET_MESSAGE_INTERVAL, an EKF origin (GPS_GLOBAL_ORIGIN) and the SYS_STATUS pre-arm check bit
set, i.e. the vehicle can be armed now. The probe connection is closed again, so the caller
connects afresh. ``instance=None`` picks the first instance whose ports (and, for PX4, its
instance lock) are free. stdout and stderr go to files in the scratch directory.

The folder is ``../shared/autopilots`` relative to the repository root; the environment
variable ``GSQ_AUTOPILOTS`` overrides it.
"""
from __future__ import annotations

import contextlib
import fcntl
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["KINDS", "ENV_VAR", "Autopilot", "AutopilotError", "autopilots_dir", "missing", "start",
           "running", "PX4_DEFAULT_PARAMS", "ARDUCOPTER_DEFAULT_PARAMS"]

KINDS = ("arducopter", "px4")
ENV_VAR = "GSQ_AUTOPILOTS"
REPO = Path(__file__).resolve().parents[1]

#: written into ArduCopter's extra defaults file (the bridge's attitude path needs bit 3)
ARDUCOPTER_DEFAULT_PARAMS = {"GUID_OPTIONS": 8}
#: PX4_PARAM_* presets: no RC expected, no RC-loss action, offboard exempt from RC loss
PX4_DEFAULT_PARAMS = {"COM_RC_IN_MODE": 4, "NAV_RCL_ACT": 0, "COM_RCL_EXCEPT": 4}

#: SYS_STATUS onboard_control_sensors_health bit: the pre-arm checks pass
_PREARM_CHECK = 0x10000000


class AutopilotError(RuntimeError):
    """The stack is missing, did not start, or was not ready in time (reason in the message)."""


def autopilots_dir() -> Path:
    """``$GSQ_AUTOPILOTS``, else ``../shared/autopilots`` beside the repository root."""
    env = os.environ.get(ENV_VAR)
    return Path(env).expanduser().resolve() if env else (REPO.parent / "shared" / "autopilots").resolve()


def _binary(kind: str, root: Path) -> Path:
    if kind == "arducopter":
        return root / "arducopter" / "arducopter"
    if kind == "px4":
        return root / "px4" / "bin" / "px4"
    raise ValueError(f"unknown autopilot {kind!r}; known: {', '.join(KINDS)}")


def missing(kind: str | None = None) -> str | None:
    """Why the stack(s) cannot be started here (``None``: they can)."""
    root = autopilots_dir()
    for k in ([kind] if kind else KINDS):
        exe = _binary(k, root)
        if not exe.is_file() or not os.access(exe, os.X_OK):
            return (f"{k}: no executable {exe} (the real autopilots live in ../shared/autopilots "
                    f"beside the repository, or set {ENV_VAR})")
    return None


# --------------------------------------------------------------------------- ports
def _free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _arducopter_ports(n: int) -> tuple[list[int], list[int]]:
    """(TCP, UDP) ports SITL instance n binds: SERIAL0..2 and the RC input."""
    return [5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n], [5501 + 10 * n]


def _px4_ports(n: int) -> list[int]:
    """UDP ports PX4 instance n binds, and the offboard link's remote port we listen on."""
    return [14540 + n, 18570 + n, 14580 + n, 14280 + n, 13030 + n, 19450 + n]


def _px4_lock_free(n: int) -> bool:
    path = Path(f"/tmp/px4_lock-{n}")
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def _instance_free(kind: str, n: int) -> bool:
    if kind == "arducopter":
        tcp, udp = _arducopter_ports(n)
        return all(_free(p, socket.SOCK_STREAM) for p in tcp) and all(_free(p, socket.SOCK_DGRAM) for p in udp)
    return all(_free(p, socket.SOCK_DGRAM) for p in _px4_ports(n)) and _px4_lock_free(n)


def _pick_instance(kind: str, limit: int = 10) -> int:
    for n in range(limit):
        if _instance_free(kind, n):
            return n
    raise AutopilotError(f"{kind}: no free instance among 0..{limit - 1} (ports in use)")


# --------------------------------------------------------------------------- the stack
@dataclass
class Autopilot:
    """One running stack.

    Attributes
    ----------
    kind : str
        ``"arducopter"`` or ``"px4"``.
    instance : int
    speedup : float
        Vehicle time / wall time the stack was started with.
    connect : str
        pymavlink connection string for a client (``tcp:127.0.0.1:5760``, ``udpin:127.0.0.1:14540``).
    profile : str
        The bridge's handshake profile for it (``ardupilot`` / ``px4``).
    sysid : int
        The vehicle's MAVLink system id.
    scratch : Path
        The temporary directory it runs in (removed by :meth:`stop` unless ``keep_scratch``).
    ready : dict
        How long it took: ``wall_s`` (start to ready), ``vehicle_s`` (vehicle time at ready),
        and per condition the wall time it was first met.
    """

    kind: str
    instance: int
    speedup: float
    connect: str
    profile: str
    sysid: int
    scratch: Path
    proc: subprocess.Popen
    params: dict
    keep_scratch: bool = False
    ready: dict = field(default_factory=dict)
    t_start: float = 0.0

    @property
    def stdout_path(self) -> Path:
        return self.scratch / "stdout.txt"

    @property
    def stderr_path(self) -> Path:
        return self.scratch / "stderr.txt"

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def output_tail(self, n: int = 2000) -> str:
        """The last ``n`` characters of its stdout and stderr (for error messages)."""
        out = []
        for p in (self.stdout_path, self.stderr_path):
            try:
                text = p.read_text(errors="replace")
            except OSError:
                continue
            if text.strip():
                out.append(f"--- {p.name} ---\n{text[-n:]}")
        return "\n".join(out)

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM, SIGKILL after ``timeout`` s; then end what is left of its process group
        (it was started in a session of its own) and remove the scratch directory."""
        from tools.procs import stop_process

        proc = self.proc
        stop_process(proc, timeout)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # helpers it started (px4-* clients), by group id
        if not self.keep_scratch:
            shutil.rmtree(self.scratch, ignore_errors=True)
        return proc.returncode

    def __enter__(self) -> "Autopilot":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _param_value(v) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"parameter value must be finite, got {v!r}")
    return repr(v)


def _px4_bin(root: Path, scratch: Path) -> Path:
    """A bin directory in ``scratch`` with ``px4`` and every ``px4-*`` command as symlinks to
    the real binary (the start-up script runs them from PATH; in a copied tree they may be
    plain files holding the link target), other files (px4-alias.sh) linked as they are."""
    src = root / "px4" / "bin"
    exe = src / "px4"
    dst = scratch / "bin"
    dst.mkdir()
    for entry in sorted(src.iterdir()):
        target = entry
        if entry.name.startswith("px4-") and not entry.name.endswith(".sh"):
            target = exe
        (dst / entry.name).symlink_to(target)
    return dst / "px4"


def start(kind: str, *, speedup: float = 1.0, instance: int | None = None, params: dict | None = None,
          sih_kdv: float | None = None, ready_timeout: float | None = None, boot_speedup: float | None = None,
          keep_scratch: bool = False, wait: bool = True) -> Autopilot:
    """Start ``kind`` (``arducopter`` / ``px4``) in a fresh scratch directory and (``wait``)
    wait until it is ready (see the module docstring).

    Parameters
    ----------
    speedup : float
        ArduCopter ``--speedup``; PX4 ``PX4_SIM_SPEED_FACTOR``. Clients must step on the
        vehicle's clock (``time_boot_ms``).
    instance : int, optional
        ``-I N`` / ``-i N``; default: the first free one.
    params : dict, optional
        Extra parameters: ArduCopter's extra defaults file, PX4's ``PX4_PARAM_*`` presets.
    sih_kdv : float, optional
        PX4 SIH linear drag ``SIH_KDV`` (N s/m; the stack's default is 1).
    ready_timeout : float, optional
        Wall seconds to wait for ready (default 60 s of vehicle time, scaled by the boot
        speedup, plus 20 s).
    boot_speedup : float, optional
        ArduCopter only: the speedup until it is ready (its EKF needs about 40 s of vehicle
        time), then ``SIM_SPEEDUP`` is set to ``speedup``; default ``max(speedup, 5)``. PX4's
        speed factor is fixed at start (it is ready in about 5 s of vehicle time).

    Raises
    ------
    AutopilotError
        The stack is missing, exited, or was not ready in time (with the tail of its output).
    """
    reason = missing(kind)
    if reason:
        raise AutopilotError(reason)
    if not (math.isfinite(speedup) and speedup > 0):
        raise ValueError(f"speedup must be > 0, got {speedup!r}")
    boot = speedup
    if kind == "arducopter" and wait:  # (without waiting nobody sets SIM_SPEEDUP afterwards)
        boot = max(speedup, 5.0) if boot_speedup is None else float(boot_speedup)
        if not (math.isfinite(boot) and boot > 0):
            raise ValueError(f"boot_speedup must be > 0, got {boot_speedup!r}")
    root = autopilots_dir()
    n = _pick_instance(kind) if instance is None else int(instance)
    if n < 0:
        raise ValueError(f"instance must be >= 0, got {n}")
    scratch = Path(tempfile.mkdtemp(prefix=f"gsq-{kind}-{n}-"))
    env = dict(os.environ)
    if kind == "arducopter":
        values = {**ARDUCOPTER_DEFAULT_PARAMS, **(params or {})}
        (scratch / "extra.parm").write_text("".join(f"{k} {_param_value(v)}\n" for k, v in values.items()))
        d = root / "arducopter"
        cmd = [str(d / "arducopter"), "--model", "quad", "--speedup", f"{boot:g}",
               "--defaults", f"{d / 'copter.parm'},{scratch / 'extra.parm'}", f"-I{n}", "--wipe"]
        connect, profile, sysid = f"tcp:127.0.0.1:{5760 + 10 * n}", "ardupilot", 1
    else:
        values = {**PX4_DEFAULT_PARAMS, **({"SIH_KDV": sih_kdv} if sih_kdv is not None else {}),
                  **(params or {})}
        exe = _px4_bin(root, scratch)
        env.update(PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim", PX4_SYS_AUTOSTART="10040",
                   PATH=f"{exe.parent}{os.pathsep}{env.get('PATH', '')}")
        if speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
        env.update({f"PX4_PARAM_{k}": _param_value(v) for k, v in values.items()})
        cmd = [str(exe), "-d", str(root / "px4" / "etc"), "-w", str(scratch / "run"), "-i", str(n)]
        connect, profile, sysid = f"udpin:127.0.0.1:{14540 + n}", "px4", n + 1
    with open(scratch / "command.txt", "w") as fh:
        fh.write(" ".join(cmd) + "\n")
    t0 = time.monotonic()
    with open(scratch / "stdout.txt", "wb") as out, open(scratch / "stderr.txt", "wb") as err:
        proc = subprocess.Popen(cmd, cwd=scratch, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                start_new_session=True)
    ap = Autopilot(kind=kind, instance=n, speedup=float(speedup), connect=connect, profile=profile,
                   sysid=sysid, scratch=scratch, proc=proc, params=values, keep_scratch=keep_scratch,
                   t_start=t0)
    if wait:
        try:
            wait_ready(ap, ready_timeout if ready_timeout is not None else 60.0 / boot + 20.0,
                       boot_speedup=boot)
        except BaseException as e:  # Ctrl-C too: never leave it running
            tail = ap.output_tail()  # before stop() removes the scratch directory
            ap.stop()
            if not isinstance(e, Exception):
                raise
            raise AutopilotError(f"{kind} instance {n} was not ready: {ap.ready.get('error') or e}"
                                 + (f"\n{tail}" if tail else "")) from None
    return ap


def _open_link(ap: Autopilot, deadline: float):
    """The probe's Link; ArduCopter's TCP port opens a moment after the process starts (wait
    until it is bound: pymavlink's own TCP connect sleeps a second per refusal)."""
    from mavbridge.link import Link

    port = int(ap.connect.rsplit(":", 1)[1])
    while True:
        if not ap.alive:
            raise AutopilotError(f"exited with code {ap.proc.returncode}")
        if ap.kind != "arducopter" or not _free(port, socket.SOCK_STREAM):
            try:
                return Link(ap.connect, source_system=255, source_component=190, target_system=ap.sysid)
            except ValueError:
                pass
        if time.monotonic() > deadline:
            raise AutopilotError(f"could not connect to {ap.connect}")
        time.sleep(0.05)


def wait_ready(ap: Autopilot, timeout: float, *, boot_speedup: float | None = None) -> dict:
    """Block until ``ap`` is ready; fills and returns ``ap.ready``. ArduCopter started at
    ``boot_speedup`` is then set to ``ap.speedup`` (SIM_SPEEDUP, confirmed by PARAM_VALUE)."""
    from mavbridge.link import mavlink
    from mavbridge.telemetry import Telemetry

    deadline = time.monotonic() + timeout
    try:
        link = _open_link(ap, deadline)
    except AutopilotError as e:
        ap.ready["error"] = str(e)
        raise
    telem = Telemetry()
    streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0, mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
               mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0}
    met: dict[str, float] = {}
    requested = -math.inf
    try:
        while True:
            now = time.monotonic()
            if "heartbeat" in met and "position" in met and "origin" in met and "prearm" in met:
                break
            if not ap.alive:
                ap.ready["error"] = f"exited with code {ap.proc.returncode}"
                raise AutopilotError(ap.ready["error"])
            if now > deadline:
                missing_ = [k for k in ("heartbeat", "position", "origin", "prearm") if k not in met]
                ap.ready["error"] = (f"not ready within {timeout:.0f} s: waiting for {', '.join(missing_)} "
                                     f"(received {dict(link.stats)})")
                raise AutopilotError(ap.ready["error"])
            link.heartbeat(now)
            if link.locked and now - requested > 1.0:
                requested = now
                for msg_id, hz in streams.items():
                    link.set_message_interval(msg_id, hz)
                if "origin" not in met:
                    link.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            link.wait_readable(0.02)
            for rx in link.poll():
                telem.update(rx)
                typ = rx.msg.get_type()
                t = rx.t_mono - ap.t_start
                if typ == "HEARTBEAT":
                    met.setdefault("heartbeat", t)
                elif typ == "LOCAL_POSITION_NED" and telem.pos_count >= 3:
                    met.setdefault("position", t)
                elif typ == "GPS_GLOBAL_ORIGIN":
                    met.setdefault("origin", t)
                elif typ == "SYS_STATUS" and rx.msg.onboard_control_sensors_health & _PREARM_CHECK:
                    met.setdefault("prearm", t)
        if ap.kind == "arducopter" and boot_speedup is not None and boot_speedup != ap.speedup:
            _set_param(link, telem, "SIM_SPEEDUP", ap.speedup, deadline)
        # leave the stream rates as the stack had them: a client's own request must take effect
        for msg_id in streams:
            link.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
    finally:
        link.close()
    ap.ready.update({f"{k}_s": round(v, 3) for k, v in met.items()})
    ap.ready["boot_speedup"] = boot_speedup if boot_speedup is not None else ap.speedup
    ap.ready["wall_s"] = round(time.monotonic() - ap.t_start, 3)
    ap.ready["vehicle_s"] = round(telem.vehicle_time, 3)
    return ap.ready


def _set_param(link, telem, name: str, value: float, deadline: float) -> None:
    """PARAM_SET until the vehicle echoes the value in PARAM_VALUE."""
    from mavbridge.link import mavlink

    telem.params.pop(name, None)
    sent = -math.inf
    while not any(abs(v - value) < 1e-6 for v in telem.params.get(name, [])):
        now = time.monotonic()
        if now > deadline:
            raise AutopilotError(f"{name} = {value:g} not confirmed")
        if now - sent > 0.5:
            sent = now
            link.mav.param_set_send(link.target_system, link.target_component, name.encode(), float(value),
                                    mavlink.MAV_PARAM_TYPE_REAL32)
        link.heartbeat(now)
        link.wait_readable(0.02)
        for rx in link.poll():
            telem.update(rx)


@contextlib.contextmanager
def running(kind: str, **kw):
    """``with running("px4") as ap: ...``: :func:`start`, then ``ap.stop()`` on the way out."""
    ap = start(kind, **kw)
    try:
        yield ap
    finally:
        ap.stop()
