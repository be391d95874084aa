"""The replay's output files: the CSV (one row per step), the SET_ATTITUDE_TARGET tlog, written
chunk by chunk (:class:`OutputWriter`, optionally formatting in a second process)."""
from __future__ import annotations


import numpy as np

from .steps import Steps

__all__ = ["CSV_COLUMNS", "format_csv_rows", "encode_setpoints", "OutputWriter", "write_csv",
           "write_setpoint_tlog"]

from mavwire.tlog import RECORD_STAMP as _TS  # the tlog record stamp


#: CSV columns: the bridge's flight-log names (mavbridge.flightlog) where they exist
CSV_COLUMNS = tuple(["t", "t_log", "new_meas", "meas_x", "meas_y", "meas_z", "meas_psi", "meas_time",
                "ref_x", "ref_y", "ref_z", "ref_psi", "u1", "u2", "u3", "u4", "sector", "switches",
                "sigma_x", "sigma_y", "sigma_z", "sigma_psi"]
               + [f"xhat_{i}" for i in range(12)]
               + ["q_w", "q_x", "q_y", "q_z", "rate_p", "rate_q", "rate_r", "thrust", "type_mask",
                  "roll", "pitch", "yaw", "their_roll", "their_pitch", "their_yaw", "their_thrust"])


def format_csv_rows(steps: Steps, t0_us: int, anchor_us: int, theirs: np.ndarray | None = None) -> str:
    """The CSV rows (no header) of ``steps``, one line each, ending in a newline.

    Deterministic text: floats as ``repr`` (shortest round-trip), unknown values (no target
    of theirs) empty. ``t`` is seconds since ``anchor_us`` (the reference's time), ``t_log``
    and ``meas_time`` seconds since ``t0_us`` (the log's start).
    """
    n = len(steps)
    if n == 0:
        return ""
    if theirs is None:
        theirs = np.full((n, 4), np.nan)
    R = repr
    tm = str(int(steps.type_mask))
    cache: dict = {}  # repeated groups (the measurement between samples, a held reference)

    def group(vals) -> str:
        key = tuple(vals)
        g = cache.get(key)
        if g is None:
            if len(cache) > 4096:
                cache.clear()
            g = cache[key] = ",".join([R(v) if v == v else "" for v in vals])
        return g

    t = ((steps.t_us - anchor_us) * 1e-6).tolist()
    tl = ((steps.t_us - t0_us) * 1e-6).tolist()
    meas = np.column_stack([steps.meas, (steps.meas_t_us - t0_us) * 1e-6]).tolist()
    ints = np.column_stack([steps.sector, steps.switches]).tolist()
    nm = steps.new_meas.tolist()
    ref = steps.ref.tolist()
    u = steps.u.tolist()
    body = np.column_stack([steps.sigma, steps.x_hat, steps.q, steps.rates, steps.thrust]).tolist()
    eul = steps.euler.tolist()
    known = np.isfinite(theirs).any(axis=1).tolist()
    thl = theirs.tolist()
    lines = []
    app = lines.append
    for k in range(n):
        app(f"{R(t[k])},{R(tl[k])},{1 if nm[k] else 0},{group(meas[k])},{group(ref[k])},"
            f"{','.join(map(R, u[k]))},{ints[k][0]},{ints[k][1]},"
            f"{','.join(map(R, body[k]))},{tm},{','.join(map(R, eul[k]))},"
            f"{group(thl[k]) if known[k] else ',,,'}")
    app("")
    return "\n".join(lines)


