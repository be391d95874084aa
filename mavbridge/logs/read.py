"""The entry point: :func:`read_log` detects the format and calls its reader."""
from __future__ import annotations

from pathlib import Path

from .dataflash import read_dataflash
from .records import POSITION_SOURCES, TARGET_SOURCES, TIME_BASES, LogData
from .tlog import read_tlog
from .ulog import read_ulog

__all__ = ["read_log", "detect_format"]

_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DF_MAGIC = b"\xa3\x95"


def detect_format(path: Path, head: bytes) -> str:
    """``"tlog"``, ``"dataflash"`` or ``"ulog"`` from the first bytes, else the extension."""
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DF_MAGIC):
        return "dataflash"
    if len(head) > 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    ext = path.suffix.lower()
    if ext == ".tlog":
        return "tlog"
    if ext == ".bin":
        return "dataflash"
    if ext == ".ulg":
        return "ulog"
    raise ValueError(f"{path}: not a MAVLink telemetry log (.tlog), an ArduPilot dataflash log "
                     "(.bin) or a PX4 ULog (.ulg)")



def read_log(path, *, source: str = "auto", position_source: str = "auto",
             time_base: str = "auto", sysid: int | None = None, targets: str = "auto",
             progress=None) -> LogData:
    """Read a flight log into position and yaw sample streams.

    Parameters
    ----------
    path : str or Path
        A .tlog, .bin or .ulg file.
    source : {"auto", "tlog", "dataflash", "ulog"}
        Log format; ``"auto"`` looks at the first bytes, then the extension.
    position_source : str
        ``"auto"`` (the first of :data:`POSITION_SOURCES` the log has) or one of them.
    time_base : {"auto", "record", "vehicle"}
        tlog only: record stamps, or the vehicle's own message times (the record times of what
        has none of its own, such as sent setpoints and HEARTBEATs, mapped onto the vehicle's
        clock, :func:`mavbridge.logs.tlog.vehicle_clock`); ``"auto"`` (default): the vehicle's
        when its clock ran more than 10 % faster or slower than the record clock (a sped-up
        simulation, where record time would scale every velocity), else the record's.
    sysid : int, optional
        The vehicle's MAVLink system id (tlog); default: detected.
    targets : {"auto", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET"}
        tlog: whose attitude targets to compare with: the vehicle's own (ATTITUDE_TARGET), the
        setpoints sent to it (SET_ATTITUDE_TARGET, e.g. by the bridge, at their record time),
        or ``"auto"``: the first, else the second.
    progress : callable, optional
        ``progress(fraction)`` now and then while reading a tlog.

    Returns
    -------
    LogData

    Raises
    ------
    ValueError
        Unreadable file, unknown format or option, or nothing usable (the message names what
        is missing). FileNotFoundError for a missing file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"log not found: {path}")
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a log")
    if time_base not in TIME_BASES:
        raise ValueError(f"time base must be one of {', '.join(TIME_BASES)}, got {time_base!r}")
    try:
        with path.open("rb") as fh:
            head = fh.read(64)
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    if not head:
        raise ValueError(f"{path}: empty file: no position data")
    if source == "auto":
        fmt = detect_format(path, head)
    elif source in POSITION_SOURCES:
        fmt = source
    else:
        raise ValueError(f"unknown log source {source!r}: expected auto, tlog, dataflash or ulog")
    choices = POSITION_SOURCES[fmt]
    if position_source != "auto" and position_source not in choices:
        raise ValueError(f"position source {position_source!r} is not one of "
                         f"{', '.join(choices)} (a {fmt} log)")
    if fmt != "tlog" and time_base == "vehicle":
        raise ValueError(f"time base {time_base!r} is for tlogs; a {fmt} log has one clock (boot)")
    if targets not in TARGET_SOURCES:
        raise ValueError(f"targets must be one of {', '.join(TARGET_SOURCES)}, got {targets!r}")
    if fmt == "tlog":
        return read_tlog(path, position_source, time_base, sysid, progress, targets)
    if fmt == "dataflash":
        return read_dataflash(path, position_source)
    return read_ulog(path)