def encode_setpoints(steps: Steps, k0: int = 0, *, epoch_offset_us: int = 0, boot_origin_us: int = 0,
                     target_system: int = 1, target_component: int = 1, source_system: int = 1,
                     source_component: int = 191) -> bytes:
    """tlog records (8-byte big-endian us stamp + packet, as :class:`mavwire.tlog.TlogWriter`)
    of SET_ATTITUDE_TARGET for ``steps`` (pymavlink, MAVLink 2). ``k0`` is the index of the
    first step (the packet sequence number is the step index mod 256).

    Stamps: ``t_us + epoch_offset_us``; ``time_boot_ms``: ``(t_us - boot_origin_us) // 1000``.
    Our ids default to the bridge's (system 1, MAV_COMP_ID_ONBOARD_COMPUTER 191).
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    msg_t = mavlink.MAVLink_set_attitude_target_message
    pack_ts = _TS.pack
    tl = steps.t_us.tolist()
    ql = steps.q.tolist()
    rl = steps.rates.tolist()
    th = steps.thrust.tolist()
    mask = int(steps.type_mask)
    out = []
    for k in range(len(tl)):
        ms = max(0, (tl[k] - boot_origin_us) // 1000) & 0xFFFFFFFF
        msg = msg_t(ms, target_system, target_component, mask, ql[k], rl[k][0], rl[k][1], rl[k][2], th[k])
        mav.seq = (k0 + k) & 0xFF
        out.append(pack_ts(tl[k] + epoch_offset_us))
        out.append(bytes(msg.pack(mav)))
    return b"".join(out)


def _format_chunk(args) -> tuple[str, bytes]:
    steps, theirs, t0_us, anchor_us, k0, tlog_kw = args
    text = format_csv_rows(steps, t0_us, anchor_us, theirs)
    data = encode_setpoints(steps, k0, **tlog_kw) if tlog_kw is not None else b""
    return text, data


class OutputWriter:
    """Writes the replay's CSV (and optionally its SET_ATTITUDE_TARGET tlog) chunk by chunk.

    With ``parallel=True`` (and a fork-capable OS) the text and packets are formatted in one
    worker process while the caller goes on replaying; the files are the same bytes either
    way (same functions, written in order).

    Parameters
    ----------
    csv_path : path
    tlog_path : path, optional
    t0_us : int
        The log's start (``t_log`` and ``meas_time`` count from it).
    tlog : dict, optional
        Keyword arguments of :func:`encode_setpoints` (ids, stamps).
    parallel : bool
    """

    def __init__(self, csv_path, tlog_path=None, *, t0_us: int, tlog: dict | None = None,
                 parallel: bool = False) -> None:
        self._csv = open(csv_path, "w", encoding="ascii", newline="\n")
        self._csv.write(",".join(CSV_COLUMNS) + "\n")
        self._tlog = open(tlog_path, "wb") if tlog_path else None
        self._tlog_kw = (dict(tlog or {}) if tlog_path else None)
        self.t0_us = t0_us
        self.rows = 0
        self._pending: list = []
        self._pool = None
        if parallel:
            try:
                import multiprocessing
                from concurrent.futures import ProcessPoolExecutor

                ctx = multiprocessing.get_context("fork")
                self._pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
            except (ImportError, ValueError, OSError):  # pragma: no cover - no fork: serial
                self._pool = None

    def add(self, steps: Steps, anchor_us: int, theirs: np.ndarray | None = None) -> None:
        job = (steps, theirs, self.t0_us, anchor_us, self.rows, self._tlog_kw)
        self.rows += len(steps)
        if self._pool is None:
            self._write(*_format_chunk(job))
            return
        self._pending.append(self._pool.submit(_format_chunk, job))
        while self._pending and (self._pending[0].done() or len(self._pending) > 3):
            self._write(*self._pending.pop(0).result())

    def _write(self, text: str, data: bytes) -> None:
        self._csv.write(text)
        if self._tlog is not None:
            self._tlog.write(data)

    def close(self) -> None:
        try:
            while self._pending:
                self._write(*self._pending.pop(0).result())
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
            self._csv.close()
            if self._tlog is not None:
                self._tlog.close()

    def __enter__(self) -> "OutputWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_csv(path, steps: Steps, t0_us: int, theirs: np.ndarray | None = None,
              anchor_us: int | None = None, chunk: int = 20000) -> None:
    """Write :data:`CSV_COLUMNS`, one row per step (see :func:`format_csv_rows`); ``anchor_us``
    defaults to the first step's time."""
    n = len(steps)
    anchor = anchor_us if anchor_us is not None else (int(steps.t_us[0]) if n else 0)
    with OutputWriter(path, t0_us=t0_us) as w:
        for i0 in range(0, n, chunk):
            sl = slice(i0, min(n, i0 + chunk))
            w.add(steps.select(sl), anchor, None if theirs is None else theirs[sl])


def write_setpoint_tlog(path, steps: Steps, **kw) -> int:
    """Write the steps' setpoints as SET_ATTITUDE_TARGET records (:func:`encode_setpoints`
    keywords); returns the record count."""
    with open(path, "wb") as fh:
        fh.write(encode_setpoints(steps, 0, **kw))
    return len(steps)
